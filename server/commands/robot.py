"""`retrace robot status|drive|sim`: field check of the P3-AT serial link.

* ``retrace robot status --url URL [--json]``: name, class, subclass, battery, pose, sonar.
* ``retrace robot drive --url URL --v 0.2 --w 0 --seconds 2 [--json]``: drives, stops,
  waits until the robot is at rest and prints the final odometry.
* ``retrace robot sim [--tcp PORT | --pty]``: serves the simulated P3-AT standalone (for
  rehearsing a field check without a robot); also mounted as ``retrace sim robot``.

Every path out of `drive` (normal end, error, Ctrl-C, SIGTERM) stops the robot, disables the
motors and CLOSEs the connection.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

STATUS_KEYS = ("name", "class", "subclass", "battery_v", "x_m", "y_m", "theta_deg")
DRIVE_KEYS = ("x_m", "y_m", "theta_deg", "left_m", "right_m")


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "robot",
        help="field check of the P3-AT serial link",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="robot_command", metavar="ACTION", required=True)

    status = sub.add_parser("status", help="connect and print identity, battery, pose, sonar")
    _link_arguments(status)
    status.set_defaults(func=run_status)

    drive = sub.add_parser("drive", help="drive for a while, stop, print the odometry")
    _link_arguments(drive)
    drive.add_argument("--v", type=float, default=0.2, help="forward speed, m/s (default 0.2)")
    drive.add_argument("--w", type=float, default=0.0, help="turn rate, rad/s CCW (default 0)")
    drive.add_argument("--seconds", type=float, default=2.0, help="how long to drive (s)")
    drive.add_argument(
        "--max-speed", type=float, default=0.5, help="refuse faster commands, m/s (default 0.5)"
    )
    drive.set_defaults(func=run_drive)

    sim = sub.add_parser("sim", help="serve the simulated P3-AT over TCP or a pty")
    add_sim_robot_arguments(sim)
    sim.set_defaults(func=run_sim_robot)


def add_sim_parser(sim_subparsers: Any) -> None:
    """`retrace sim robot`: the hook of `server.commands.sim.SIM_SUBCOMMAND_MODULES`."""
    parser: argparse.ArgumentParser = sim_subparsers.add_parser(
        "robot",
        help="serve the simulated P3-AT over TCP (default 127.0.0.1:8101) or a pty",
        description="Serve the simulated P3-AT (ARCOS) standalone, e.g. to rehearse "
        "`retrace robot status/drive` without a robot. Stop with Ctrl-C.",
    )
    add_sim_robot_arguments(parser)
    parser.set_defaults(func=run_sim_robot)


def _link_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--url", required=True, help="pyserial URL: /dev/ttyUSB0, socket://host:8101, ..."
    )
    parser.add_argument("--baud", type=int, default=9600, help="initial baud rate (9600)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def add_sim_robot_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of the standalone simulated robot (shared with `retrace sim robot`)."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--tcp", type=int, metavar="PORT", help="listen on 127.0.0.1:PORT")
    where.add_argument("--pty", action="store_true", help="serve on a pseudo-terminal")
    parser.add_argument("--host", default="127.0.0.1", help="TCP bind address")
    parser.add_argument("--world", default="campus", help="world for slip and sonar ('none')")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--subclass", default="p3at", choices=["p3at", "p3at-sh"])
    parser.add_argument("--time-scale", type=float, default=1.0, help="sim s per wall s")


def _fail(args: argparse.Namespace, error: BaseException) -> int:
    print(f"retrace robot {args.robot_command}: error: {error}", file=sys.stderr)
    return 1


def run_status(args: argparse.Namespace) -> int:
    from server.drivers.errors import DriverError
    from server.drivers.p3at.driver import P3atRobot, signal_handlers

    robot = P3atRobot(args.url, baudrate=args.baud)
    try:
        with signal_handlers([robot]), robot:
            state = robot.wait_for_state()
            # Give the sonar ring a few cycles to report.
            for _ in range(3):
                state = robot.wait_for_state(newer_than=state.stamp_s)
            info = robot.info
            assert info is not None
    except DriverError as error:
        return _fail(args, error)
    result = {
        "name": info.name,
        "class": info.robot_class,
        "subclass": info.subclass,
        "battery_v": round(state.battery_v, 2),
        "x_m": round(state.x_m, 4),
        "y_m": round(state.y_m, 4),
        "theta_deg": round(math.degrees(state.theta_rad), 3),
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"robot     {info.name} ({info.robot_class} {info.subclass}) on {args.url}")
    print(f"battery   {state.battery_v:.1f} V   motors {'on' if state.motors_enabled else 'off'}")
    print(f"pose      x {state.x_m:.3f} m  y {state.y_m:.3f} m  theta {result['theta_deg']} deg")
    sonar = " ".join("--" if math.isnan(r) else f"{r:.2f}" for r in state.sonar_m)
    print(f"sonar (m) {sonar}")
    return 0


def run_drive(args: argparse.Namespace) -> int:
    from server.drivers.errors import DriverError
    from server.drivers.p3at.driver import P3atRobot, signal_handlers

    for name in ("v", "w", "seconds", "max_speed"):
        if not math.isfinite(getattr(args, name)):
            raise ValueError(f"--{name.replace('_', '-')} must be a finite number")
    if not 0 < args.seconds <= 600:
        raise ValueError("--seconds must be in (0, 600]")
    if abs(args.v) > args.max_speed:
        raise ValueError(f"--v {args.v} exceeds --max-speed {args.max_speed} m/s")
    robot = P3atRobot(args.url, baudrate=args.baud, max_speed_mps=args.max_speed)
    try:
        with signal_handlers([robot]), robot:
            robot.wait_for_state()
            end = time.monotonic() + args.seconds
            while time.monotonic() < end:
                robot.set_velocity(args.v, args.w)
                robot.state()  # raises LinkLost if the robot went silent
                time.sleep(min(0.1, max(0.0, end - time.monotonic())))
            robot.stop()
            state = _wait_at_rest(robot, timeout_s=5.0)
    except DriverError as error:
        return _fail(args, error)
    result = {
        "x_m": round(state.x_m, 4),
        "y_m": round(state.y_m, 4),
        "theta_deg": round(math.degrees(state.theta_rad), 3),
        "left_m": round(state.left_m, 4),
        "right_m": round(state.right_m, 4),
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"odometry  x {result['x_m']} m  y {result['y_m']} m  theta {result['theta_deg']} deg"
            f"  left {result['left_m']} m  right {result['right_m']} m"
        )
    return 0


def _wait_at_rest(robot: Any, *, timeout_s: float) -> Any:
    """The first status with both wheels at rest twice in a row (or the last one)."""
    deadline = time.monotonic() + timeout_s
    state = robot.wait_for_state()
    still = 0
    while time.monotonic() < deadline:
        state = robot.wait_for_state(newer_than=state.stamp_s)
        still = still + 1 if state.v_mps == 0.0 and state.omega_radps == 0.0 else 0
        if still >= 2:
            break
    return state


def run_sim_robot(args: argparse.Namespace) -> int:
    """Serve the simulated P3-AT until interrupted (Ctrl-C / SIGTERM)."""
    import signal

    from server.sim.arcos_server import ArcosServer
    from server.sim.robot_model import SimRobotModel

    world = None
    if args.world != "none":
        from server.sim.world import build_world

        world = build_world(args.world, seed=args.seed)
    model = SimRobotModel(world, seed=args.seed)
    server = ArcosServer(model, time_scale=args.time_scale, subclass=args.subclass)

    def terminate(signum: int, frame: object) -> None:
        raise SystemExit(0)

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        server.start()
        if args.pty:
            url = server.open_pty()
        else:
            port = server.serve_tcp(args.host, 8101 if args.tcp is None else args.tcp)
            url = f"socket://{args.host}:{port}"
        print(f"simulated P3-AT ({args.subclass}) serving on {url}", flush=True)
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        return 0
    finally:
        server.stop()
        signal.signal(signal.SIGTERM, previous)
