"""Reference selection service: stored sets rebuild the core's Route exactly."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from core.params import NavParams
from core.route import Route
from core.selection import select_references
from core.types import Pose2D
from server.services.errors import InvalidRequest, NotFound
from server.services.references import (
    count_turns,
    load_route,
    select_and_store,
    selection_params,
    teaching_log,
)
from server.store import RouteStore, TeachFrame


def fill_route(store: RouteStore, n: int = 60, step_m: float = 0.05) -> int:
    """A taught route: straight 1.5 m then a left arc, 70 x 360 textured panoramas."""
    rng = np.random.default_rng(7)
    world = rng.integers(0, 256, (70, 720), dtype=np.uint8)
    rid = store.create_route("synthetic")
    x = y = th = 0.0
    left = right = 0.0
    for i in range(n):
        turn = 0.0 if i < 30 else math.radians(3.0)
        dl = step_m - 0.25 * turn
        dr = step_m + 0.25 * turn
        if i:
            left += dl
            right += dr
            th += turn
            x += step_m * math.cos(th)
            y += step_m * math.sin(th)
        pano = np.roll(world, -i * 3, axis=1)[:, :360].copy()
        store.add_teach_frame(
            rid, TeachFrame(0.1 * i, x, y, th, left, right, pano, Pose2D(x, y, th))
        )
    store.finish_route(rid)
    return rid


def test_stored_lossless_set_rebuilds_route_build_exactly(tmp_path: Path) -> None:
    params = NavParams()
    with RouteStore.open_in(tmp_path) as store:
        rid = fill_route(store)
        summary = select_and_store(store, rid, params, codec="png")
        log = teaching_log(store, rid)
        sel = select_references(log, params.selection)
        expected = Route.build(log, sel, params)
        got = load_route(store, summary.reference_set_id)
        assert summary.count == sel.count == got.n_references
        assert summary.sharp_references == int(sel.sharp_turn.sum()) > 1
        assert summary.sharp_turns == 1  # the one arc, however many references it labels
        assert summary.length_m == pytest.approx(expected.length_m)
        assert summary.bytes_per_km == pytest.approx(summary.bytes / (summary.length_m / 1000))
        np.testing.assert_array_equal(got.strips, expected.strips)
        assert got.rear_strips is not None and expected.rear_strips is not None
        np.testing.assert_array_equal(got.rear_strips, expected.rear_strips)
        assert got.rear_fov_deg == expected.rear_fov_deg == params.parallax.rear_fov_deg
        np.testing.assert_array_equal(got.distances_m, expected.distances_m)
        np.testing.assert_array_equal(got.poses, expected.poses)
        np.testing.assert_array_equal(got.sharp_turn, expected.sharp_turn)
        np.testing.assert_array_equal(got.profile_distance_m, expected.profile_distance_m)
        np.testing.assert_array_equal(got.profile_theta_rad, expected.profile_theta_rad)
        assert got.panorama_width == 360 and got.patch_px == params.image.patch_px


def test_lossy_reference_codec_is_smaller_and_close(tmp_path: Path) -> None:
    params = NavParams()
    with RouteStore.open_in(tmp_path) as store:
        rid = fill_route(store)
        png = select_and_store(store, rid, params, codec="png")
        webp = select_and_store(store, rid, params, codec="webp:90")
        exact = load_route(store, png.reference_set_id)
        lossy = load_route(store, webp.reference_set_id)
        assert store.latest_reference_set(rid).id == webp.reference_set_id  # type: ignore[union-attr]
        err = np.abs(lossy.strips.astype(int) - exact.strips.astype(int))  # read from the store
    assert webp.count == png.count and webp.bytes < png.bytes
    assert webp.params["codec"] == "webp:90"
    assert err.mean() < 20  # random texture is the worst case for a lossy codec


def test_other_parameters_select_other_sets(tmp_path: Path) -> None:
    params = NavParams()
    with RouteStore.open_in(tmp_path) as store:
        rid = fill_route(store)
        dense = select_and_store(
            store, rid, params, selection_params(params.selection, 0.1, 5.0), codec="png"
        )
        sparse = select_and_store(
            store, rid, params, selection_params(params.selection, 0.7, 30.0), codec="png"
        )
    assert dense.count > sparse.count >= 2
    assert dense.params["selection"]["max_separation_m"] == 0.1


def test_bad_requests(tmp_path: Path) -> None:
    params = NavParams()
    with RouteStore.open_in(tmp_path) as store:
        with pytest.raises(NotFound):
            select_and_store(store, 99, params)
        rid = store.create_route("one frame")
        store.add_teach_frame(rid, TeachFrame(0, 0, 0, 0, 0, 0, np.zeros((70, 360), np.uint8)))
        with pytest.raises(InvalidRequest, match="at least 2"):
            select_and_store(store, rid, params)
        with pytest.raises(InvalidRequest):
            selection_params(params.selection, max_separation_m=-1.0)
        with pytest.raises(NotFound):
            load_route(store, 1234)


def test_sharp_turns_count_runs_of_sharp_references() -> None:
    assert count_turns([]) == 0
    assert count_turns([False, True, True, True, False]) == 1
    assert count_turns([True, False, True, True, False, False, True]) == 3
