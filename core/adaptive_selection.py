"""Adaptive reference selection: a new reference when the view has changed (issue 18).

The paper takes a reference every 35 cm or 5 deg of odometry whatever the scene, and names
as future work "a more adaptive method of reference image selection that allows for more
closely spaced reference images when the environment becomes enclosed". Here a frame
becomes a reference when the view has changed enough since the last reference: its ICC
peak against the last reference's frontal template (the navigator's own score: patch-
normalised, weighted, normalised by the template's self-match, `core.icc`) falls below
`min_similarity`, no sooner than `min_separation_m` after it and no later than
`max_separation_m` or `SelectionParams.max_rotation_deg`. Near walls and indoors the view
changes within centimetres, so references come densely; in open space, where the same
distant scene fills the view for metres, they come sparsely. Sharp turns are labelled by
curvature as in `core.selection` (the similarity drops in every turn, so it adds nothing
there). The first and the last frame are always references.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.typing import NDArray

from core.icc import (
    correlate_spectra,
    find_peaks,
    measurement_spectrum,
    peak_half_window,
    template_energy,
    template_spectrum,
)
from core.image import normalised_strip, strip_geometry, strip_source_cols
from core.params import NavParams, SelectionParams, require_positive
from core.route import crop_strips, weighted_template
from core.selection import ReferenceSelection, TeachingLog, finish_selection

SelectionMode = Literal["fixed", "adaptive"]
#: "fixed": `core.selection` (the paper's); "adaptive": this module.
SELECTION_MODES: tuple[SelectionMode, ...] = get_args(SelectionMode)


@dataclass(frozen=True, slots=True)
class AdaptiveParams:
    """Tuning of `select_adaptive` (all ours; not yet measured in closed loop).

    min_separation_m : no reference sooner than this after the last (m).
    max_separation_m : a reference at the latest this far after the last (m): 3 x the
        paper's 35 cm.
    min_similarity : a new reference once the frame's ICC peak against the last reference
        falls below this (score, 1 = identical views). On the simulator's campus (322 m
        route taught at 12:37, frames every ~5 cm) the peak against a frame 0.05 / 0.35 /
        1.0 m back has median 0.79 / 0.51 / 0.42 (p10 0.62 / 0.42 / 0.33): sensor noise
        and the ground rows take it well below 1 at once. 0.45 gives 1947 references per
        km there (spacing median 0.40 m, p10 0.18 m, p90 1.05 m) against the fixed
        selection's 2965, and 2843 against 3044 on the 50 m route beside buildings.
        (Measured with the full 70-row templates, the default; with
        `ImageParams.template_rows = 50` the similarity leaves out the ground rows that
        change fastest, and these figures do not hold.)
    """

    min_separation_m: float = 0.1
    max_separation_m: float = 1.05
    min_similarity: float = 0.45

    def __post_init__(self) -> None:
        require_positive("adaptive.min_separation_m", self.min_separation_m)
        require_positive("adaptive.max_separation_m", self.max_separation_m)
        if self.min_separation_m > self.max_separation_m:
            raise ValueError("adaptive.min_separation_m must not exceed max_separation_m")
        if not (math.isfinite(self.min_similarity) and 0.0 < self.min_similarity < 1.0):
            raise ValueError(
                f"adaptive.min_similarity must be in (0, 1), got {self.min_similarity!r}"
            )


class _Similarity:
    """ICC peaks of panoramas against one reference panorama's frontal template."""

    def __init__(self, params: NavParams, width: int) -> None:
        self.params = params
        self.geom = strip_geometry(width, params.image)
        self.cols = strip_source_cols(width, params.image)
        self.half_window = peak_half_window(params.icc, self.geom.deg_per_px)
        self.spectrum: NDArray[np.complex64] | None = None
        self.energy = 1.0

    def set_reference(self, panorama: NDArray[np.uint8]) -> None:
        ip = self.params.image
        strip = crop_strips(panorama[None], ip)[0]
        t = np.ascontiguousarray(weighted_template(strip, ip, panorama.shape[1]))
        self.spectrum = template_spectrum(t, self.geom)[:, None, :]
        self.energy = max(template_energy(t, self.geom), 1e-12)

    def peak(self, panorama: NDArray[np.uint8]) -> float:
        """The highest ICC peak of `panorama` against the reference (0 when none)."""
        assert self.spectrum is not None
        strip = normalised_strip(panorama[:, self.cols], self.params.image)
        meas = measurement_spectrum(strip, self.geom)
        curve = (correlate_spectra(self.spectrum, meas, self.geom) / self.energy).astype(np.float32)
        peaks = np.where(find_peaks(curve, self.half_window), curve, -np.inf)
        best = float(peaks.max())
        return best if math.isfinite(best) else 0.0


def select_adaptive(
    log: TeachingLog,
    selection: SelectionParams,
    adaptive: AdaptiveParams,
    params: NavParams,
) -> ReferenceSelection:
    """References where the view changed (module docstring); `core.errors.InvalidRoute`
    when fewer than 2 result (the robot did not move)."""
    d = log.distances_m()
    theta = np.unwrap(log.poses[:, 2])
    max_rot = math.radians(selection.max_rotation_deg)
    similarity = _Similarity(params, log.panoramas.shape[2])
    similarity.set_reference(log.panoramas[0])
    chosen = [0]
    last_d, last_th = d[0], theta[0]
    n = log.n_frames
    for i in range(1, n):
        moved = d[i] - last_d
        take = moved >= adaptive.max_separation_m - 1e-12 or abs(theta[i] - last_th) >= max_rot
        if not take and moved >= adaptive.min_separation_m - 1e-12:
            take = similarity.peak(log.panoramas[i]) < adaptive.min_similarity
        if take:
            chosen.append(i)
            last_d, last_th = d[i], theta[i]
            similarity.set_reference(log.panoramas[i])
    return finish_selection(chosen, d, theta, selection)
