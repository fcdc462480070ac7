"""Real catadioptric donuts: a rotation of the raw frame about the mirror centre is
recovered as an azimuth shift within 0.5 deg.

Images: pyomniunwarp's example.jpg (MIT, a test dependency) and, when present,
../shared/data/real-omni/MiniOmni*.jpg. Camera files: tests/core/data/*.toml (how they were
estimated is written in each file). With `bearing_clockwise = true` a counter-clockwise
rotation of the raw image (as displayed) by a moves every bearing by -a, so the current
heading relative to the reference is -a.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from core.camera import build_unwarp_map
from core.icc import match_panoramas
from core.image import unwarp
from core.params import IccParams, ImageParams
from server.formats import read_camera_model
from tests.conftest import SHARED_DIR, require_shared

DATA = Path(__file__).parent / "data"
ANGLES = (-25.0, -10.0, -3.0, 3.0, 10.0, 25.0)


def _pyomniunwarp_example() -> Path | None:
    try:
        import pyomniunwarp
    except ImportError:
        return None
    path = Path(pyomniunwarp.__file__).parent / "data" / "example.jpg"
    return path if path.exists() else None


def _cases() -> list[tuple[str, Path | None, Path]]:
    cases: list[tuple[str, Path | None, Path]] = [
        ("pyomniunwarp-example", _pyomniunwarp_example(), DATA / "pyomniunwarp_camera.toml")
    ]
    for i in (1, 4, 8, 12):
        path = SHARED_DIR / "data" / "real-omni" / f"MiniOmni{i}.jpg"
        cases.append((f"MiniOmni{i}", path, DATA / "miniomni_camera.toml"))
    return cases


@pytest.mark.parametrize("name, image, camera", _cases(), ids=[c[0] for c in _cases()])
def test_rotated_real_donut_is_recovered_within_half_a_degree(
    name: str, image: Path | None, camera: Path
) -> None:
    if image is None:
        pytest.skip(f"{name}: pyomniunwarp ships no example image")
    require_shared(image)
    raw = cv2.imread(str(image), cv2.IMREAD_COLOR)
    assert raw is not None
    model = read_camera_model(camera)
    umap = build_unwarp_map(model, raw.shape)
    reference = unwarp(raw, umap)
    errors = []
    for angle in ANGLES:
        rot = cv2.getRotationMatrix2D(model.center_px, angle, 1.0)
        rotated = cv2.warpAffine(raw, rot, (raw.shape[1], raw.shape[0]), flags=cv2.INTER_LINEAR)
        res = match_panoramas(reference, unwarp(rotated, umap), ImageParams(), IccParams())
        errors.append(res.shift_deg - (-angle))
        assert res.peak > 0.5
    assert np.max(np.abs(errors)) < 0.5, errors
