"""Teaching for `retrace eval`'s ``experiences`` group (issue 18): a route taught with runs
kept as its experiences.

`teach_with_experiences` teaches the world route before `EXPERIENCES_SUFFIX` at 12:37 sunny
(`server.eval.closed_loop.teach_on`), then repeats it from its start, ZK with the teaching
alone, under each of its `kept_runs` (`KEPT_CONDITIONS`: 16:47 dusk, 13:57 overcast; or one
hard case of `SELF_KEPT_CASES` itself) and keeps each run that completes as an experience
(`Runtime.keep_experience`, as `POST /api/routes/{id}/experiences`).
The runs are scripted like the evaluation's (`SimHardware.scripted`), so they land on the
same simulated steps on every invocation. The group's experiments then run on copies of
this database, with ``experiences`` 1 (the teaching alone) or more (every kept one).
A run that did not complete is not kept: `TaughtRoute.kept` lists those that were (the
condition, and after a comma the disturbance of a disturbed one; the database's experience
records the condition alone), `summary.json`'s `taught_routes` says the same, and each
result's `measured["experiences"]` says how many a run navigated with. A route that keeps
none fails its teaching.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import TYPE_CHECKING

from server.eval.closed_loop import (
    MAX_RUN_WALL_S,
    StackConfig,
    TaughtRoute,
    _sim,
    _start_pose,
    expected_sim_s,
    make_runtime,
    sim_condition,
    teach_on,
    teaching_runtime,
)
from server.eval.experiments import NO_DISTURBANCE, Condition, kept_runs, route_terrain

if TYPE_CHECKING:
    from server.services.runtime import Runtime


def teach_with_experiences(config: StackConfig, route: str) -> TaughtRoute:
    """`route` (an `is_experience_route`) taught, with its kept experiences (`kept_runs`):
    the runs as taught on the teaching's runtime, then each disturbed one on a runtime of
    its own (`make_runtime`) over the same database."""
    runs = kept_runs(route)  # raises for a route without experiences
    runtime, db_dir, started = teaching_runtime(config, route)
    kept: list[str] = []
    try:
        taught = teach_on(runtime, config, route, db_dir, started)
        for condition, disturbance in runs:
            if disturbance == NO_DISTURBANCE and _keep_run(runtime, taught, condition):
                kept.append(sim_condition(condition))
    finally:
        runtime.close()
    for condition, disturbance in runs:
        if disturbance == NO_DISTURBANCE:
            continue
        runtime = make_runtime(
            config, db_dir, condition=sim_condition(condition), disturbance=disturbance,
            path_xy=taught.path_xy, terrain=route_terrain(route),
        )
        try:
            if _keep_run(runtime, taught, condition):
                kept.append(f"{sim_condition(condition)}, {disturbance.label()}")
        finally:
            runtime.close()
    if not kept:  # its runs would be the teaching alone under a name that says otherwise
        raise RuntimeError(f"{route}: no run completed to be kept as an experience")
    return replace(taught, kept=tuple(kept), wall_s=time.monotonic() - started)


def _keep_run(runtime: Runtime, taught: TaughtRoute, condition: Condition) -> bool:
    """Repeat `taught` from its start under `condition`, ZK with the teaching alone, and
    keep the run as an experience if it completes; whether it was kept."""
    name = sim_condition(condition)
    runtime.sim_reset(*_start_pose(runtime, taught.route), name)
    with _sim(runtime).scripted() as steps:
        steps.step()
        run_id = runtime.start_run(taught.route_id, "zk", experiences=False).run_id

        def ended(run_id: int = run_id) -> bool:
            return runtime.get_run(run_id).state != "running"

        steps.run_until(ended, max_s=2.0 * expected_sim_s(taught), wall_timeout_s=MAX_RUN_WALL_S)
    info = runtime.get_run(run_id)
    if info.state == "running":
        info = runtime.stop_run(run_id)
    info = runtime.wait_run(run_id, timeout_s=120.0)  # its steps in the store
    if info.state != "completed":
        return False
    runtime.keep_experience(taught.route_id, run_id)
    return True
