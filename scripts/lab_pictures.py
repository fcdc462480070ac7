"""The README's picture of the lab (`docs/img/sim-pano-lab.png`): unwarped raw frames of
the `campus` preset driving into the lab at 0.6 m/s, 12:37 sunny, outside the door, in the
corridor and in the hall (the auto-gain lagging across the door).

    .venv/bin/python scripts/lab_pictures.py [OUT.png]
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

from core.camera import build_unwarp_map
from core.image import unwarp
from core.types import Pose2D
from server.data import SIM_CAMERA_FILE
from server.formats import read_camera_model
from server.sim.lab import DOOR_Y_M, FOOTPRINT_M
from server.sim.realism import realism
from server.sim.render import Renderer
from server.sim.terrain import build_terrain
from server.sim.world import build_world

SHOW_AT_X_M = (FOOTPRINT_M[0] - 3.0, FOOTPRINT_M[0] + 1.0, FOOTPRINT_M[0] + 4.0, -8.0)


def main(out: Path) -> None:
    preset = realism("campus")
    world = build_world("campus", seed=0, indoor=True)
    model = read_camera_model(SIM_CAMERA_FILE)
    renderer = Renderer(
        world,
        model,
        "12:37-sunny",
        options=preset.render_options(),
        terrain=build_terrain(world, preset.terrain, seed=0),
    )
    rows = []
    x, t_s = FOOTPRINT_M[0] - 15.0, 0.0
    maps = None
    for stop in SHOW_AT_X_M:
        while x < stop:
            raw = renderer.render_raw(Pose2D(x, DOOR_Y_M, 0.0), t_s)
            x, t_s = x + 0.15, t_s + 0.25
        maps = maps or build_unwarp_map(model, raw.shape)
        pano = unwarp(raw, maps)
        rows.append(cv2.resize(pano, (pano.shape[1] * 3, pano.shape[0] * 3), cv2.INTER_CUBIC))
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), np.concatenate(rows, axis=0))
    print(f"wrote {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "docs/img/sim-pano-lab.png"))
