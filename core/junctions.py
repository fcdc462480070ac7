"""Junctions between taught routes from global localisation matches (not in the paper).

A frame of route A taught at distance a, localised on route B (`core.global_localisation`)
with confidence, says (A at a) is the same place as (B at b) with a relative heading. Frames
are sampled along A; consecutive confident (or `alike`) matches (along A, and along B by
as much) are one stretch where the routes meet: a crossing gives a short stretch, a shared
path a long one. A short stretch gives one junction (its best confident match), a long one
also the ends of its confident matches on the shared line (`junctions_of`). Matches found
from both routes' frames are merged.

Relative heading (deg, CCW positive): route A's direction of travel at a minus route B's at
b. A frame of A found facing "forward" along B at `heading_deg` has A's travel direction at
B's + heading; found facing "reverse", at B's + heading + 180.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from core.global_localisation import wrap_deg
from core.lateral_check import MAX_PARALLAX_DEG


@dataclass(frozen=True, slots=True)
class JunctionParams:
    """Tuning of the scan (m, scores; ours).

    `min_peak`, `min_margin`: a match counts when its ICC peak and its margin over the best
    other place reach these (stricter than a run's start, 0.40 / 0.05: a wrong junction
    misleads every plan through it). `step_m`: samples along the route; `refine_m` and
    `refine_window_m`: the finer samples around each stretch found; `gap_m`: matches
    further apart are separate stretches; `shared_m`: a stretch this long also gives its
    ends, `line_m`, `line_deg`: how far (m) from a shared path's line b = c +/- a, and how
    far (deg) from its relative heading, a match of it may be (where one route turns off,
    the routes have parted);
    `end_m`: within this of a route's end is at its end (`off_the_end`); `separation_m`:
    two junctions closer on both routes are one; `max_parallax_deg`: a junction whose
    frame stood beside the other route's path is none (`beside`).
    """

    min_peak: float = 0.55
    min_margin: float = 0.10
    step_m: float = 2.0
    refine_m: float = 0.25
    refine_window_m: float = 2.0
    gap_m: float = 2.5
    shared_m: float = 6.0
    line_m: float = 0.5
    line_deg: float = 15.0
    end_m: float = 1.0
    separation_m: float = 3.0
    max_parallax_deg: float = MAX_PARALLAX_DEG

    def __post_init__(self) -> None:
        for name in ("step_m", "refine_m", "refine_window_m", "gap_m", "separation_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")


@dataclass(frozen=True, slots=True)
class Match:
    """A frame of route A (`route_a`, taught at `distance_a_m`) found on route B at
    `distance_b_m`; `peak`, `margin` its scores (margin NaN: no other place to compare
    with, see `alike`), `relative_heading_deg` as in the module docstring."""

    route_a: int
    distance_a_m: float
    route_b: int
    distance_b_m: float
    relative_heading_deg: float
    peak: float
    margin: float
    parallax_deg: float = math.nan

    def flipped(self) -> Match:
        """The same match seen from route B (standing beside B is standing beside A)."""
        return Match(
            self.route_b, self.distance_b_m, self.route_a, self.distance_a_m,
            wrap_deg(-self.relative_heading_deg), self.peak, self.margin, self.parallax_deg,
        )  # fmt: skip


def relative_heading_deg(direction: Literal["forward", "reverse"], heading_deg: float) -> float:
    """Route A's travel direction minus route B's (deg) from where A's frame was found."""
    return wrap_deg(heading_deg + (180.0 if direction == "reverse" else 0.0))


def confident(match: Match, params: JunctionParams) -> bool:
    """The match may be a junction: its peak and its margin over another place reach the
    bounds."""
    return match.peak >= params.min_peak and match.margin >= params.min_margin


def alike(match: Match, params: JunctionParams) -> bool:
    """The match had no other place to be compared with (margin NaN: every candidate's fine
    search came back to the same place, as on a stretch of alike views) and its peak
    reaches `min_peak`: it continues a stretch of confident matches but is no junction of
    its own (on the campus such frames gave two wrong junctions)."""
    return match.peak >= params.min_peak and math.isnan(match.margin)


def beside(match: Match, params: JunctionParams) -> bool:
    """Route A's frame matched route B's place but stood beside B's path
    (`core.lateral_check`: its front-minus-rear shift beyond `max_parallax_deg`): routes
    that run side by side a few metres apart are not joined there. Judged on the junctions
    a stretch gives, not on its samples: a crossing's samples a metre before it stand
    beside the other route, its best match does not."""
    p = match.parallax_deg
    return math.isfinite(p) and abs(p) > params.max_parallax_deg


def sample_distances(length_m: float, params: JunctionParams) -> list[float]:
    """Where to sample a route of `length_m` (m): its first metre closely, then every
    `step_m`, and its end."""
    first = [d for d in (0.0, 0.5, 1.0) if d <= length_m]
    n = int(length_m // params.step_m)
    along = [params.step_m * k for k in range(1, n + 1)]
    return sorted({*first, *along, float(length_m)})


def stretches(matches: Sequence[Match], params: JunctionParams) -> list[list[Match]]:
    """The confident and `alike` matches of one route pair, grouped into stretches (module
    docstring); a stretch holds at least one confident match. Without the alike ones a
    shared path whose frames mostly had no other place fell apart into pieces, and the
    frame where one route turned off (the routes already 0.5 m apart) became a junction
    of its own."""
    kept = sorted(
        (m for m in matches if confident(m, params) or alike(m, params)),
        key=lambda m: m.distance_a_m,
    )
    groups: list[list[Match]] = []
    for m in kept:
        if groups:
            last = groups[-1][-1]
            da = m.distance_a_m - last.distance_a_m
            db = abs(m.distance_b_m - last.distance_b_m)
            if da <= params.gap_m and db <= da + params.gap_m:
                groups[-1].append(m)
                continue
        groups.append([m])
    return [g for g in groups if any(confident(m, params) for m in g)]


def junctions_of(stretch: Sequence[Match], params: JunctionParams) -> list[Match]:
    """The junctions a stretch gives: a short one (a crossing) its best match; a long one
    (a shared path) its first, best and last confident matches on the path's line, as near
    to where the routes join and part as the confident matches go (`alike` ones in between
    hold the stretch together but are not junctions). On a shared path both routes advance
    alike (b = c +/- a) and head alike; the matches off that line or turned from it, where
    the routes have parted but a frame still resembles the other route's nearest place,
    are left out: a long stretch with no confident match on its line gives none.
    `ValueError` for a stretch without a confident match (`stretches` gives none such)."""
    sure = [m for m in stretch if confident(m, params)]
    if not sure:
        raise ValueError("a stretch holds at least one confident match (see `stretches`)")
    if stretch[-1].distance_a_m - stretch[0].distance_a_m < params.shared_m:
        return [max(sure, key=lambda m: (m.margin, m.peak))]
    a = np.array([m.distance_a_m for m in stretch])
    b = np.array([m.distance_b_m for m in stretch])
    sign = 1.0 if np.median(np.diff(b)) >= 0 else -1.0
    offset = b - sign * a
    rel = np.array([m.relative_heading_deg for m in stretch])
    along = float(np.median(rel))
    on_line = [
        m for m, o, r in zip(stretch, offset, rel, strict=True)
        if abs(o - np.median(offset)) <= params.line_m
        and abs(wrap_deg(float(r) - along)) <= params.line_deg
        and confident(m, params)
    ]  # fmt: skip
    if len(on_line) < 2:
        return on_line
    best = max(on_line, key=lambda m: (m.margin, m.peak))
    return merge([on_line[0], best, on_line[-1]], params)


def off_the_end(match: Match, length_a_m: float, length_b_m: float, p: JunctionParams) -> bool:
    """The frame was found at an end of route B from inside route A: a frame before B's
    start (or past its end) looks most like B's first (last) place. Where B really starts
    on A, B's own first frames, found inside A, give the junction."""
    def at_end(d: float, length: float) -> bool:
        return d <= p.end_m or d >= length - p.end_m

    return at_end(match.distance_b_m, length_b_m) and not at_end(match.distance_a_m, length_a_m)


def merge(candidates: Iterable[Match], params: JunctionParams) -> list[Match]:
    """One junction per place: candidates (all between the same two routes, in either
    order) closer than `separation_m` on both routes are one, the most confident kept."""
    out: list[Match] = []
    for c in sorted(candidates, key=lambda m: (-m.margin, -m.peak)):
        if not out:
            out.append(c)
            continue
        c = c if c.route_a == out[0].route_a else c.flipped()
        if not any(near(c, o, params.separation_m) for o in out):
            out.append(c)
    return out


def near(a: Match, b: Match | tuple[int, float, int, float], separation_m: float) -> bool:
    """Both ends of `a` within `separation_m` of `b`'s (either way round)."""
    other = b if isinstance(b, tuple) else (b.route_a, b.distance_a_m, b.route_b, b.distance_b_m)
    ra, da, rb, db = other
    if (ra, rb) == (a.route_b, a.route_a):
        ra, da, rb, db = rb, db, ra, da
    return (ra, rb) == (a.route_a, a.route_b) and (
        abs(da - a.distance_a_m) <= separation_m and abs(db - a.distance_b_m) <= separation_m
    )
