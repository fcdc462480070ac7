"""Bearing self-check: a turn on the spot is a pure panorama shift of known sign."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from core.camera import CameraModel, build_unwarp_map
from core.camera_check import (
    centre_error_px,
    corrected_model,
    judge_turn,
    rotation_shift_deg,
    sector_shifts_deg,
    suggested_center_px,
)
from core.image import unwarp
from core.types import Pose2D
from server.sim.render import Renderer
from server.sim.world import build_world


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(build_world("plaza", 0), CameraModel(), "13:57-overcast")


@pytest.mark.parametrize("k", [-40, -7, 0, 3, 25, 90])
def test_a_rolled_panorama_gives_the_design_shift(renderer: Renderer, k: int) -> None:
    pano = renderer.render_panorama(Pose2D(0, 0, 0), grey=True)
    shift, peak = rotation_shift_deg(pano, np.roll(pano, k, axis=1))
    assert shift == pytest.approx(k * 360 / pano.shape[1], abs=0.3)  # DESIGN section 2
    assert peak > 0.99


def test_the_turn_sign_tells_a_wrong_bearing(renderer: Renderer) -> None:
    right = CameraModel()
    wrong = replace(right, bearing_clockwise=False)
    before = renderer.render_raw(Pose2D(0, 0, 0.0), 0.0)
    after = renderer.render_raw(Pose2D(0, 0, math.radians(30.0)), 0.0)  # 30 deg CCW
    for model, ok in ((right, True), (wrong, False)):
        umap = build_unwarp_map(model, before.shape)
        shift, peak = rotation_shift_deg(unwarp(before, umap), unwarp(after, umap))
        check = judge_turn(30.0, shift, peak)
        assert check.bearing_ok is ok and check.scale_ok and peak > 0.5
        assert shift == pytest.approx(30.0 if ok else -30.0, abs=1.0)
        fixed = corrected_model(model, check)
        assert fixed.bearing_clockwise is True  # the simulator's camera is clockwise
        assert ("WRONG" in check.summary()) is not ok


def test_judge_turn_scale_and_bad_input() -> None:
    check = judge_turn(-30.0, -24.0, 0.8)
    assert check.bearing_ok and check.scale == pytest.approx(0.8) and not check.scale_ok
    assert "azimuth scale is 0.80" in check.summary()
    with pytest.raises(ValueError, match="at least 5"):
        judge_turn(2.0, 2.0, 1.0)
    with pytest.raises(ValueError, match="finite"):
        judge_turn(math.nan, 2.0, 1.0)
    with pytest.raises(ValueError, match="equal"):
        rotation_shift_deg(np.zeros((70, 360), np.uint8), np.zeros((70, 180), np.uint8))


@pytest.mark.parametrize(("offset", "turn_deg"), [((6.0, 0.0), 30.0), ((-3.0, 4.0), -25.0)])
def test_a_wrong_centre_shows_as_a_bearing_dependent_shift(
    renderer: Renderer, offset: tuple[float, float], turn_deg: float
) -> None:
    before = renderer.render_raw(Pose2D(0, 0, 0.0), 0.0)
    after = renderer.render_raw(Pose2D(0, 0, math.radians(turn_deg)), 0.0)
    for error in ((0.0, 0.0), offset):
        model = replace(CameraModel(), center_px=(322.0 + error[0], 242.0 + error[1]))
        umap = build_unwarp_map(model, before.shape)
        pb, pa = unwarp(before, umap), unwarp(after, umap)
        shift, peak = rotation_shift_deg(pb, pa)
        sectors = sector_shifts_deg(pb, pa, shift)
        estimate = centre_error_px(sectors, shift, model)
        assert estimate == pytest.approx(error, abs=1.0)
        check = judge_turn(turn_deg, shift, peak, centre_error=estimate)
        assert check.bearing_ok and check.centre_ok is (error == (0.0, 0.0))
        hint = suggested_center_px(model, check)
        assert (hint is None) is (error == (0.0, 0.0))
        if hint is not None:
            assert hint == pytest.approx((322.0, 242.0), abs=1.0)
    assert "centre looks" in check.summary()
