"""`retrace replay RUN_ID`: re-run a recorded run through the current code (paper Section V).

Reports, step by step, where the navigator's decisions differ from the recorded ones.
Exit status 0 (1 with `--strict` when decisions differ, 2 on errors).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "replay", help="re-run a recorded run and report differing decisions", description=__doc__
    )
    parser.add_argument("run_id", type=int, metavar="RUN_ID", help="id of a recorded run")
    parser.add_argument(
        "--db", metavar="DIR", help="routes database folder (default: settings routes_db)"
    )
    parser.add_argument(
        "--params",
        metavar="FILE",
        help="navigation parameters TOML to replay with (default: those recorded with the run)",
    )
    parser.add_argument(
        "--tolerance", type=float, default=0.0, help="numeric differences up to this are equal"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--strict", action="store_true", help="exit with status 1 when decisions differ"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from server.formats import read_nav_params
    from server.services.errors import InvalidRequest, NotFound
    from server.services.replay import replay_run
    from server.store import DB_FILENAME, RouteStore

    if args.db is not None:
        folder = Path(args.db).expanduser()
    else:
        from server.config import Settings

        folder = Settings().routes_db
    path = folder / DB_FILENAME
    if not path.is_file():
        raise FileNotFoundError(f"no route database at {path}")
    nav_params = read_nav_params(args.params) if args.params else None
    store = RouteStore(path)
    try:
        report = replay_run(store, args.run_id, nav_params=nav_params, tolerance=args.tolerance)
    except (NotFound, InvalidRequest) as error:
        raise ValueError(str(error)) from error
    finally:
        store.close()
    if args.json:
        print(json.dumps(report.to_json()))
    else:
        verdict = "identical decisions" if report.identical else "decisions DIFFER"
        print(
            f"run {report.run_id}: {report.frames} frames replayed at "
            f"{report.frames_per_s:.0f} frames/s ({report.params_source} parameters): {verdict}"
        )
        print(f"  finish: recorded {report.recorded_finish!r}, replayed {report.replayed_finish!r}")
        if report.differing_steps:
            print(f"  {report.differing_steps} step(s) differ; first differences:")
            for d in report.first:
                print(f"    step {d.seq}: {d.name} recorded {d.recorded!r} replayed {d.replayed!r}")
        for name, value in sorted(report.max_abs_diff.items()):
            if value:
                print(f"  max |difference| {name}: {value:.6g}")
    return 1 if args.strict and not report.identical else 0
