"""Navigation under the `campus` preset: the short route (50 m, one sharp left turn) taught
and repeated by Zhang-Kleeman on terrain, with a vibrating, blurring, drifting camera.

The bounds are DESIGN section 5's targets on the honest metric (every control step), not
loosened for the harder world.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from server.eval.closed_loop import StackConfig, run_experiment, teach_route
from server.eval.experiments import quick_matrix

LATERAL_AVG_CM = 3.0
LATERAL_MAX_CM = 10.0


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_zhang_kleeman_follows_the_short_route_under_campus(tmp_path: Path) -> None:
    config = StackConfig(
        world="campus", seed=0, time_scale=10.0, db_root=tmp_path, keep_recordings=False,
        realism="campus",
    )  # fmt: skip
    taught = teach_route(config, "short")
    zk = next(e for e in quick_matrix() if e.method == "zk")  # 09:14, low sun in view: flare
    result = run_experiment(config, taught, zk).to_json()
    assert result["completed"], result["stop_reason"]
    every_step = result["lateral_all_cm"]
    assert every_step["steps"] > 500
    assert every_step["avg"] <= LATERAL_AVG_CM and every_step["max"] <= LATERAL_MAX_CM
    assert result["turn_exit_cm"]["max"] <= LATERAL_MAX_CM
