"""A route read by window from the store navigates and localises bit for bit as the same
route held in memory (issue 19): the in-memory route is the oracle."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from core.global_localisation import LocaliseParams, RouteIndex, localise
from core.navigator import Navigator
from core.params import NavParams
from core.references import ArraySource
from core.route import crop_rear_strips, crop_strips
from core.types import OdometryIncrement
from server.services.references import load_route
from server.store import ReferenceEntry, RouteStore, TeachFrame
from server.store.references import StoreReferences
from tests.core.synthetic import FeatureWorld

PARAMS = NavParams()
SPACING_M = 0.35
LENGTH_M = 30.0


def heading(s: np.ndarray) -> np.ndarray:
    """The taught heading along the route (rad): a gentle S."""
    return 0.3 * np.sin(s / 8.0)


def pose_at(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y (m) of the route at along-route distances `s` (fine numerical integral)."""
    fine = np.linspace(0.0, LENGTH_M + 1.0, 8001)
    th = heading(fine)
    ds = np.diff(fine, prepend=0.0)
    x, y = np.cumsum(ds * np.cos(th)), np.cumsum(ds * np.sin(th))
    return np.interp(s, fine, x), np.interp(s, fine, y), heading(s)


@pytest.fixture(scope="module")
def world() -> FeatureWorld:
    return FeatureWorld.random(seed=11, n=300, length_m=LENGTH_M)


@pytest.fixture(scope="module")
def stored(world: FeatureWorld, tmp_path_factory: pytest.TempPathFactory) -> Iterator[
    tuple[RouteStore, int]
]:
    """A store with one route: a teaching frame and a reference every 0.35 m (png strips,
    front | rear, as `select_and_store` writes them)."""
    d = np.arange(0.0, LENGTH_M + 1e-9, SPACING_M)
    x, y, th = pose_at(d)
    panos = np.stack([
        world.panorama(float(a), float(b), float(c)) for a, b, c in zip(x, y, th, strict=True)
    ])
    rear, rear_fov = crop_rear_strips(panos, PARAMS)
    assert rear is not None
    images = np.concatenate([crop_strips(panos, PARAMS.image), rear], axis=2)
    store = RouteStore(tmp_path_factory.mktemp("windowed") / "db.sqlite", synchronous="NORMAL")
    rid = store.create_route("s-curve")
    tiny = np.zeros((1, 1), np.uint8)
    store.add_teach_frames(
        rid,
        (TeachFrame(0.5 * i, x[i], y[i], th[i], d[i], d[i], tiny) for i in range(d.shape[0])),
    )
    store.finish_route(rid)
    meta = {
        "patch_px": PARAMS.image.patch_px,
        "template_fov_deg": PARAMS.image.template_fov_deg,
        "rear_fov_deg": rear_fov,
        "panorama_width": panos.shape[2],
        "panorama_height": panos.shape[1],
    }
    entries = [ReferenceEntry(i, float(d[i]), False) for i in range(d.shape[0])]
    rec = store.add_reference_set(rid, meta, entries, images, length_m=float(d[-1]), codec="png")
    yield store, rec.id
    store.close()


@pytest.fixture(scope="module")
def drive(world: FeatureWorld) -> list[tuple[np.ndarray, OdometryIncrement]]:
    """A drive along the route 0.12 m to the left, turned 3 deg, 0.15 m a frame."""
    s = np.arange(0.0, LENGTH_M - 1.0, 0.15)
    x, y, th = pose_at(s)
    x, y = x - 0.12 * np.sin(th), y + 0.12 * np.cos(th)
    out = []
    for i in range(s.shape[0]):
        pano = world.panorama(float(x[i]), float(y[i]), float(th[i]) + 0.05, noise=2.0,
                              rng=np.random.default_rng(i))
        step = 0.15 if i else 0.0
        out.append((pano, OdometryIncrement(step, step, float(th[i] - th[i - 1]) if i else 0.0)))
    return out


def assert_identical(a: Any, b: Any, where: str) -> None:
    """Every field of two frozen results equal bit for bit (NaN equals NaN)."""
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_identical(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), where
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert a == b, where


@pytest.mark.parametrize("method", ["zk", "matsumoto"])
def test_navigation_over_the_windowed_route_is_bit_identical(
    drive: list[tuple[np.ndarray, OdometryIncrement]], stored: tuple[RouteStore, int],
    method: str,
) -> None:
    store, set_id = stored
    params = PARAMS.with_method(method)
    oracle = load_route(store, set_id, windowed=False)
    assert isinstance(oracle.references, ArraySource)
    windowed = load_route(store, set_id)
    refs = windowed.references
    assert isinstance(refs, StoreReferences)
    # small blocks and cache: the drive crosses blocks, evicts and misses many times
    small = StoreReferences(
        store, set_id, n_references=refs.n_references, height=refs.front_shape[0],
        front_width=refs.front_shape[1], rear_width=(refs.rear_shape or (0, 0))[1],
        block=8, capacity=3, ahead=1,
    )
    windowed = dataclasses.replace(windowed, references=small)
    nav_a, nav_b = Navigator(oracle, params), Navigator(windowed, params)
    state_a, state_b = nav_a.initial_state(), nav_b.initial_state()
    distance = 0.0
    for k, (pano, odom) in enumerate(drive):
        state_a, out_a = nav_a.step(state_a, pano, odom)
        state_b, out_b = nav_b.step(state_b, pano, odom)
        assert_identical(state_a, state_b, f"step {k} state")
        assert_identical(out_a, out_b, f"step {k} output")
        assert small.stats().cached_blocks <= 3
        distance = out_a.diagnostics.distance_m
    assert distance > LENGTH_M - 3.0  # it followed the route to its end
    s = small.stats()
    assert s.misses + s.waits >= 1 and s.hits > 0 and s.evicted > 0
    small.close()


def test_global_localisation_over_the_windowed_route_is_the_same(
    world: FeatureWorld, stored: tuple[RouteStore, int]
) -> None:
    store, set_id = stored
    oracle = load_route(store, set_id, windowed=False)
    windowed = load_route(store, set_id)
    refs = windowed.references
    assert isinstance(refs, StoreReferences)
    # coarse references every 0.35 m in chunks of 16, over budget: streamed on every query
    streaming = LocaliseParams(coarse_spacing_m=SPACING_M, index_budget_mb=0.25)
    kept_all = dataclasses.replace(streaming, index_budget_mb=16.0)
    index_a = RouteIndex(oracle, PARAMS, kept_all)
    index_b = RouteIndex(windowed, PARAMS, streaming, chunk=16)
    assert not index_a.streamed and index_b.streamed
    assert index_b.nbytes < index_a.nbytes / 100
    for s_m, turn in ((3.0, 0.0), (11.4, 0.2), (20.1, math.pi), (28.0, -0.3)):
        x, y, th = pose_at(np.array([s_m]))
        pano = world.panorama(float(x[0]), float(y[0]) + 0.1, float(th[0]) + turn)
        a = localise(oracle, pano, PARAMS, index=index_a, settings=kept_all)
        b = localise(windowed, pano, PARAMS, index=index_b, settings=streaming)
        assert_identical(a, b, f"localise at {s_m} m")
        assert a.on_route and abs(a.distance_m - s_m) < 0.3
    stats = refs.stats()
    assert stats.scanned > 0 and stats.cached_blocks <= refs.capacity
