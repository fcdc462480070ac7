"""`retrace serve`: the operator console (simulator by default)."""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "serve", help="start the operator console", description=__doc__
    )
    hardware = parser.add_mutually_exclusive_group()
    hardware.add_argument(
        "--sim", action="store_true", help="run on the built-in simulator (the default)"
    )
    hardware.add_argument(
        "--robot", metavar="URL", help="P3-AT serial link: /dev/ttyUSB0, socket://host:8101, ..."
    )
    parser.add_argument("--video", metavar="SOURCE", help="camera: device index, file or URL")
    parser.add_argument("--camera", metavar="FILE", help="camera file (TOML, DESIGN section 2)")
    parser.add_argument("--host", help="bind address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, help="port (default 8000)")
    parser.add_argument("--token", help="access token (required off loopback; generated if unset)")
    parser.add_argument(
        "--realism",
        choices=("easy", "campus"),
        help="simulator preset: easy (flat ground, still camera; the default) or campus "
        "(terrain, camera vibration, blur, drift, flare, dirt)",
    )
    parser.set_defaults(func=run)


def settings_from_args(args: argparse.Namespace) -> Any:
    """Settings from the environment/TOML file, overridden by the command line."""
    from server.config import Settings

    base = Settings()
    update: dict[str, Any] = {}
    if args.robot:
        if not args.camera:
            raise ValueError("--robot needs --camera FILE (the camera file)")
        update["hardware"] = "p3at"
        update["robot"] = base.robot.model_copy(update={"url": args.robot})
    elif args.sim:
        update["hardware"] = "sim"
    if args.realism is not None:
        if args.robot:
            raise ValueError("--realism applies to the simulator, not to --robot")
        update["sim"] = base.sim.model_copy(update={"realism": args.realism})
    camera_update: dict[str, Any] = {}
    if args.video is not None:
        camera_update["source"] = args.video
    if args.camera is not None:
        camera_update["camera_file"] = args.camera
    if camera_update:
        update["camera"] = base.camera.model_copy(update=camera_update)
    server_update: dict[str, Any] = {}
    for name in ("host", "port", "token"):
        if getattr(args, name) is not None:
            server_update[name] = getattr(args, name)
    if server_update:
        update["server"] = base.server.model_copy(update=server_update)
    return Settings.model_validate({**base.model_dump(), **_dump(update)})


def _dump(update: dict[str, Any]) -> dict[str, Any]:
    return {k: (v.model_dump() if hasattr(v, "model_dump") else v) for k, v in update.items()}


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from server.app import create_app

    settings = settings_from_args(args)
    app = create_app(settings)
    uvicorn.run(app, host=settings.server.host, port=settings.server.port, log_level="info")
    return 0
