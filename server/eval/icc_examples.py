"""Figs. 15-16: ICC curves of a taught reference against the same place under other lighting
and with occlusion (offline: rendered panoramas, the core's image pre-processing).

Fig. 15: one place on the medium route, reference rendered at 12:37 sunny, measurements at
other times/skies from the same pose, turned by a known heading offset so the expected peak
is not at zero. Fig. 16: the same with pedestrians around the robot and with the market up.
The ICC here is the normalised row-summed cross-correlation of the Gaussian-weighted frontal
template against the measurement strip (Eq. 9), computed directly for every lag (a plot-side
oracle, independent of the navigator's FFT implementation).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from server.eval import plots
from server.eval.report import Figure

FIG15_CONDITIONS = (
    "09:14-sunny",
    "10:20-partly-sunny",
    "12:49-overcast",
    "15:03-sunny",
    "16:47-dusk",
    "17:34-dusk",
)
TRUE_SHIFT_DEG = 7.0
PLACE_S_M = 60.0


def normalised_icc(
    template: NDArray[np.float32], strip: NDArray[np.float32]
) -> NDArray[np.float64]:
    """Normalised cross-correlation for every lag of `template` (H, Wt) in `strip` (H, Wm).

    Lag k (0..Wm - Wt) aligns template column 0 with strip column k. Score 1 = identical.
    """
    h, wt = template.shape
    if strip.shape[0] != h or strip.shape[1] < wt:
        raise ValueError(f"strip {strip.shape} cannot hold template {template.shape}")
    t = template.astype(np.float64)
    tn = math.sqrt(float((t * t).sum())) or 1.0
    out = np.empty(strip.shape[1] - wt + 1)
    s = strip.astype(np.float64)
    for k in range(out.size):
        window = s[:, k : k + wt]
        denom = tn * (math.sqrt(float((window * window).sum())) or 1.0)
        out[k] = float((t * window).sum()) / denom
    return out


def _grey(image: NDArray[Any]) -> NDArray[np.uint8]:
    if image.ndim == 3:
        import cv2

        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    return np.asarray(image, dtype=np.uint8)


def icc_section(out_dir: Path, *, seed: int, world: str, quick: bool = False) -> Any:
    """Render, correlate, plot; returns a `pipeline.Section` (`quick`: 2 conditions, no
    market; each condition costs a renderer with its light maps, ~2 s)."""
    from core.camera import build_unwarp_map
    from core.image import (
        measurement_strip,
        normalise_patches,
        reference_template,
        strip_geometry,
        unwarp,
    )
    from core.params import NavParams
    from core.types import Pose2D
    from server.data import SIM_CAMERA_FILE
    from server.eval.pipeline import Section
    from server.formats import read_camera_model
    from server.sim.conditions import condition as lookup
    from server.sim.occluders import Occluders, crowd
    from server.sim.render import Renderer
    from server.sim.world import build_world

    params = NavParams().image
    w = build_world(world, seed=seed)
    place = w.routes["medium"].point_at(PLACE_S_M)
    turned = Pose2D(place.x_m, place.y_m, place.theta_rad + math.radians(TRUE_SHIFT_DEG))

    camera = read_camera_model(SIM_CAMERA_FILE)
    maps: dict[tuple[int, ...], Any] = {}

    def panorama(cond: str, pose: Pose2D, occluders: Any = None) -> NDArray[np.uint8]:
        """What the navigator sees: the raw donut frame (noise, JPEG) unwarped by the core."""
        kwargs = {} if occluders is None else {"occluders": occluders}
        renderer = Renderer(w, camera, lookup(cond), seed=seed, **kwargs)
        raw = renderer.render_raw(pose, 0.0)
        if raw.shape not in maps:
            maps[raw.shape] = build_unwarp_map(camera, raw.shape)
        return _grey(unwarp(raw, maps[raw.shape]))

    ref = normalise_patches(panorama("12:37-sunny", place), params)
    template = reference_template(ref, params)
    geom = strip_geometry(ref.shape[1], params)
    lags = geom.lags_deg()

    def row(label: str, pano: NDArray[np.uint8]) -> plots.IccExample:
        cur = normalise_patches(pano, params)
        icc = normalised_icc(template, measurement_strip(cur, params))
        # strip column k + s aligns with the template: lag index -> shift
        return plots.IccExample(
            label, template, measurement_strip(cur, params), lags, icc, TRUE_SHIFT_DEG
        )

    conditions = FIG15_CONDITIONS[::3] if quick else FIG15_CONDITIONS
    rows15 = [row(c, panorama(c, turned)) for c in conditions]
    near = (place.x_m, place.y_m)
    people = Occluders(pedestrians=crowd(w, 12, seed=seed, near=near, radius_m=12.0))
    rows16 = [row("pedestrians 13:13", panorama("13:13-sunny", turned, people))]
    if not quick:
        market_place = w.routes["medium"].point_at(100.0)
        market_turned = Pose2D(
            market_place.x_m,
            market_place.y_m,
            market_place.theta_rad + math.radians(TRUE_SHIFT_DEG),
        )
        ref_market = normalise_patches(panorama("12:37-sunny", market_place), params)
        template_market = reference_template(ref_market, params)
        cur_market = normalise_patches(
            panorama("11:17-sunny", market_turned, Occluders(market=True, market_seed=seed)), params
        )
        strip_market = measurement_strip(cur_market, params)
        rows16.append(
            plots.IccExample(
                "market 11:17",
                template_market,
                strip_market,
                lags,
                normalised_icc(template_market, strip_market),
                TRUE_SHIFT_DEG,
            )
        )
    plots.icc_examples(
        out_dir / "fig15-icc-lighting.png",
        rows15,
        title=f"Fig. 15: ICC under changing lighting (true shift {TRUE_SHIFT_DEG:+.0f} deg)",
    )
    plots.icc_examples(
        out_dir / "fig16-icc-occlusion.png", rows16, title="Fig. 16: ICC under occlusion"
    )
    table = ["| measurement | peak shift (deg) | error (deg) | peak score |", "|---|---|---|---|"]
    data = []
    for r in rows15 + rows16:
        k = int(np.argmax(r.icc))
        err = float(r.shift_deg[k] - TRUE_SHIFT_DEG)
        table.append(f"| {r.label} | {r.shift_deg[k]:+.1f} | {err:+.1f} | {r.icc[k]:.3f} |")
        data.append(
            {
                "label": r.label,
                "peak_shift_deg": float(r.shift_deg[k]),
                "error_deg": err,
                "peak_score": float(r.icc[k]),
            }
        )
    md = (
        f"Reference at {PLACE_S_M:.0f} m along the medium route (12:37 sunny); measurements "
        f"from the same place turned by {TRUE_SHIFT_DEG:+.0f} deg. Peak = global maximum of "
        "the normalised ICC.\n\n" + "\n".join(table)
    )
    figures = (
        Figure("Fig. 15: ICC under lighting changes", "fig15-icc-lighting.png"),
        Figure("Fig. 16: ICC under occlusion", "fig16-icc-occlusion.png"),
    )
    return Section("ICC robustness (Figs. 15-16)", md, figures, {"icc_examples": data})
