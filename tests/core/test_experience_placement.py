"""Placing an experience's frames by image (`core.experience_placement`)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.experience_placement import (
    FrameMatch,
    candidates,
    match_reference,
    measurement_spectra,
    refine_pick,
)
from core.experiences import FramePick, heading_offsets
from core.params import NavParams
from core.route import Route
from tests.core.synthetic import FeatureWorld, blurred_texture, ghosted, texture_image


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1.0, 13.0), min_size=1, max_size=40),
    st.floats(0.01, 0.5),
)
def test_candidates_are_the_samples_within_the_radius(
    sample_d: list[float], radius: float
) -> None:
    d = np.arange(0.0, 12.0 + 1e-9, 0.35)
    route = Route.from_panoramas(np.zeros((d.size, 70, 360), np.uint8), d, NavParams())
    got = candidates(route, np.array(sample_d), radius)
    assert len(got) == d.size
    for i, ref_d in enumerate(d):  # the loop oracle
        want = [k for k, x in enumerate(sample_d) if abs(x - ref_d) <= radius]
        assert got[i].tolist() == want


@pytest.mark.parametrize("turn_deg", [0.0, 4.0, -7.0])
def test_the_frame_at_the_place_matches_best_and_its_shift_is_its_turn(
    route: Route, world: FeatureWorld, turn_deg: float
) -> None:
    """Darker frames 6 cm apart around reference 15 and turned `turn_deg`: the one taken at
    the place scores highest, and its shift is the turn. (With pixel noise of 1-4 grey
    levels drawn anew per frame this synthetic world's scores differ by less than the noise
    over 6 cm; the simulator's campus, measured in the module docstring, by more.)"""
    ref_d = float(route.distances_m[15])
    steps = np.arange(-2, 3) * 0.06
    turn = math.radians(turn_deg)
    panos = np.stack([(0.6 * world.panorama(ref_d + s, 0.0, turn)).astype(np.uint8)
                      for s in steps])
    spectra = measurement_spectra(panos, route.panorama_width, NavParams().image)
    m = match_reference(route, 15, list(spectra), np.zeros(steps.size), NavParams())
    assert int(np.argmax(m.scores)) == 2
    assert m.scores[2] > m.scores[0] and m.scores[2] > m.scores[4]
    assert math.degrees(m.shifts_rad[2]) == pytest.approx(turn_deg, abs=0.3)


@pytest.mark.parametrize("orientation_rows", [50, 0])
def test_the_shift_is_read_at_the_peak_the_score_took(orientation_rows: int) -> None:
    """As the navigator: a frame with a faint ghost 14 deg round in its top 50 rows, the
    shift expected at -9 deg (nearer the ghost): the score's peak over every row (the true
    shift, 0) chooses where the top rows' shift is read, not the prediction."""
    texture = blurred_texture(3)
    params = NavParams()
    params = replace(params, image=replace(params.image, orientation_rows=orientation_rows))
    d = np.arange(20) * 0.35
    route = Route.from_panoramas(np.stack([texture_image(texture)] * d.size), d, params)
    frames = np.stack([ghosted(texture, 14, 50)])
    spectra = measurement_spectra(frames, route.panorama_width, params.image)
    m = match_reference(route, 10, list(spectra), np.radians([-9.0]), params)
    assert abs(math.degrees(m.shifts_rad[0])) < 0.5
    assert m.scores[0] > 0.5


def test_a_frame_that_matches_nowhere_scores_zero(route: Route) -> None:
    flat = np.full((1, route.panorama_height, route.panorama_width), 128, np.uint8)
    spectra = measurement_spectra(flat, route.panorama_width, NavParams().image)
    m = match_reference(route, 3, list(spectra), np.zeros(1), NavParams())
    assert m.scores.tolist() == [0.0] and math.isnan(m.shifts_rad[0])


def test_refine_pick_takes_the_best_candidate_and_in_turns_its_measured_shift() -> None:
    d = np.array([0.0, 0.35, 0.7])
    theta = np.array([0.0, 0.3, 0.6])  # turning left: reference 1 lies in a sharp turn
    pano = np.zeros((3, 70, 360), np.uint8)
    route = Route.from_panoramas(
        pano, d, NavParams(), theta_rad=theta, sharp_turn=np.array([False, True, False])
    )
    # samples in the order taken: 3 near reference 0, 4 near reference 1 (in the turn;
    # their localised distances out of order, as a stalling estimate leaves them), 3 near 2
    sample_d = np.array([-0.05, 0.0, 0.05, 0.40, 0.30, 0.35, 0.25, 0.62, 0.70, 0.78])
    sample_th = np.linspace(0.01, 0.1, sample_d.size)
    pick = FramePick(np.array([1, 5, 8]), sample_d[[1, 5, 8]], np.zeros(3))
    cands = [np.array([0, 1, 2]), np.array([3, 4, 5, 6]), np.array([7, 8, 9])]
    matches = [
        FrameMatch(np.zeros(3), np.full(3, np.nan)),  # matches nowhere: keeps the pick
        # in the order taken the peak is sample 4 (sorted by the localised distances it
        # would be the second of four as well, but sample 3 would then be the last)
        FrameMatch(np.array([0.5, 0.7, 0.6, 0.4]), np.array([0.13, 0.12, 0.11, 0.14])),
        FrameMatch(np.array([0.4, 0.5, 0.6]), np.zeros(3)),  # rising to the end: no peak
    ]
    out = refine_pick(route, pick, sample_d, sample_th, cands, matches)
    assert out.samples.tolist() == [1, 4, 8]
    np.testing.assert_array_equal(out.distances_m, sample_d[[1, 4, 8]])
    by_theta = heading_offsets(route, sample_d[[1, 4, 8]], sample_th[[1, 4, 8]])
    # straight: theta_delta's offset; in the sharp turn the measured shift of the frame
    assert out.offsets_rad[0] == by_theta[0] and out.offsets_rad[2] == by_theta[2]
    assert out.offsets_rad[1] == 0.12
    with pytest.raises(ValueError, match="each of the 3"):
        refine_pick(route, pick, sample_d, sample_th, cands[:2], matches[:2])
    short = [matches[0], FrameMatch(np.zeros(2), np.zeros(2)), matches[2]]
    with pytest.raises(ValueError, match="reference 1"):
        refine_pick(route, pick, sample_d, sample_th, cands, short)


def test_two_places_never_share_a_frame_while_a_later_one_matches() -> None:
    """A stalled estimate put samples 3-5 near both references 1 and 2 (9 cm apart in a
    turn); the image picks sample 4 for both. Reference 2 then takes its best candidate
    taken after 4; reference 3, whose only candidate is earlier still, keeps its frame."""
    d = np.array([0.0, 0.35, 0.44, 0.8])
    route = Route.from_panoramas(np.zeros((4, 70, 360), np.uint8), d, NavParams())
    sample_d = np.array([0.0, 0.02, 0.30, 0.40, 0.40, 0.41, 0.47, 0.8])
    sample_th = np.zeros(sample_d.size)
    pick = FramePick(np.array([0, 4, 4, 7]), sample_d[[0, 4, 4, 7]], np.zeros(4))
    cands = [np.array([0, 1]), np.array([2, 3, 4, 5]), np.array([3, 4, 5, 6]), np.array([7])]
    matches = [
        FrameMatch(np.array([0.9, 0.8]), np.zeros(2)),
        FrameMatch(np.array([0.5, 0.6, 0.8, 0.7]), np.zeros(4)),  # peak at sample 4
        FrameMatch(np.array([0.6, 0.9, 0.5, 0.7]), np.zeros(4)),  # peak at 4; later: 6 > 5
        FrameMatch(np.array([0.9]), np.zeros(1)),
    ]
    out = refine_pick(route, pick, sample_d, sample_th, cands, matches)
    assert out.samples.tolist() == [0, 4, 6, 7]
    np.testing.assert_array_equal(out.distances_m, sample_d[[0, 4, 6, 7]])
    # no later candidate that matches: the shared frame stays
    stuck = [matches[0], matches[1], FrameMatch(np.array([0.6, 0.9, 0.0, 0.0]), np.zeros(4)),
             matches[3]]
    assert refine_pick(route, pick, sample_d, sample_th, cands, stuck).samples.tolist() == [
        0, 4, 4, 7
    ]


def test_heading_offsets_against_named_references_are_those_of_the_pick() -> None:
    d = np.array([0.0, 0.5, 1.0])
    theta = np.array([0.0, 0.2, 0.4])
    route = Route.from_panoramas(np.zeros((3, 70, 360), np.uint8), d, NavParams(), theta_rad=theta)
    sd, th = np.array([0.1, 0.6, 0.9]), np.array([0.01, 0.02, 0.03])
    named = heading_offsets(route, sd, th, np.array([0, 1, 2]))
    np.testing.assert_array_equal(named, heading_offsets(route, sd, th))
    # a sample 0.1 m past reference 1 against reference 2: the taught heading 0.04 on from 1
    one = heading_offsets(route, sd[1:2], th[1:2], np.array([2]))
    assert one[0] == pytest.approx(0.02 + 0.24 - 0.4, abs=1e-9)


def test_refine_pick_keeps_the_pick_with_too_few_candidates_or_a_peak_at_an_end() -> None:
    d = np.array([0.0, 0.35, 0.7])
    route = Route.from_panoramas(
        np.zeros((3, 70, 360), np.uint8), d, NavParams(), theta_rad=np.array([0.0, 0.3, 0.6]),
        sharp_turn=np.array([False, True, False]),
    )
    sample_d = np.array([0.0, 0.02, 0.33, 0.36, 0.69, 0.71, 0.73])
    sample_th = np.zeros(sample_d.size)
    pick = FramePick(np.array([0, 3, 5]), sample_d[[0, 3, 5]], np.full(3, 9.0))
    cands = [np.array([], np.intp), np.array([2, 3]), np.array([4, 5, 6])]
    matches = [
        FrameMatch(np.zeros(0), np.zeros(0)),  # no candidate at all
        FrameMatch(np.array([0.9, 0.1]), np.array([0.5, 0.6])),  # two: too few to judge
        FrameMatch(np.array([0.9, 0.5, 0.4]), np.array([0.1, 0.2, 0.3])),  # falls from the start
    ]
    out = refine_pick(route, pick, sample_d, sample_th, cands, matches)
    assert out.samples.tolist() == [0, 3, 5]
    # the turn's pick (sample 3) is a candidate: its measured shift is the offset
    assert out.offsets_rad[1] == 0.6
    # a turn's pick that is no candidate keeps theta_delta's offset
    out = refine_pick(route, pick, sample_d, sample_th,
                      [cands[0], np.array([2, 4]), cands[2]], matches)
    assert out.offsets_rad[1] == heading_offsets(route, sample_d[[3]], sample_th[[3]],
                                                 np.array([1]))[0]
