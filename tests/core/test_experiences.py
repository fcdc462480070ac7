"""Experiences (issue 18): picking a run's frames for the route's places, and the navigator
matching every experience and using the best one per place."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.experiences import Experience, ExperienceGap, pick_frames, place_tolerances_m
from core.navigator import Navigator
from core.params import NavParams
from core.references import ArraySource
from core.route import Route, crop_rear_strips, crop_strips
from core.types import OdometryIncrement
from tests.core.synthetic import ROUTE_LENGTH_M, FeatureWorld, straight_route_panoramas


def relit(world: FeatureWorld, seed: int) -> FeatureWorld:
    """The same places under another light: every feature's brightness drawn anew (shadows
    and highlights fall elsewhere; patch normalisation cannot undo it)."""
    f = world.features.copy()
    f[:, 4] = np.random.default_rng(seed).uniform(-1.0, 1.0, f.shape[0])
    return FeatureWorld(f)


def experience_of(
    panoramas: np.ndarray, params: NavParams, offsets_rad: np.ndarray, label: str = "dusk"
) -> Experience:
    rear, _fov = crop_rear_strips(panoramas, params)
    return Experience(
        ArraySource(crop_strips(panoramas, params.image), rear), offsets_rad, label
    )


@pytest.fixture(scope="module")
def dusk(world: FeatureWorld) -> FeatureWorld:
    return relit(world, seed=11)


def drive(
    nav: Navigator, world: FeatureWorld, *, heading_rad: float = 0.0, steps: int = 30
) -> list:
    """Open loop along y = 0 at `heading_rad`, 15 cm a step; the step outputs."""
    state = nav.initial_state(0.0, theta_delta_rad=heading_rad)
    outs = []
    for i in range(steps):
        x = 0.15 * i
        pano = world.panorama(x, 0.0, heading_rad, rng=np.random.default_rng(i), noise=2.0)
        odom = OdometryIncrement(0.15 if i else 0.0, 0.15 if i else 0.0, 0.0)
        state, out = nav.step(state, pano, odom)
        outs.append((x, out))
    return outs


# ------------------------------------------------------------------ picking frames
def test_pick_frames_takes_the_nearest_sample_and_its_heading_offset() -> None:
    params = NavParams()
    d = np.array([0.0, 0.5, 1.0, 1.5])
    theta = np.array([0.0, 0.0, 0.2, 0.4])  # the taught route turns left after 0.5 m
    pano = np.zeros((4, 70, 360), np.uint8)
    route = Route.from_panoramas(pano, d, params, theta_rad=theta)
    samples_d = np.array([0.02, 0.26, 0.49, 1.04, 1.46, 1.52])
    samples_th = np.array([0.01, 0.5, 0.02, -0.03, 0.05, 0.3])
    pick = pick_frames(route, samples_d, samples_th)
    assert pick.samples.tolist() == [0, 2, 3, 5]  # 1.52 is nearer 1.5 than 1.46
    # the offset: theta_delta plus the taught heading at the sample minus at the place
    h = lambda x: np.interp(x, d, theta)  # noqa: E731
    expected = [samples_th[s] + h(samples_d[s]) - h(d[i]) for i, s in enumerate(pick.samples)]
    np.testing.assert_allclose(pick.offsets_rad, expected, atol=1e-9)
    assert pick.offsets_rad[2] == pytest.approx(-0.03 + 0.016, abs=1e-9)


def test_pick_frames_names_the_places_a_run_did_not_cover() -> None:
    params = NavParams()
    d = np.arange(0.0, 3.01, 0.35)
    route = Route.from_panoramas(np.zeros((d.size, 70, 360), np.uint8), d, params)
    covered = np.arange(0.0, 1.4, 0.06)  # the run ended at 1.38 m of 2.8 m
    with pytest.raises(ExperienceGap, match="no frame near 4 of the route's 9 places") as err:
        pick_frames(route, covered, np.zeros_like(covered))
    assert err.value.missing == (5, 6, 7, 8)
    assert "5..8 (1.75..2.80 m)" in str(err.value)
    with pytest.raises(ValueError, match="finite"):
        pick_frames(route, np.array([0.0, math.nan]), np.zeros(2))
    with pytest.raises(ValueError, match="non-empty"):
        pick_frames(route, np.zeros(0), np.zeros(0))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(0.01, 1.0), min_size=1, max_size=12))
def test_every_picked_sample_lies_within_the_place_tolerance(gaps: list[float]) -> None:
    d = np.concatenate([[0.0], np.cumsum(gaps)])
    route = Route.from_panoramas(np.zeros((d.size, 70, 360), np.uint8), d, NavParams())
    samples = np.arange(0.0, d[-1] + 0.03, 0.05)
    pick = pick_frames(route, samples, np.zeros_like(samples))
    tol = place_tolerances_m(d)
    assert np.all(np.abs(pick.distances_m - d) <= np.minimum(tol, 0.025 + 1e-9))


# ------------------------------------------------------------------ navigator
def test_an_experience_must_align_with_the_route(route: Route, world: FeatureWorld) -> None:
    params = NavParams()
    pano, _d = straight_route_panoramas(world)
    short = experience_of(pano[:-1], params, np.zeros(pano.shape[0] - 1))
    with pytest.raises(ValueError, match="references"):
        Navigator(route, params, experiences=(short,))
    with pytest.raises(ValueError, match="offsets_rad"):
        experience_of(pano, params, np.zeros(3))


def test_an_identical_experience_changes_nothing(route: Route, world: FeatureWorld) -> None:
    """A copy of the teaching as a second experience: every score ties, the teaching wins
    each tie, and every output is bit for bit the teaching's alone."""
    params = NavParams()
    pano, _d = straight_route_panoramas(world)
    twin = experience_of(pano, params, np.zeros(pano.shape[0]))
    alone = drive(Navigator(route, params), world, heading_rad=math.radians(3.0))
    both = drive(Navigator(route, params, experiences=(twin,)), world,
                 heading_rad=math.radians(3.0))
    for (_, a), (_, b) in zip(alone, both, strict=True):
        da, db = a.diagnostics, b.diagnostics
        assert a.command == b.command and a.progress == b.progress
        assert da.distance_m == db.distance_m and da.theta_delta_rad == db.theta_delta_rad
        assert da.parallax_rad == db.parallax_rad
        np.testing.assert_array_equal(da.peak_scores, db.peak_scores)
        np.testing.assert_array_equal(da.belief, db.belief)
        assert not db.ref_experiences.any() and db.experience_a == db.experience_b == 0
        assert db.experience_best.shape == (2,) and db.experience_best[0] == db.experience_best[1]
    assert alone[-1][1].diagnostics.experience_best.shape == (1,)


@pytest.mark.parametrize("method", ["zk", "matsumoto"])
def test_a_dark_frame_matches_the_dark_experience_a_bright_one_the_teaching(
    route: Route, world: FeatureWorld, dusk: FeatureWorld, method: str
) -> None:
    params = NavParams().with_method(method)
    pano, _d = straight_route_panoramas(dusk)
    nav = Navigator(route, params, experiences=(experience_of(pano, params, np.zeros(len(pano))),))
    for scene, want in ((dusk, 1), (world, 0)):
        outs = drive(nav, scene, steps=25)
        used_a = np.array([o.diagnostics.experience_a for _, o in outs[3:]])
        assert np.mean(used_a == want) > 0.9, used_a
        compared = np.concatenate([o.diagnostics.ref_experiences for _, o in outs[3:]])
        assert np.mean(compared == want) > 0.7
        best = np.array([o.diagnostics.experience_best for _, o in outs[3:]])
        assert np.median(best[:, want]) > np.median(best[:, 1 - want]) + 0.1
        errors = [abs(o.diagnostics.distance_m - x) for x, o in outs[5:]]
        # Matsumoto's estimate moves from reference to reference (35 cm apart)
        assert max(errors) < (0.15 if method == "zk" else 0.4)
        assert all(o.localisation_ok for _, o in outs[5:])


def test_the_dark_scene_alone_against_the_teaching_matches_poorly(
    route: Route, dusk: FeatureWorld
) -> None:
    """What the experience is for: without it the relit scene's peaks are far lower."""
    outs = drive(Navigator(route, NavParams()), dusk, steps=25)
    assert np.median([o.diagnostics.best_score for _, o in outs[3:]]) < 0.5


@pytest.mark.parametrize("method", ["zk", "matsumoto"])
def test_a_turned_experience_frame_gives_the_heading_through_its_offset(
    route: Route, dusk: FeatureWorld, method: str
) -> None:
    """The dusk experience was taken turned 6 deg CCW of the teaching (offset +6 deg); a
    robot turned 3 deg CCW sees it turned -3 deg, and theta_delta = -3 + 6 = 3 deg."""
    params = NavParams().with_method(method)
    d = np.arange(0.0, ROUTE_LENGTH_M + 1e-9, 0.35)
    offset = math.radians(6.0)
    pano = np.stack([dusk.panorama(x, 0.0, offset) for x in d])
    exp = experience_of(pano, params, np.full(d.size, offset))
    nav = Navigator(route, params, experiences=(exp,))
    outs = drive(nav, dusk, heading_rad=math.radians(3.0), steps=25)
    used = [o.diagnostics.experience_a for _, o in outs[5:]]
    assert all(e == 1 for e in used)
    theta_a = np.degrees([o.diagnostics.theta_a_rad for _, o in outs[5:]])
    assert np.max(np.abs(theta_a - 3.0)) < 0.6
    est = np.degrees([o.diagnostics.theta_delta_rad for _, o in outs[5:]])
    assert np.max(np.abs(est - 3.0)) < 0.6
    if method == "zk":  # front and rear against the same turned frame: no parallax from it
        par = [o.diagnostics.parallax_a_rad for _, o in outs[5:]]
        finite = np.array([p for p in par if math.isfinite(p)])
        assert finite.size and np.max(np.abs(np.degrees(finite))) < 1.0
