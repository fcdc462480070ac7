"""`retrace import BAG --image-topic T --odom-topic T [--camera FILE | --unwarped] [--name N]`.

Makes a taught route of a recorded drive of any robot: a ROS 1 `.bag`, a ROS 2 bag folder
(sqlite3 or MCAP storage), a plain `.mcap` file, or a `.zip` of one of those (read with
`rosbags`; see `server.services.exchange.bag_import`). Raw catadioptric frames are unwarped
with `--camera` (default: the settings' `camera.camera_file`); `--unwarped` takes the images as
panoramas already. Prints the new route (`--json`: `{"route_id", "frames", "length_m",
"images_read", "images_outside_odometry", "format"}`). Exit status 2 on errors, with the
reason and the topics the recording has; no route is left behind then.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "import", help="make a route of a ROS 1/2 bag or MCAP recording", description=__doc__
    )
    parser.add_argument("bag", metavar="BAG", help="the recording (file or ROS 2 bag folder)")
    parser.add_argument("--image-topic", required=True, metavar="TOPIC", help="camera images")
    parser.add_argument("--odom-topic", required=True, metavar="TOPIC", help="nav_msgs/Odometry")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--camera", metavar="FILE", help="camera file (DESIGN section 2)")
    source.add_argument(
        "--unwarped", action="store_true", help="the images are 360-degree panoramas already"
    )
    parser.add_argument("--name", metavar="NAME", help="route name (default: the file's name)")
    parser.add_argument(
        "--db", metavar="DIR", help="routes database folder (default: settings routes_db)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from core.params import NavParams
    from server.config import Settings
    from server.formats import read_camera_model
    from server.services.errors import ServiceError
    from server.services.exchange import bag_import
    from server.services.exchange.service import import_settings
    from server.services.params import ServiceParams
    from server.store import RouteStore

    bag = Path(args.bag)
    if not bag.exists():
        raise FileNotFoundError(f"no such recording: {bag}")
    settings = Settings()
    folder = Path(args.db).expanduser() if args.db is not None else settings.routes_db
    camera_file = Path(args.camera) if args.camera else settings.camera.camera_file
    if camera_file is None and not args.unwarped:
        raise ValueError("raw frames need --camera FILE (or --unwarped for panoramas)")
    camera = None if camera_file is None else read_camera_model(camera_file)
    shape = bag_import.DEFAULT_PANORAMA if camera is None else (camera.height_px, camera.width_px)
    store = RouteStore.open_in(folder)
    try:
        result = bag_import.import_recording(
            store,
            bag,
            image_topic=args.image_topic,
            odom_topic=args.odom_topic,
            name=args.name or bag.stem or bag.name,
            settings=import_settings(
                ServiceParams(),
                NavParams(),
                camera=None if args.unwarped else camera,
                unwarped=bool(args.unwarped),
                panorama_shape=shape,
            ),
        )
    except ServiceError as error:
        raise ValueError(str(error)) from error
    finally:
        store.close()
    if args.json:
        print(json.dumps({k: getattr(result, k) for k in result.__slots__}))
    else:
        print(
            f"route {result.route_id}: {result.frames} frames, {result.length_m:.2f} m "
            f"(from {result.images_read} images of a {result.format} recording)"
        )
    return 0
