"""The ``network`` group's runs through the eval machinery (`closed_loop.run_experiment`):
a reverse run from where teaching ended and a start part-way along, on the first 12 m of
the plaza's short route."""

from __future__ import annotations

import pytest

from server.eval.closed_loop import StackConfig, TaughtRoute, run_experiment
from server.eval.experiments import Condition, Experiment

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def taught(plaza_taught: tuple[StackConfig, TaughtRoute]) -> tuple[StackConfig, TaughtRoute]:
    return plaza_taught


def test_a_reverse_run_turns_round_and_is_measured_back_to_the_start(
    taught: tuple[StackConfig, TaughtRoute],
) -> None:
    config, route = taught
    experiment = Experiment(
        "network", "network/reverse-1", "short", Condition("16:20", "overcast"), "zk",
        waypoint_spacing_m=2.0, direction="reverse",
    )
    result = run_experiment(config, route, experiment)
    print(f"\nreverse: {result.samples}, end {result.end_error_m:.3f} m")
    assert result.error is None and result.completed, result.stop_reason
    assert result.service_metrics["frames"] > 50
    assert result.samples is not None and result.samples.max_cm <= 10.0
    assert result.end_error_m < 0.3  # within the mission goal target of the taught start
    assert result.waypoints.reached.sum() >= 4


def test_a_run_from_part_way_along_starts_there(
    taught: tuple[StackConfig, TaughtRoute],
) -> None:
    config, route = taught
    experiment = Experiment(
        "network", "network/start-5m", "short", Condition("12:46", "sunny"), "zk",
        waypoint_spacing_m=2.0, start_m=5.0,
    )
    result = run_experiment(config, route, experiment)
    assert result.error is None and result.completed, result.stop_reason
    assert result.trace is not None and result.trace.profile_s_m[0] == pytest.approx(5.0, abs=0.3)
    assert result.samples is not None and result.samples.max_cm <= 10.0
