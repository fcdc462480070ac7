"""Experiences of a route: other sightings of its places, kept from completed runs (issue 18).

A route taught once at noon has to match dusk, overcast and a changed scene against that one
teaching. An *experience* is a second set of reference strips of the same route, cut from
the frames of a run that followed it, one per teaching reference: reference i of an
experience shows the place of teaching reference i (multi-experience localisation, as in
VT&R3; not in Zhang & Kleeman). The navigator (`core.navigator`) matches the current frame
against every experience and uses, per place, the one that fits best.

An experience frame was not taken at the teaching heading: the run that kept it was turned
by its relative orientation theta_delta (current - teaching heading, CCW positive, rad) at
that moment. `Experience.offsets_rad[i]` is that turn at reference i, so

    experience heading = teaching heading + offset,
    shift against the experience = theta_delta - offset,
    theta_delta observed through an experience = ICC shift + offset.

`pick_frames` chooses, from a run's localised samples (distance along the route, theta_delta),
the sample nearest each teaching reference and works out its offset (`heading_offsets`;
`core.experience_placement` then refines both by image); a place that no sample
comes near (`max_gap_m`) refuses the whole experience (`ExperienceGap`, naming the places):
an experience with holes would match some places and not others, and a run that covered
only part of the route is not a sighting of the route.

Pure: no I/O; the strips come from a `core.references.ReferenceSource`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.references import ReferenceSource
from core.route import Route

#: A place's nearest sample may lie up to half the larger spacing to a neighbour plus this
#: (m) from it: the samples of a run come every few cm, so only a place the run did not
#: cover (it started later, ended sooner, or lost itself there) is that far.
GAP_MARGIN_M = 0.1


class ExperienceGap(ValueError):
    """A run has no frame near some places of the route (`missing` : their indices)."""

    def __init__(self, message: str, missing: tuple[int, ...]) -> None:
        super().__init__(message)
        self.missing = missing


@dataclass(frozen=True, slots=True, eq=False)
class Experience:
    """One experience of a route (see the module docstring).

    Attributes
    ----------
    references : strips aligned index for index with the route's references: the same N,
        the same front (and rear) strip shapes.
    offsets_rad : (N,) heading of each experience frame minus the teaching heading of its
        reference (rad, CCW positive).
    label : a name for displays and errors (e.g. ``"experience 3"``).
    """

    references: ReferenceSource
    offsets_rad: NDArray[np.float64]
    label: str = "experience"

    def __post_init__(self) -> None:
        n = self.references.n_references
        off = self.offsets_rad
        if not isinstance(off, np.ndarray) or off.shape != (n,) or not np.all(np.isfinite(off)):
            raise ValueError(f"{self.label}: offsets_rad must be ({n},) finite")

    def check_against(self, route: Route) -> None:
        """ValueError unless the experience aligns with `route` (count and strip shapes)."""
        src, ref = self.references, route.references
        if src.n_references != ref.n_references:
            raise ValueError(
                f"{self.label} has {src.n_references} references, the route {ref.n_references}"
            )
        if src.front_shape != ref.front_shape or src.rear_shape != ref.rear_shape:
            raise ValueError(
                f"{self.label}'s strips are {src.front_shape} / {src.rear_shape}, the route's "
                f"{ref.front_shape} / {ref.rear_shape}"
            )


@dataclass(frozen=True, slots=True)
class FramePick:
    """The samples an experience is cut from, one per teaching reference.

    Attributes
    ----------
    samples : (N,) index into the run's samples of the frame for each reference.
    distances_m : (N,) where those frames were localised along the route (m).
    offsets_rad : (N,) their heading minus the reference's teaching heading (rad).
    """

    samples: NDArray[np.intp]
    distances_m: NDArray[np.float64]
    offsets_rad: NDArray[np.float64]


def place_tolerances_m(distances_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N,) how far (m) the sample of each reference at `distances_m` may lie from it: half
    the larger spacing to a neighbour plus `GAP_MARGIN_M`."""
    d = np.asarray(distances_m, dtype=np.float64)
    gaps = np.diff(d)
    before = np.concatenate([[0.0], gaps])
    after = np.concatenate([gaps, [0.0]])
    out: NDArray[np.float64] = 0.5 * np.maximum(before, after) + GAP_MARGIN_M
    return out


def pick_frames(
    route: Route,
    distances_m: NDArray[np.float64],
    theta_delta_rad: NDArray[np.float64],
    *,
    max_gap_m: NDArray[np.float64] | None = None,
) -> FramePick:
    """The run sample nearest each reference of `route`, with its heading offset.

    Parameters
    ----------
    route : the route (its reference distances and teaching headings).
    distances_m : (S,) each sample's localised distance along the route (m).
    theta_delta_rad : (S,) each sample's relative orientation estimate (rad).
    max_gap_m : (N,) the farthest a reference's sample may lie (m); default
        `place_tolerances_m` of the route's reference distances.

    The offset of sample s for reference i is theta_delta_s + h(d_s) - h(d_i), with h the
    teaching heading interpolated between references: the sample's heading relative to the
    reference's, even when it was taken a few cm before or after it in a turn.

    Raises
    ------
    ExperienceGap : some references have no sample within `max_gap_m`.
    ValueError : the arrays are malformed or empty.
    """
    d = np.asarray(distances_m, dtype=np.float64)
    th = np.asarray(theta_delta_rad, dtype=np.float64)
    if d.ndim != 1 or d.shape != th.shape or d.size == 0:
        raise ValueError("distances_m and theta_delta_rad must be equal, non-empty (S,) arrays")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(th))):
        raise ValueError("sample distances and orientations must be finite")
    ref_d = route.distances_m
    n = ref_d.shape[0]
    tol = place_tolerances_m(ref_d) if max_gap_m is None else np.asarray(max_gap_m, np.float64)
    if tol.shape != (n,):
        raise ValueError(f"max_gap_m must have shape ({n},)")
    order = np.argsort(d, kind="stable")
    ds = d[order]
    right = np.searchsorted(ds, ref_d).clip(0, ds.size - 1)
    left = (right - 1).clip(0, ds.size - 1)
    take_left = np.abs(ds[left] - ref_d) <= np.abs(ds[right] - ref_d)
    nearest = np.where(take_left, left, right)
    gap = np.abs(ds[nearest] - ref_d)
    missing = np.flatnonzero(gap > tol)
    if missing.size:
        raise ExperienceGap(
            f"the run has no frame near {missing.size} of the route's {n} places "
            f"({_ranges(missing, ref_d)}; its frames cover {ds[0]:.2f}..{ds[-1]:.2f} m of "
            f"{route.length_m:.2f} m)",
            tuple(int(i) for i in missing),
        )
    samples = order[nearest].astype(np.intp)
    d_s = d[samples]
    return FramePick(samples, d_s, heading_offsets(route, d_s, th[samples]))


def heading_offsets(
    route: Route,
    distances_m: NDArray[np.float64],
    theta_delta_rad: NDArray[np.float64],
    references: NDArray[np.intp] | None = None,
) -> NDArray[np.float64]:
    """(K,) heading of samples at `distances_m` with `theta_delta_rad` minus the teaching
    heading of `references` (default 0..K-1; rad): theta_delta_s + h(d_s) - theta_i, with h
    the teaching heading between references, as `Navigator.virtual_heading` has it, and
    theta_i reference i's own (references may share a distance, in a turn on the spot)."""
    ref_d = route.distances_m
    refs = np.arange(ref_d.shape[0]) if references is None else np.asarray(references)
    ref_x = ref_d + np.arange(ref_d.shape[0]) * 1e-9
    heading = route.poses[:, 2]
    d = np.asarray(distances_m, np.float64)
    out: NDArray[np.float64] = (
        np.asarray(theta_delta_rad, np.float64)
        + np.interp(d, ref_x, heading)
        - heading[refs]
    ).astype(np.float64)
    return out


def _ranges(indices: NDArray[np.intp], ref_d: NDArray[np.float64]) -> str:
    """'places 3..7 (1.05..2.45 m), 12 (4.20 m)' for sorted `indices` (at most 4 ranges)."""
    runs: list[tuple[int, int]] = []
    for i in indices.tolist():
        if runs and i == runs[-1][1] + 1:
            runs[-1] = (runs[-1][0], i)
        else:
            runs.append((i, i))
    parts = [
        f"{a} ({ref_d[a]:.2f} m)" if a == b else f"{a}..{b} ({ref_d[a]:.2f}..{ref_d[b]:.2f} m)"
        for a, b in runs[:4]
    ]
    more = f" and {len(runs) - 4} more stretches" if len(runs) > 4 else ""
    return "places " + ", ".join(parts) + more
