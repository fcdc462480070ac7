"""`retrace export run RUN_ID -o FILE.mcap` / `retrace export route ROUTE_ID -o FILE.mcap`.

Writes a recorded run or a taught route as MCAP with Foxglove's well-known schemas (topics:
`server.services.exchange.mcap_export`). Prints a one-line summary (with `--json` one JSON
object: `{"file", "bytes", "topics": {topic: messages}}`). Exit status 2 on errors.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "export", help="write a run or a route as MCAP for Foxglove", description=__doc__
    )
    parser.add_argument("kind", choices=("run", "route"), help="what to export")
    parser.add_argument("id", type=int, metavar="ID", help="the run's or route's id")
    parser.add_argument("-o", "--output", required=True, metavar="FILE.mcap", help="output file")
    parser.add_argument(
        "--db", metavar="DIR", help="routes database folder (default: settings routes_db)"
    )
    parser.add_argument("--force", action="store_true", help="overwrite an existing file")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def open_store(db: str | None) -> Any:
    """The route store of `--db` (default: the settings' `routes_db`); it must exist."""
    from server.store import DB_FILENAME, RouteStore

    if db is not None:
        folder = Path(db).expanduser()
    else:
        from server.config import Settings

        folder = Settings().routes_db
    path = folder / DB_FILENAME
    if not path.is_file():
        raise FileNotFoundError(f"no route database at {path}")
    return RouteStore(path)


def run(args: argparse.Namespace) -> int:
    from server.services.errors import ServiceError
    from server.services.exchange import mcap_export

    out = Path(args.output)
    if out.exists() and not args.force:
        raise ValueError(f"{out} exists (use --force to overwrite)")
    store = open_store(args.db)
    tmp = out.with_name(out.name + ".partial")
    try:
        with tmp.open("wb") as f:
            write = mcap_export.export_run if args.kind == "run" else mcap_export.export_route
            counts = write(store, args.id, f)
        tmp.replace(out)
    except ServiceError as error:
        tmp.unlink(missing_ok=True)
        raise ValueError(str(error)) from error
    finally:
        tmp.unlink(missing_ok=True)
        store.close()
    size = out.stat().st_size
    if args.json:
        print(json.dumps({"file": str(out), "bytes": size, "topics": counts}))
    else:
        print(
            f"{args.kind} {args.id}: {sum(counts.values())} messages on {len(counts)} topics, "
            f"{size / 1e6:.2f} MB -> {out}"
        )
    print(f"retrace export: wrote {out}", file=sys.stderr)
    return 0
