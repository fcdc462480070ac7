"""Teaching for `retrace eval`'s ``experiences`` group (issue 18): a route taught with runs
kept as its experiences.

`teach_with_experiences` teaches the world route before `EXPERIENCES_SUFFIX` at 12:37 sunny
(`server.eval.closed_loop.teach_on`), then repeats it from its start, ZK with the teaching
alone, under each of `KEPT_CONDITIONS` (16:47 dusk, 13:57 overcast) and keeps each run that
completes as an experience (`Runtime.keep_experience`, as `POST /api/routes/{id}/experiences`).
The runs are scripted like the evaluation's (`SimHardware.scripted`), so they land on the
same simulated steps on every invocation. The group's experiments then run on copies of
this database, with ``experiences`` 1 (the teaching alone) or more (every kept one).
A run that did not complete is not kept: `TaughtRoute.kept` lists the conditions that were,
and each result's `measured["experiences"]` says how many a run navigated with.
"""

from __future__ import annotations

import time
from dataclasses import replace

from server.eval.closed_loop import (
    MAX_RUN_WALL_S,
    StackConfig,
    TaughtRoute,
    _sim,
    _start_pose,
    expected_sim_s,
    sim_condition,
    teach_on,
    teaching_runtime,
)
from server.eval.experiments import EXPERIENCES_SUFFIX, KEPT_CONDITIONS


def teach_with_experiences(config: StackConfig, route: str) -> TaughtRoute:
    """`route` (a world route + `EXPERIENCES_SUFFIX`) taught, with its kept experiences."""
    if not route.endswith(EXPERIENCES_SUFFIX):
        raise ValueError(f"{route!r} does not end in {EXPERIENCES_SUFFIX!r}")
    runtime, db_dir, started = teaching_runtime(config, route)
    try:
        taught = teach_on(runtime, config, route, db_dir, started)
        kept: list[str] = []
        for condition in KEPT_CONDITIONS:
            name = sim_condition(condition)
            runtime.sim_reset(*_start_pose(runtime, route), name)
            with _sim(runtime).scripted() as steps:
                steps.step()
                run_id = runtime.start_run(taught.route_id, "zk", experiences=False).run_id

                def ended(run_id: int = run_id) -> bool:
                    return runtime.get_run(run_id).state != "running"

                steps.run_until(
                    ended,
                    max_s=2.0 * expected_sim_s(taught),
                    wall_timeout_s=MAX_RUN_WALL_S,
                )
            info = runtime.get_run(run_id)
            if info.state == "running":
                info = runtime.stop_run(run_id)
            info = runtime.wait_run(run_id, timeout_s=120.0)  # its steps in the store
            if info.state == "completed":
                runtime.keep_experience(taught.route_id, run_id)
                kept.append(name)
    finally:
        runtime.close()
    return replace(taught, kept=tuple(kept), wall_s=time.monotonic() - started)
