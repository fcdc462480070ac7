"""Shared fixtures of the evaluation tests: one short taught route for the tests that
repeat it through the evaluation's machinery (the pool, Ray, the network group)."""

from __future__ import annotations

import pytest

from server.eval.closed_loop import StackConfig, TaughtRoute, teach_route


@pytest.fixture(scope="session")
def plaza_taught(tmp_path_factory: pytest.TempPathFactory) -> tuple[StackConfig, TaughtRoute]:
    """The first 12 m of the plaza world's short route (seed 3), taught once per session."""
    config = StackConfig(
        world="plaza",
        seed=3,
        time_scale=10.0,
        db_root=tmp_path_factory.mktemp("plaza-eval"),
        keep_recordings=False,
        teach_length_m=12.0,
    )
    return config, teach_route(config, "short")
