"""`core.junctions`: matches of one route's frames on another grouped into junctions
(known answers on hand-made matches)."""

from __future__ import annotations

import pytest

from core.junctions import (
    JunctionParams,
    Match,
    beside,
    junctions_of,
    merge,
    off_the_end,
    relative_heading_deg,
    sample_distances,
    stretches,
)

P = JunctionParams()


def m(a: float, b: float, rel: float = 0.0, margin: float = 0.3, peak: float = 0.8) -> Match:
    return Match(1, a, 2, b, rel, peak, margin)


def test_samples_cover_the_first_metre_closely_and_the_end() -> None:
    assert sample_distances(7.0, P) == [0.0, 0.5, 1.0, 2.0, 4.0, 6.0, 7.0]


def test_relative_heading_of_a_frame_found_facing_back_along_the_other_route() -> None:
    assert relative_heading_deg("forward", 30.0) == 30.0
    assert relative_heading_deg("reverse", 30.0) == -150.0


def test_a_crossing_is_one_junction_at_its_most_confident_match() -> None:
    matches = [m(8.0, 3.0, margin=0.02), m(10.0, 5.2, margin=0.12), m(11.0, 5.0, margin=0.4),
               m(12.0, 5.1, margin=0.15), m(30.0, 2.0, margin=0.01)]  # fmt: skip
    groups = stretches(matches, P)
    assert [[x.distance_a_m for x in g] for g in groups] == [[10.0, 11.0, 12.0]]
    assert junctions_of(groups[0], P) == [matches[2]]


def test_a_shared_path_gives_where_the_routes_join_and_part_not_where_they_have_parted() -> None:
    shared = [m(a, a - 12.0) for a in (12.0, 14.0, 16.0, 18.0, 20.0, 22.0, 24.0, 26.0)]
    parted = m(27.0, 14.2, rel=-90.0)  # a frame after A turned away, still like B nearby
    found = junctions_of(stretches([*shared, parted], P)[0], P)
    assert {x.distance_a_m for x in found} >= {12.0, 26.0}
    assert all(x.relative_heading_deg == 0.0 for x in found)


def test_frames_with_no_other_place_hold_a_shared_path_together_but_are_no_junctions() -> None:
    """Known answer from the simulator (route A turns left off B's line at 30 m): most of
    the shared path's frames had no other place to compare with (margin NaN, `alike`); the
    first frame after the turn had a margin of 0.40. Counting the alike ones as breaks made
    that frame a stretch of its own and a junction 0.51 m off; with them it is the turned
    end of one stretch and left out. A stretch of alike frames alone gives nothing."""
    nan = float("nan")
    shared = [m(12.0, 0.0, margin=0.49), m(14.0, 2.0, margin=0.6), m(16.0, 4.0, margin=0.41)]
    alike_at = (18.0, 20.0, 22.0, 24.0, 26.0, 28.0, 29.8)
    shared += [m(a, a - 12.0, margin=nan, peak=0.95) for a in alike_at]
    turned = m(30.04, 17.62, rel=59.0, margin=0.40, peak=0.90)
    groups = stretches([*shared, turned], P)
    assert len(groups) == 1 and groups[0][-1] == turned
    found = junctions_of(groups[0], P)
    # the confident frames within 3 m are one junction, the most confident of them
    assert [x.distance_a_m for x in found] == [14.0]
    only_alike = [m(a, a - 12.0, margin=nan, peak=0.95) for a in (18.0, 20.0, 22.0)]
    assert stretches(only_alike, P) == []
    # an alike frame bridges two confident ones 4 m apart (more than `gap_m`)
    assert len(stretches([m(10.0, 0.0), m(12.0, 2.0, margin=nan), m(14.0, 4.0)], P)) == 1


def test_a_long_stretch_gives_only_its_confident_matches_on_the_line() -> None:
    """Alike frames along b = a + 5 with one confident frame 0.6 m off the line: no junction
    (the routes have parted where the only confident frame stands); with one confident
    frame on the line as well, that one, whatever the off-line one's margin."""
    nan = float("nan")
    alike = [m(a, a + 5.0, margin=nan, peak=0.9) for a in (0.0, 2.0, 4.0, 6.0, 8.0)]
    off = m(10.0, 15.6, margin=0.4)
    (stretch,) = stretches([*alike, off], P)
    assert junctions_of(stretch, P) == []
    on = m(4.0, 9.0, margin=0.12)
    (stretch,) = stretches([*alike, on, off], P)
    assert junctions_of(stretch, P) == [on]
    with pytest.raises(ValueError, match="confident"):
        junctions_of(alike, P)


def test_a_frame_found_at_the_other_routes_end_from_inside_is_not_a_junction() -> None:
    assert off_the_end(m(7.8, 0.0), 50.0, 34.0, P)  # before B's start, B's first place
    assert not off_the_end(m(0.0, 12.0), 34.0, 50.0, P)  # B's own start inside A
    assert not off_the_end(m(0.0, 0.2), 30.0, 40.0, P)  # both start at one place


def test_matches_from_both_routes_merge_into_one_junction_per_place() -> None:
    from_a = m(12.0, 0.1, margin=0.2)
    from_b = Match(2, 0.0, 1, 11.9, 0.0, 0.9, 0.5)  # the same place, seen from route B
    far = m(30.0, 18.0, margin=0.1)
    merged = merge([from_a, from_b, far], P)
    assert len(merged) == 2 and merged[0] == from_b
    assert merged[1].route_a == 2 and merged[1].distance_a_m == pytest.approx(18.0)


def test_a_junction_whose_frame_stood_beside_the_other_route_is_none() -> None:
    """`beside`: the front-minus-rear shift of route A's frame against route B's place
    beyond 4 deg (`core.lateral_check`) means the routes run side by side there; within
    it, or not measured, the junction stands; seen from B it is the same."""
    p = JunctionParams()
    on = Match(1, 10.0, 2, 3.0, 0.0, 0.8, 0.3, parallax_deg=1.5)
    aside = Match(1, 10.0, 2, 3.0, 0.0, 0.8, 0.3, parallax_deg=-6.0)
    unknown = Match(1, 10.0, 2, 3.0, 0.0, 0.8, 0.3)
    assert not beside(on, p) and beside(aside, p) and not beside(unknown, p)
    assert beside(aside.flipped(), p) and aside.flipped().parallax_deg == -6.0
    assert not beside(aside, JunctionParams(max_parallax_deg=10.0))
