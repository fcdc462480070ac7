"""Reference selection, routes and parameters."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from core.errors import InvalidRoute
from core.image import normalise_patches, reference_template
from core.params import NavParams, ParallaxParams, SelectionParams
from core.references import ArraySource
from core.route import Route, crop_strips
from core.selection import TeachingLog, select_references
from server.formats import read_nav_params


def _log(poses: np.ndarray, h: int = 20, w: int = 72) -> TeachingLog:
    n = poses.shape[0]
    rng = np.random.default_rng(0)
    steps = np.r_[0.0, np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))]
    dist = np.cumsum(steps)
    return TeachingLog(
        panoramas=rng.integers(0, 256, (n, h, w), dtype=np.uint8),
        poses=poses,
        wheels=np.stack([dist, dist], axis=1),
        stamps=np.arange(n) * 0.25,
    )


def _straight_then_turn() -> np.ndarray:
    """5 m straight in 5 cm steps, then a 90 deg left turn of radius 1 m, then 2 m."""
    pts = [(x, 0.0, 0.0) for x in np.arange(0.0, 5.0, 0.05)]
    for a in np.arange(0.0, math.pi / 2, 0.05):
        pts.append((5.0 + math.sin(a), 1.0 - math.cos(a), a))
    for y in np.arange(1.0, 3.0, 0.05):
        pts.append((6.0, y, math.pi / 2))
    return np.array(pts)


def test_references_every_35_cm_on_a_straight() -> None:
    poses = np.array([(x, 0.0, 0.0) for x in np.arange(0.0, 10.0, 0.05)])
    sel = select_references(_log(poses), SelectionParams())
    gaps = np.diff(sel.distances_m)
    assert np.all(gaps[:-1] >= 0.35 - 1e-9) and np.all(gaps <= 0.40 + 1e-9)
    assert sel.indices[0] == 0 and sel.indices[-1] == poses.shape[0] - 1
    assert not sel.sharp_turn.any()


def test_references_every_5_degrees_in_a_turn_and_sharp_turn_labels() -> None:
    poses = _straight_then_turn()
    sel = select_references(_log(poses), SelectionParams())
    theta = poses[sel.indices, 2]
    in_turn = (poses[sel.indices, 0] > 5.05) & (poses[sel.indices, 1] < 0.95)
    assert np.all(np.degrees(np.abs(np.diff(theta[in_turn]))) <= 5.0 + 3.0)
    # curvature 57 deg/m > 30 deg/m: the turn is sharp, the first straight is not
    assert sel.sharp_turn[in_turn].all()
    assert not sel.sharp_turn[poses[sel.indices, 0] < 4.0].any()


def test_selection_is_rerunnable_with_other_parameters() -> None:
    log = _log(_straight_then_turn())
    dense = select_references(log, SelectionParams(max_separation_m=0.1))
    sparse = select_references(log, SelectionParams(max_separation_m=1.0, max_rotation_deg=20))
    assert dense.count > 2 * sparse.count
    lax = select_references(log, SelectionParams(sharp_turn_deg_per_m=90.0))
    assert not lax.sharp_turn.any()


def test_teaching_log_validation() -> None:
    good = _log(np.array([(0.0, 0, 0), (1.0, 0, 0)]))
    with pytest.raises(ValueError, match="poses must have shape"):
        TeachingLog(good.panoramas, good.poses[:, :2], good.wheels, good.stamps)
    with pytest.raises(ValueError, match="NaN"):
        TeachingLog(good.panoramas, good.poses * np.nan, good.wheels, good.stamps)
    with pytest.raises(ValueError, match="uint8"):
        TeachingLog(good.panoramas.astype(float), good.poses, good.wheels, good.stamps)
    with pytest.raises(InvalidRoute, match="at least 2 frames"):
        TeachingLog(good.panoramas[:1], good.poses[:1], good.wheels[:1], good.stamps[:1])
    still = TeachingLog(good.panoramas, np.zeros((2, 3)), np.zeros((2, 2)), good.stamps)
    with pytest.raises(InvalidRoute, match="fewer than 2 references"):
        select_references(still, SelectionParams())


def test_route_round_trips_through_arrays(tmp_path: Path) -> None:
    params = NavParams()
    log = _log(_straight_then_turn(), h=30, w=360)
    sel = select_references(log, params.selection)
    route = Route.build(log, sel, params)
    assert route.n_references == sel.count
    assert route.length_m == pytest.approx(sel.distances_m[-1])
    path = tmp_path / "route.npz"
    np.savez_compressed(path, **route.to_arrays())
    with np.load(path) as data:
        again = Route.from_arrays(dict(data))
    np.testing.assert_array_equal(again.strips, route.strips)
    np.testing.assert_array_equal(again.sharp_turn, route.sharp_turn)
    assert route.rear_strips is not None and again.rear_strips is not None
    np.testing.assert_array_equal(again.rear_strips, route.rear_strips)
    assert again.rear_fov_deg == route.rear_fov_deg == params.parallax.rear_fov_deg
    assert again.length_m == route.length_m and again.nbytes == route.nbytes
    # ~H x (W/2 + patch) bytes per reference: 30 x 196 in front, 30 x 106 behind
    assert route.nbytes < route.n_references * (30 * (196 + 106) + 200)


def test_route_without_rear_strips_round_trips_and_reads_version_1() -> None:
    params = replace(NavParams(), parallax=ParallaxParams(rear_fov_deg=0.0))
    log = _log(_straight_then_turn(), h=30, w=360)
    route = Route.build(log, select_references(log, params.selection), params)
    assert route.rear_strips is None and route.rear_fov_deg == 0.0
    arrays = route.to_arrays()
    assert "rear_strips" not in arrays
    arrays["format_version"] = np.asarray([1])  # routes saved before the rear strips
    again = Route.from_arrays(arrays)
    assert again.rear_strips is None
    np.testing.assert_array_equal(again.strips, route.strips)
    arrays["format_version"] = np.asarray([99])
    with pytest.raises(InvalidRoute, match="version 99"):
        Route.from_arrays(arrays)


def test_rear_strips_are_the_front_strips_of_the_half_turned_panorama() -> None:
    params = NavParams()
    log = _log(_straight_then_turn(), h=30, w=360)
    sel = select_references(log, params.selection)
    route = Route.build(log, sel, params)
    turned = np.roll(log.panoramas[sel.indices], 180, axis=2)
    rear_image = replace(params.image, template_fov_deg=params.parallax.rear_fov_deg)
    assert route.rear_strips is not None
    np.testing.assert_array_equal(route.rear_strips, crop_strips(turned, rear_image))
    with pytest.raises(InvalidRoute, match="rear strips must have shape"):
        replace(route, references=ArraySource(route.strips, route.rear_strips[:, :, 1:]))


@pytest.mark.parametrize("template_rows", [0, 50])
def test_route_template_equals_the_full_panorama_template(template_rows: int) -> None:
    """From the stored strip or the whole panorama, normalised over the full height and
    then cut to the template's rows: the same template."""
    params = NavParams()
    params = replace(params, image=replace(params.image, template_rows=template_rows))
    log = _log(np.array([(0.0, 0, 0), (0.5, 0, 0), (1.0, 0, 0)]), h=70, w=360)
    route = Route.build(log, select_references(log, params.selection), params)
    full = reference_template(normalise_patches(log.panoramas[1], params.image), params.image)
    assert full.shape == (template_rows or 70, 180)
    np.testing.assert_allclose(route.template(1, params.image), full, atol=1e-5)


def test_route_needs_two_references() -> None:
    params = NavParams()
    pano = np.zeros((1, 20, 360), np.uint8)
    with pytest.raises(InvalidRoute, match="at least 2 references"):
        Route.from_panoramas(pano, np.array([0.0]), params)
    with pytest.raises(InvalidRoute, match="lack"):
        Route.from_arrays({"format_version": np.array([1])})
    with pytest.raises(InvalidRoute, match="positive length"):
        Route.from_panoramas(np.zeros((2, 20, 360), np.uint8), np.array([1.0, 1.0]), params)


def test_params_defaults_are_the_papers() -> None:
    p = NavParams()
    assert p.method == "zk"
    assert p.image.patch_px == 17 and p.image.search_deg == 38.0
    assert p.icc.peak_window_deg == 21.0 and p.icc.n_references == 11
    assert p.localisation.state_spacing_m == 0.07
    assert p.orientation.gate_chi2 == 3.84
    assert (p.steering.gain, p.steering.v_straight_mps, p.steering.v_turn_mps) == (1.5, 0.6, 0.45)
    assert (p.selection.max_separation_m, p.selection.max_rotation_deg) == (0.35, 5.0)


def test_params_from_toml_and_errors(tmp_path: Path) -> None:
    path = tmp_path / "nav.toml"
    path.write_text(
        'method = "matsumoto"\n[steering]\ngain = 2\n[selection]\nmax_rotation_deg = 3\n'
    )
    p = read_nav_params(path)
    assert p.method == "matsumoto" and p.steering.gain == 2.0
    assert p.selection.max_rotation_deg == 3.0 and p.selection.max_separation_m == 0.35
    assert NavParams.from_dict(p.to_dict()) == p
    with pytest.raises(ValueError, match="unknown key"):
        NavParams.from_dict({"steering": {"gian": 1.0}})
    with pytest.raises(ValueError, match="unknown parameter group"):
        NavParams.from_dict({"stearing": {}})
    with pytest.raises(ValueError, match="method must be one of"):
        NavParams(method="nearest")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="odd integer"):
        NavParams.from_dict({"image": {"patch_px": 16}})
    with pytest.raises(ValueError, match="must be a number"):
        NavParams.from_dict({"steering": {"gain": "fast"}})


def test_wrapped_headings_are_unwrapped() -> None:
    # a left turn through +180 deg, reported wrapped to (-pi, pi]
    angles = np.linspace(math.radians(150), math.radians(210), 40)
    poses = np.stack([np.cos(angles) * 2, np.sin(angles) * 2, angles], axis=1)
    wrapped = poses.copy()
    wrapped[:, 2] = (wrapped[:, 2] + math.pi) % (2 * math.pi) - math.pi
    a = select_references(_log(poses), SelectionParams())
    b = select_references(_log(wrapped), SelectionParams())
    np.testing.assert_array_equal(a.indices, b.indices)
    route = Route.build(_log(wrapped, w=360), b, NavParams())
    assert np.all(np.abs(np.diff(route.poses[:, 2])) < math.radians(7))
