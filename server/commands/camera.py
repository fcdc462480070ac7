"""`retrace camera fit|check`: make and check a camera file (DESIGN section 2).

    retrace camera fit IMAGE... [-o camera.toml] [--json] [--forward-deg DEG] [--cue CUE]
    retrace camera check (--robot URL --video SOURCE | --sim) --camera FILE
                         [--turn-deg 30] [--write | -o OUT] [--json]

`fit` finds the mirror centre and the usable annulus (inner edge: the camera's own
reflection or the mirror's hole; outer edge: inside the rim, and inside the frame) in one
or more raw frames of one camera. `--json` prints one JSON document
{"center_px": [x, y], "radius_px": [inner, outer], "residual_px", "frames_used", ...}
(progress goes to stderr). `-o` writes a camera file with the fit and the default
elevation range; `forward_deg` (unless given with `--forward-deg`) and
`bearing_clockwise` are flagged as still to be set. A faint rim needs several frames in
which the scene changes (the "motion" cue, chosen automatically).

`check` turns the robot on the spot by `--turn-deg` (odometry) and compares with the shift
of the panorama unwarped through FILE: the sign says whether `bearing_clockwise` is right,
the ratio whether the azimuth scale is; a shift that varies with the bearing hints at a
wrong centre (its estimated error is reported). `--write` rewrites FILE with the bearing
corrected (`-o OUT` writes OUT instead). `--sim`
runs it on the built-in simulator, whose camera is `server/data/sim_camera.toml` (so a FILE
with the wrong bearing is caught). Exit status 0 when FILE (as written) is right, 1 when
the check found it wrong.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "camera",
        help="fit the mirror and check the bearing: make a camera file",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="camera_command", metavar="ACTION", required=True)

    fit = sub.add_parser("fit", help="fit the mirror centre and annulus in raw frames")
    fit.add_argument("images", metavar="IMAGE", nargs="+", help="raw frames of one camera")
    fit.add_argument("-o", "--output", metavar="FILE", help="write a camera file (TOML)")
    fit.add_argument("--json", action="store_true", help="print one JSON document")
    fit.add_argument(
        "--forward-deg", type=float, metavar="DEG",
        help="raw-image angle (deg, CCW from +x as displayed) that looks straight ahead",
    )
    fit.add_argument(
        "--cue", choices=("auto", "edges", "motion"), default="auto",
        help="edges of each frame, or what changes over >= 3 frames (default auto)",
    )
    fit.set_defaults(func=run_fit)

    check = sub.add_parser("check", help="check bearing_clockwise by turning on the spot")
    where = check.add_mutually_exclusive_group(required=True)
    where.add_argument("--robot", metavar="URL", help="P3-AT pyserial URL")
    where.add_argument("--sim", action="store_true", help="use the built-in simulator")
    check.add_argument("--video", metavar="SOURCE", help="camera: device index, file or URL")
    check.add_argument("--camera", metavar="FILE", required=True, help="camera file to check")
    check.add_argument(
        "--turn-deg", type=float, default=30.0, help="turn, deg CCW (5..80, default 30)"
    )
    check.add_argument("--rate-dps", type=float, default=15.0, help="turn rate, deg/s (15)")
    out = check.add_mutually_exclusive_group()
    out.add_argument("--write", action="store_true", help="rewrite FILE corrected")
    out.add_argument("-o", "--output", metavar="OUT", help="write the corrected file to OUT")
    check.add_argument("--json", action="store_true", help="print one JSON document")
    check.set_defaults(func=run_check)


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def run_fit(args: argparse.Namespace) -> int:
    import cv2

    from core.mirror_fit import MirrorFitError, MirrorNotFound, fit_mirror
    from server.services.camera_setup import (
        fit_record,
        format_camera_file,
        model_from_fit,
        write_camera_file,
    )

    frames = []
    for path in args.images:
        image = cv2.imread(path, cv2.IMREAD_COLOR)
        if image is None:
            raise FileNotFoundError(f"cannot read image {path!r}")
        frames.append(image)
    _log(f"fitting the mirror in {len(frames)} frame(s) ...")
    try:
        fit = fit_mirror(frames, cue=args.cue)
    except MirrorFitError as error:
        hint = ""
        if len(frames) < 3 and isinstance(error, MirrorNotFound):
            hint = " (a faint rim needs >= 3 frames in which the scene changes)"
        raise ValueError(f"{error}{hint}") from error
    for i in fit.disagreeing:
        _log(f"{args.images[i]}: its own fit disagrees with the others; left out")
    for warning in fit.warnings:
        _log(f"warning: {warning}")
    record = fit_record(fit, args.images)
    if args.output:
        model = model_from_fit(fit, forward_deg=args.forward_deg)
        pending = ["bearing_clockwise"] + ([] if args.forward_deg is not None else ["forward_deg"])
        header = [
            f"Camera file from `retrace camera fit` ({fit.cue} cue, {len(fit.frames_used)} "
            f"frame(s), residual {fit.residual_px:.2f} px).",
            "The radii are the usable annulus, mapped linearly onto the default elevation range.",
        ]
        write_camera_file(args.output, format_camera_file(model, header=header, pending=pending))
        _log(f"wrote {args.output}")
        record["camera_file"] = args.output
    if args.json:
        print(json.dumps(record))
    else:
        cx, cy = record["center_px"]
        r0, r1 = record["radius_px"]
        print(
            f"centre ({cx:.2f}, {cy:.2f}) px, usable radii {r0:.2f} .. {r1:.2f} px, "
            f"residual {record['residual_px']:.2f} px, {record['frames_used']} frame(s) used "
            f"({fit.cue} cue)"
        )
    return 0


def run_check(args: argparse.Namespace) -> int:
    import time

    from server.formats import read_camera_model
    from server.services.camera_setup import (
        TurnRig,
        format_camera_file,
        turn_check,
        write_camera_file,
    )

    model = read_camera_model(args.camera)
    if args.robot and not args.video:
        raise ValueError("--robot needs --video SOURCE (the camera)")
    closers: list[Any] = []
    try:
        if args.sim:
            from server.sim.hardware import SimHardware

            _log("starting the simulator ...")
            sim = SimHardware(world_name="campus", seed=0)
            sim.open()
            closers.append(sim.close)
            robot: Any = sim.robot
            camera: Any = sim.camera
        else:
            from server.config import CameraSettings, RobotSettings, Settings
            from server.drivers.camera import OpenCvCamera
            from server.hardware import make_robot

            settings = Settings(
                hardware="p3at",
                robot=RobotSettings(url=args.robot),
                camera=CameraSettings(source=args.video, camera_file=Path(args.camera)),
            )
            robot = make_robot(settings)
            robot.open()
            closers.append(robot.close)
            camera = OpenCvCamera(args.video)
            camera.open()
            closers.append(camera.close)
        rig = TurnRig(
            read_frame=lambda: camera.read().image,
            heading_rad=lambda: float(robot.state().theta_rad),
            turn=lambda w: robot.set_velocity(0.0, w) if w else robot.stop(),
            sleep=time.sleep,
        )
        _log(f"turning {args.turn_deg:+.0f} deg on the spot ...")
        result = turn_check(rig, model, turn_deg=args.turn_deg, rate_dps=args.rate_dps)
    finally:
        for close in reversed(closers):
            try:
                close()
            except Exception as error:  # closing must run to the end
                _log(f"warning: closing failed: {error}")
    record = result.record()
    target = Path(args.camera) if args.write else (Path(args.output) if args.output else None)
    written = None
    if target is not None:
        header = [
            "Camera file checked by `retrace camera check`: "
            + result.check.summary().replace("\n", " "),
        ]
        written = write_camera_file(target, format_camera_file(result.corrected, header=header))
        _log(f"wrote {written}")
    record["written"] = None if written is None else str(written)
    if args.json:
        print(json.dumps(record))
    else:
        print(result.check.summary())
        fix = "written" if written else "use --write to correct it"
        if not result.check.bearing_ok:
            print(f"bearing_clockwise should be "
                  f"{'true' if result.corrected.bearing_clockwise else 'false'} ({fix})")
        elif result.suggested_center_px is not None:
            cx, cy = result.suggested_center_px
            print(f"hint: center_px may be about [{cx:.1f}, {cy:.1f}]; fit it again "
                  "(`retrace camera fit`) and check again")
    c = result.check
    ok = (c.bearing_ok or written is not None) and c.scale_ok
    return 0 if ok else 1
