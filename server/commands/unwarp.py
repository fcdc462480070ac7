"""`retrace unwarp`: remap a raw donut frame to an azimuth x elevation panorama.

    retrace unwarp IMAGE --camera FILE -o OUT.png [--normalised]

Writes the grey panorama (camera file's [unwarp] size; column c looks at bearing
(c + 0.5) 360 / W - 180 deg, clockwise from ahead; row 0 highest). `--normalised` writes the
patch-normalised panorama instead, scaled to 0..255 for viewing (+/-3 sigma).
"""

from __future__ import annotations

import argparse
from typing import Any


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "unwarp", help="unwarp a raw donut frame to a panorama", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("image", metavar="IMAGE", help="raw camera frame")
    parser.add_argument("--camera", metavar="FILE", required=True, help="camera file (TOML)")
    parser.add_argument("-o", "--output", metavar="OUT.png", required=True, help="output image")
    parser.add_argument(
        "--normalised", action="store_true", help="write the patch-normalised panorama"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np

    from core.camera import build_unwarp_map
    from core.image import normalise_patches, unwarp
    from core.params import ImageParams
    from server.formats import read_camera_model

    model = read_camera_model(args.camera)
    image = cv2.imread(args.image, cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"cannot read image {args.image!r}")
    raw = np.asarray(image, np.uint8)
    pano = unwarp(raw, build_unwarp_map(model, raw.shape))
    if args.normalised:
        norm = normalise_patches(pano, ImageParams())
        pano = np.clip(128.0 + norm * (127.0 / 3.0), 0, 255).astype(np.uint8)
    if not cv2.imwrite(args.output, pano):
        raise ValueError(f"cannot write {args.output!r} (unknown extension?)")
    print(f"{args.output}: {pano.shape[1]} x {pano.shape[0]} panorama")
    return 0
