"""`retrace sim ...`: simulator tools.

`retrace sim render` writes one simulated camera frame; `retrace sim render --list` prints
the worlds and lighting conditions. Other simulator subcommands plug in through
`SIM_SUBCOMMAND_MODULES`: each named module exposes `add_sim_parser(sim_subparsers)`,
which registers its subcommand and sets `func(args) -> int` as the parser default.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path
from typing import Any

from server.data import SIM_CAMERA_FILE

# modules that add further `retrace sim` subcommands (add_sim_parser(sim_subparsers))
SIM_SUBCOMMAND_MODULES: tuple[str, ...] = ("server.commands.robot",)


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "sim", help="simulator tools (render frames, ...)", description=__doc__
    )
    sim_sub = parser.add_subparsers(dest="sim_command", metavar="SIM_COMMAND", required=True)
    add_render_parser(sim_sub)
    for module_name in SIM_SUBCOMMAND_MODULES:
        importlib.import_module(module_name).add_sim_parser(sim_sub)


def add_render_parser(sim_sub: Any) -> None:
    p: argparse.ArgumentParser = sim_sub.add_parser(
        "render",
        help="render one simulated camera frame",
        description="Write the raw donut frame (or, with --panorama, the unwarped panorama) "
        "seen at a pose; --list prints the worlds and conditions. Negative numbers: "
        "--pose=-5,0,90.",
    )
    p.add_argument("--list", action="store_true", help="print worlds and conditions, then exit")
    p.add_argument("--world", default="campus", help="world name (default campus)")
    p.add_argument("--seed", type=int, default=0, help="world and noise seed (default 0)")
    p.add_argument("--pose", metavar="X,Y,THETA_DEG", help="camera pose: metres, metres, degrees")
    p.add_argument(
        "--condition", default="12:37-sunny", help="lighting, HH:MM-sky (default 12:37-sunny)"
    )
    p.add_argument("--time", type=float, default=0.0, dest="t_s", help="simulation time (s)")
    p.add_argument("--pedestrians", type=int, default=0, help="number of walkers nearby")
    p.add_argument("--market", action="store_true", help="set up the market stalls")
    p.add_argument("--camera", type=Path, default=SIM_CAMERA_FILE, help="camera file (TOML)")
    p.add_argument(
        "--realism",
        choices=("easy", "campus"),
        default="campus",
        help="simulator preset (default campus); a single frame is taken at rest, so campus "
        "shows the terrain's tilt, drift, flare, dirt and the lab, not motion blur",
    )
    view = p.add_mutually_exclusive_group()
    view.add_argument(
        "--panorama",
        action="store_true",
        help="write the unwarped (grey) panorama of the raw frame",
    )
    view.add_argument(
        "--ideal",
        action="store_true",
        help="write the ideal colour panorama (no donut, noise or JPEG)",
    )
    p.add_argument("-o", "--output", type=Path, help="output image (PNG)")
    p.set_defaults(func=run_render)


def parse_pose(text: str) -> tuple[float, float, float]:
    """'X,Y,THETA_DEG' -> (x_m, y_m, theta_deg); ValueError with the expected form."""
    parts = [s.strip() for s in text.split(",")]
    try:
        if len(parts) != 3:
            raise ValueError
        x, y, th = (float(v) for v in parts)
    except ValueError:
        raise ValueError(f"--pose must be X,Y,THETA_DEG (three numbers), got {text!r}") from None
    return x, y, th


def run_render(args: argparse.Namespace) -> int:
    from server.sim.conditions import CONDITIONS, condition
    from server.sim.world import list_worlds

    if args.list:
        print("worlds: " + " ".join(list_worlds()))
        print("conditions: " + " ".join(CONDITIONS))
        return 0
    if args.pose is None or args.output is None:
        raise ValueError("render needs --pose X,Y,THETA_DEG and -o OUT.png (or --list)")
    x, y, th = parse_pose(args.pose)
    cond = condition(args.condition)

    import math

    import cv2

    from core.camera import build_unwarp_map
    from core.image import unwarp
    from core.types import Pose2D
    from server.formats import read_camera_model
    from server.sim.occluders import Occluders, crowd
    from server.sim.realism import realism
    from server.sim.render import Renderer
    from server.sim.terrain import build_terrain
    from server.sim.world import build_world

    preset = realism(args.realism)
    world = build_world(args.world, seed=args.seed, indoor=preset.indoor)
    model = read_camera_model(args.camera)
    people = crowd(world, args.pedestrians, seed=args.seed, near=(x, y), radius_m=30.0)
    renderer = Renderer(
        world,
        model,
        cond,
        seed=args.seed,
        occluders=Occluders(pedestrians=people, market=args.market),
        options=preset.render_options(),
        terrain=build_terrain(world, preset.terrain, seed=args.seed),
    )
    pose = Pose2D(x, y, math.radians(th))
    if args.ideal:
        image = renderer.render_panorama(pose, args.t_s)
    else:
        image = renderer.render_raw(pose, args.t_s)
        if args.panorama:
            image = unwarp(image, build_unwarp_map(model, image.shape))
    args.output.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.output), image):
        raise ValueError(f"could not write {args.output}")
    print(f"wrote {args.output} ({image.shape[1]}x{image.shape[0]})")
    return 0
