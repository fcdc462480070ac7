"""The ``selection`` group's teaching: the same scripted teaching as the fixed selection's,
its references placed by the adaptive selection, and a run on them measured as any other."""

from __future__ import annotations

import pytest

from server.eval.closed_loop import StackConfig, TaughtRoute, run_experiment, teach_route
from server.eval.experiments import ADAPTIVE_SUFFIX, Condition, Experiment
from server.store import RouteStore

pytestmark = pytest.mark.slow


def test_an_adaptive_teaching_is_the_fixed_one_with_other_references(
    plaza_taught: tuple[StackConfig, TaughtRoute],
) -> None:
    config, fixed = plaza_taught
    adaptive = teach_route(config, "short" + ADAPTIVE_SUFFIX)
    # the scripted operator drives the same steps: the same frames, the same path
    assert adaptive.frames == fixed.frames
    assert adaptive.length_m == pytest.approx(fixed.length_m, abs=1e-9)
    assert adaptive.references != fixed.references
    with RouteStore.open_in(adaptive.db_dir) as store:
        refs = store.latest_reference_set(adaptive.route_id)
        assert refs is not None and refs.params.get("mode") == "adaptive"
    experiment = Experiment(
        "selection", "selection/short-adaptive-1", "short" + ADAPTIVE_SUFFIX,
        Condition("12:46", "sunny"), "zk", waypoint_spacing_m=2.0,
    )  # fmt: skip
    result = run_experiment(config, adaptive, experiment)
    assert result.error is None and result.completed, result.stop_reason
    assert result.samples is not None and result.samples.max_cm <= 10.0
