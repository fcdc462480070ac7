"""`retrace match`: orientation difference of images against a reference (paper Eq. 9).

    retrace match REFERENCE CURRENT... [--camera FILE | --unwarped] [--json]

With `--camera` the images are raw donut frames unwarped through the camera file (default:
the simulator's, `server/data/sim_camera.toml`); with `--unwarped` they are already
panoramas (any size, full 360 deg wide, all the same size).
`shift_deg` is current heading - reference heading (deg, CCW positive), from the highest
ICC peak within the search range (default +/-38 deg), refined by a parabola; `peak` is the
peak score (1 = identical); `variance_deg2` its Eq. 15 variance. `--json` prints one object
per line: {"current", "shift_deg", "peak", "variance_deg2"} (null when no peak was found).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "match", help="orientation difference of images against a reference",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("reference", metavar="REFERENCE", help="reference image")
    parser.add_argument("current", metavar="CURRENT", nargs="+", help="image(s) to compare")
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--camera", metavar="FILE", help="camera file (TOML) for raw frames (default: simulator's)"
    )
    source.add_argument(
        "--unwarped", action="store_true", help="the images are already 360 deg panoramas"
    )
    parser.add_argument("--params", metavar="FILE", help="navigation parameters (TOML)")
    parser.add_argument(
        "--search-deg", type=float, metavar="DEG", help="search range either side (<= 90)"
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per line")
    parser.set_defaults(func=run)


def _read(path: str, grey: bool) -> Any:
    import cv2

    image = cv2.imread(path, cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"cannot read image {path!r}")
    return image


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from core.camera import UnwarpMap, build_unwarp_map
    from core.icc import match_panoramas
    from core.image import unwarp
    from core.params import NavParams
    from server.formats import read_camera_model, read_nav_params

    params = read_nav_params(args.params) if args.params else NavParams()
    image_params = params.image
    if args.search_deg is not None:
        image_params = replace(image_params, search_deg=float(args.search_deg))
    from server.data import SIM_CAMERA_FILE

    model = None if args.unwarped else read_camera_model(args.camera or SIM_CAMERA_FILE)
    maps: dict[tuple[int, ...], UnwarpMap] = {}

    def panorama(path: str) -> Any:
        image = _read(path, grey=model is None)
        if model is None:
            return image
        shape = tuple(image.shape)
        if shape not in maps:
            maps[shape] = build_unwarp_map(model, shape)
        return unwarp(image, maps[shape])

    reference = panorama(args.reference)
    for path in args.current:
        current = panorama(path)
        if current.shape != reference.shape:
            raise ValueError(
                f"{path}: panorama is {current.shape[1]}x{current.shape[0]}, the reference "
                f"is {reference.shape[1]}x{reference.shape[0]}"
            )
        res = match_panoramas(reference, current, image_params, params.icc)

        def value(x: float) -> float | None:
            return round(float(x), 4) if math.isfinite(x) else None

        record = {
            "current": path,
            "shift_deg": value(res.shift_deg),
            "peak": value(res.peak),
            "variance_deg2": value(res.variance_deg2),
        }
        if args.json:
            print(json.dumps(record), flush=True)
        elif record["shift_deg"] is None and record["peak"] is not None:
            print(f"{path}: no match (peak {record['peak']:.3f} over every row, but none near "
                  f"it in the top {image_params.orientation_rows} rows)")
        elif record["shift_deg"] is None:
            print(f"{path}: no match (no ICC peak within the search range)")
        else:
            print(
                f"{path}: shift {record['shift_deg']:+.2f} deg  peak {record['peak']:.3f}  "
                f"variance {record['variance_deg2']:.2f} deg^2"
            )
    return 0
