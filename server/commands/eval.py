"""`retrace eval`: closed-loop experiments in the simulator (Zhang & Kleeman section V),
side by side with the Matsumoto baseline; writes report.md, summary.json and PNG plots.
`--sweep AXIS[,AXIS]` runs robustness sweeps instead: sweeps.json, sweeps.md, sweep-*.png."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "eval", help="closed-loop experiments in the simulator", description=__doc__
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="reduced set: short route, 2 conditions, both methods (CI)",
    )
    parser.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    parser.add_argument(
        "--out",
        metavar="DIR",
        type=Path,
        help="output folder; the route databases are kept in DIR/routes_db "
        "(default: ./eval-out with a temporary database)",
    )
    parser.add_argument(
        "--keep-recordings",
        action="store_true",
        help="keep every run's recorded frames and diagnostics in DIR/routes_db for "
        "`retrace replay` (~0.35 GB per km of repeat; the full matrix needs ~12 GB); by "
        "default a run keeps only its record and metrics once measured",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="print summary.json to stdout (progress stays on stderr)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        help="worker processes, or the CPUs of the local Ray instance (default: number of cores)",
    )
    parser.add_argument(
        "--backend",
        choices=("pool", "ray"),
        default="pool",
        help="where the closed-loop runs go: local worker processes (default) or Ray tasks "
        "(needs the `cluster` extra); a failed Ray task is retried once",
    )
    parser.add_argument(
        "--address",
        metavar="ADDR",
        help="with --backend ray and --out: the Ray cluster to join (HOST:6379 of `ray start "
        "--head`; --out on a folder every node mounts); without it a local Ray instance "
        "with --workers CPUs is started",
    )
    parser.add_argument(
        "--time-scale",
        type=float,
        default=None,
        help="simulated seconds per wall second, an upper bound: the services loop holds "
        "simulated time while it processes a frame (default 10)",
    )
    parser.add_argument(
        "--realism",
        choices=("easy", "campus"),
        default="campus",
        help="simulator preset: campus (terrain, camera vibration, blur, drift, flare, "
        "dirt, the lab's interior; the default) or easy (flat ground, still camera)",
    )
    parser.add_argument(
        "--groups",
        help="comma-separated subset of the groups: quick, lighting, ground_truth, occlusion, "
        "long, indoor (needs --realism campus), odometry, network, experiences, selection",
    )
    parser.add_argument(
        "--only", help="comma-separated experiment names, e.g. ground_truth/8,long/1"
    )
    parser.add_argument(
        "--methods",
        help="comma-separated subset of the methods: zk, matsumoto (default both); e.g. zk "
        "to re-run Zhang-Kleeman alone after a change the baseline does not read",
    )
    parser.add_argument(
        "--no-closed-loop", action="store_true", help="only the offline analyses (Figs. 6-8, 15-16)"
    )
    parser.add_argument(
        "--sweep",
        metavar="NAME[,NAME]",
        help="robustness sweeps instead of the matrix: both methods along each axis (occlusion, "
        "exposure, start_offset, odometry, speed, structure, terrain), everything else at the "
        "defaults; reports each method's breaking point (--quick: short route, 4 points)",
    )
    parser.set_defaults(func=run)


def options_from_args(args: argparse.Namespace) -> Any:
    """`EvalOptions` from the command line (validated)."""
    from server.eval.options import DEFAULT_TIME_SCALE, EvalOptions
    from server.eval.parallel import default_workers
    from server.eval.pipeline import parse_groups

    workers = args.workers if args.workers is not None else default_workers()
    if workers < 1:
        raise ValueError("--workers must be >= 1")
    time_scale = DEFAULT_TIME_SCALE if args.time_scale is None else args.time_scale
    if not time_scale > 0:
        raise ValueError("--time-scale must be > 0")
    if args.address is not None:
        from server.eval.ray_backend import address_endpoint

        if args.backend != "ray":
            raise ValueError("--address needs --backend ray")
        address_endpoint(args.address)  # a malformed address is a usage error
    return EvalOptions(
        quick=args.quick,
        seed=args.seed,
        out_dir=args.out if args.out is not None else Path("eval-out"),
        keep_db=args.out is not None,
        keep_recordings=args.keep_recordings,
        workers=workers,
        backend=args.backend,
        address=args.address,
        time_scale=time_scale,
        groups=parse_groups(args.groups),
        only=parse_groups(args.only),
        methods=parse_groups(args.methods),
        closed_loop=not args.no_closed_loop,
        progress=True,
        realism=args.realism,
    )


def preflight_ray(address: str | None) -> None:
    """`RayBackendError` now if Ray is missing or the cluster's address does not answer."""
    from server.eval.ray_backend import check_reachable, import_ray

    import_ray()
    if address is not None:
        check_reachable(address)


def run_sweep(args: argparse.Namespace) -> int:
    """`retrace eval --sweep`: unknown or unavailable axes are usage errors (exit 2)."""
    from server.eval.results import dumps
    from server.eval.sweep_run import check_axes, run_sweeps
    from server.eval.sweeps import parse_axes

    axes = parse_axes(args.sweep)
    check_axes(axes)
    options = options_from_args(args)
    if args.backend == "ray":
        preflight_ray(options.address)
    outcome = run_sweeps(axes, options)
    if args.json:
        print(dumps(outcome.doc))
    else:
        print(f"report: {outcome.report_path}")
        print(f"sweeps: {outcome.json_path}")
        for sweep in outcome.sweeps:
            print(f"{sweep.axis.name}: breaking points {sweep.breaking_points()}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.sweep is not None:
        return run_sweep(args)
    from server.eval.pipeline import run_eval
    from server.eval.ray_backend import RayBackendError
    from server.eval.results import dumps

    options = options_from_args(args)
    try:
        if options.backend == "ray" and options.closed_loop:
            preflight_ray(options.address)  # fail before the offline analyses, not after
        outcome = run_eval(options)
    except RayBackendError as error:
        print(f"retrace eval: error: {error}", file=sys.stderr)
        return 1
    if args.json:
        print(dumps(outcome.summary))
    else:
        print(f"report: {outcome.report_path}")
        print(f"summary: {outcome.summary_path}")
        done = sum(r.completed for r in outcome.results)
        print(f"runs completed: {done}/{len(outcome.results)}")
    json.dumps(outcome.summary)  # the summary must always be valid JSON
    return 0
