"""`core.start_stretch`: a start somewhere along a stretch whose views are alike, on the
synthetic feature world's straight 12 m route (references every 35 cm)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.global_localisation import Localisation, RouteIndex, localise
from core.params import NavParams
from core.route import Route
from core.start_stretch import Stretch, StretchParams, admit, find_stretch
from tests.core.synthetic import FeatureWorld, straight_route_panoramas

PARAMS = NavParams()
#: The frozen stretch: references 12..18 (4.2-6.3 m) all see the view at 5.25 m.
FROZEN = slice(12, 19)


@pytest.fixture(scope="module")
def frozen(world: FeatureWorld) -> tuple[Route, np.ndarray]:
    """The straight route with the view frozen over 4.2-6.3 m, and that view."""
    panoramas, d = straight_route_panoramas(world)
    view = world.panorama(5.25, 0.0, 0.0)
    panoramas = panoramas.copy()
    panoramas[FROZEN] = view
    return Route.from_panoramas(panoramas, d, PARAMS), view


def test_a_frozen_stretch_is_found_whole(frozen: tuple[Route, np.ndarray]) -> None:
    """Known answer: the frame matches the 7 references of the frozen stretch alike (peak
    ~1), and no other; the stretch runs 4.2-6.3 m, its middle 5.25 m."""
    route, view = frozen
    found = localise(route, view, PARAMS)
    stretch = find_stretch(route, view, PARAMS, found)
    d = route.distances_m
    assert np.array_equal(stretch.distances_m[stretch.members], d[FROZEN])
    assert stretch.lo_m == pytest.approx(4.2)
    assert stretch.hi_m == pytest.approx(6.3)
    assert stretch.centre_m == pytest.approx(5.25)
    assert np.all(stretch.front_peaks[stretch.members] > 0.99)
    assert np.all(stretch.rear_peaks[stretch.members] > 0.99)
    assert stretch.best_peak > 0.99


def test_on_an_ordinary_route_the_stretch_is_short(world: FeatureWorld, route: Route) -> None:
    """Where the views change along the route, only the references next to the frame's
    place are within `peak_delta` of the best: the stretch is at most 0.7 m and holds the
    truth."""
    index = RouteIndex(route, PARAMS)
    for x in (2.1, 5.6, 9.1):
        frame = world.panorama(x, 0.0, 0.0)
        found = localise(route, frame, PARAMS, index=index)
        stretch = find_stretch(route, frame, PARAMS, found)
        assert stretch.length_m <= 0.7 + 1e-9, (x, stretch.distances_m[stretch.members])
        assert stretch.lo_m - 1e-9 <= x <= stretch.hi_m + 1e-9


def _found(**changes: float) -> Localisation:
    base = Localisation(
        on_route=False, distance_m=320.6, direction="forward", heading_deg=2.0, peak=0.38,
        index=7, second_peak=0.30, second_distance_m=299.0, margin=0.08, coarse_peak=0.4,
        shift_deg=2.0, parallax_deg=0.5,
    )  # fmt: skip
    return replace(base, **changes)  # type: ignore[arg-type]


def _stretch(front: list[float], rear: list[float], start_m: float = 318.0) -> Stretch:
    f = np.array(front)
    return Stretch(
        distances_m=start_m + 0.35 * np.arange(f.shape[0]),
        front_peaks=f,
        rear_peaks=np.array(rear),
        members=f >= f.max() - StretchParams().peak_delta,
    )


def test_admit_starts_in_the_middle_with_the_spread() -> None:
    """Known answer: a frontal peak of 0.38 (below the 0.40 gate) with a rear peak of 0.46
    at the same reference is 0.42 of evidence: admitted, in the middle of the stretch,
    +/- half its length, everything else as found."""
    stretch = _stretch([0.30, 0.37, 0.38, 0.36, 0.30], [0.4, 0.45, 0.46, 0.44, 0.4])
    admitted = admit(_found(), stretch)
    assert admitted is not None
    assert admitted.on_route
    assert admitted.distance_m == pytest.approx(318.0 + 0.35 * 2)  # members 1..3
    assert admitted.spread_m == pytest.approx(0.35)
    assert (admitted.heading_deg, admitted.direction, admitted.parallax_deg) == (2.0, "forward",
                                                                                 0.5)  # fmt: skip


@pytest.mark.parametrize(
    ("found", "front", "rear", "why"),
    [
        (_found(margin=0.04), [0.38, 0.39], [0.5, 0.5], "another place as good"),
        (_found(), [0.36, 0.37], [0.40, 0.41], "too little evidence"),
        (_found(), [0.36, 0.37], [-1.0, -1.0], "no rear and a low front peak"),
        (_found(), [0.39] * 19, [0.5] * 19, "longer than max_length_m"),
    ],
)
def test_admit_refuses(
    found: Localisation, front: list[float], rear: list[float], why: str
) -> None:
    assert admit(found, _stretch(front, rear)) is None, why


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=1, max_size=40),
    st.floats(0.001, 0.2),
)
def test_property_the_stretch_is_every_reference_near_the_best(
    peaks: list[float], delta: float
) -> None:
    """The members are exactly the references within `delta` of the best peak, so the
    best is one of them and the stretch spans them all."""
    p = np.array(peaks)
    stretch = _stretch_of(p, delta)
    best = int(np.argmax(p))
    assert stretch.members[best]
    assert np.all(p[stretch.members] >= p.max() - delta)
    assert np.all(p[~stretch.members] < p.max() - delta)
    d = stretch.distances_m[stretch.members]
    assert stretch.length_m == pytest.approx(d.max() - d.min())
    assert stretch.best_peak >= p.max() - 1e-12


def _stretch_of(peaks: np.ndarray, delta: float) -> Stretch:
    from core.start_stretch import _members

    return Stretch(
        distances_m=0.35 * np.arange(peaks.shape[0]),
        front_peaks=peaks,
        rear_peaks=np.full(peaks.shape[0], -1.0),
        members=_members(peaks, delta),
    )


def test_params_are_checked() -> None:
    for name in ("window_m", "peak_delta", "max_length_m"):
        with pytest.raises(ValueError, match=name):
            StretchParams(**{name: 0.0})
        with pytest.raises(ValueError, match=name):
            StretchParams(**{name: math.nan})
