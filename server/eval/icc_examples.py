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
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from server.eval import plots
from server.eval.report import Figure, Section

if TYPE_CHECKING:
    from core.params import ImageParams
    from core.types import Pose2D
    from server.sim.occluders import Occluders
    from server.sim.world import World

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


def icc_section(out_dir: Path, *, seed: int, world: str, quick: bool = False) -> Section:
    """Render, correlate, plot; returns a `report.Section` (`quick`: 2 conditions, no
    market; each condition costs a renderer with its light maps, ~2 s)."""
    from core.image import strip_geometry
    from core.params import NavParams
    from server.sim.occluders import Occluders, crowd
    from server.sim.world import build_world

    params = NavParams().image
    w = build_world(world, seed=seed)
    panorama = _panorama_renderer(w, seed)
    place = w.routes["medium"].point_at(PLACE_S_M)
    ref = panorama("12:37-sunny", place, None)
    template = _template(ref, params)
    lags = strip_geometry(ref.shape[1], params).lags_deg()
    conditions = FIG15_CONDITIONS[::3] if quick else FIG15_CONDITIONS
    rows15 = [
        _example(c, template, panorama(c, _turned(place), None), lags, params) for c in conditions
    ]
    people = Occluders(
        pedestrians=crowd(w, 12, seed=seed, near=(place.x_m, place.y_m), radius_m=12.0)
    )
    pedestrians = panorama("13:13-sunny", _turned(place), people)
    rows16 = [_example("pedestrians 13:13", template, pedestrians, lags, params)]
    if not quick:
        stalls = w.routes["medium"].point_at(100.0)
        market = Occluders(market=True, market_seed=seed)
        template_market = _template(panorama("12:37-sunny", stalls, None), params)
        shoppers = panorama("11:17-sunny", _turned(stalls), market)
        rows16.append(_example("market 11:17", template_market, shoppers, lags, params))
    plots.icc_examples(
        out_dir / "fig15-icc-lighting.png",
        rows15,
        title=f"Fig. 15: ICC under changing lighting (true shift {TRUE_SHIFT_DEG:+.0f} deg)",
    )
    plots.icc_examples(
        out_dir / "fig16-icc-occlusion.png", rows16, title="Fig. 16: ICC under occlusion"
    )
    table, data = _peak_table(rows15 + rows16)
    md = (
        f"Reference at {PLACE_S_M:.0f} m along the medium route (12:37 sunny); measurements "
        f"from the same place turned by {TRUE_SHIFT_DEG:+.0f} deg. Peak = global maximum of "
        "the normalised ICC.\n\n" + table
    )
    figures = (
        Figure("Fig. 15: ICC under lighting changes", "fig15-icc-lighting.png"),
        Figure("Fig. 16: ICC under occlusion", "fig16-icc-occlusion.png"),
    )
    return Section("ICC robustness (Figs. 15-16)", md, figures, {"icc_examples": data})


def _panorama_renderer(
    world: World, seed: int
) -> Callable[[str, Pose2D, Occluders | None], NDArray[np.uint8]]:
    """panorama(condition, pose, occluders): what the navigator sees there, the raw donut
    frame (noise, JPEG) of a fresh renderer unwarped by the core, grey (H, W) uint8."""
    from core.camera import UnwarpMap, build_unwarp_map
    from core.image import unwarp
    from server.data import SIM_CAMERA_FILE
    from server.formats import read_camera_model
    from server.sim.conditions import condition as lookup
    from server.sim.occluders import Occluders
    from server.sim.render import Renderer

    camera = read_camera_model(SIM_CAMERA_FILE)
    maps: dict[tuple[int, ...], UnwarpMap] = {}

    def panorama(cond: str, pose: Pose2D, occluders: Occluders | None) -> NDArray[np.uint8]:
        scene = Occluders() if occluders is None else occluders  # the renderer's default
        renderer = Renderer(world, camera, lookup(cond), seed=seed, occluders=scene)
        raw = renderer.render_raw(pose, 0.0)
        if raw.shape not in maps:
            maps[raw.shape] = build_unwarp_map(camera, raw.shape)
        return _grey(unwarp(raw, maps[raw.shape]))

    return panorama


def _turned(pose: Pose2D) -> Pose2D:
    """`pose` turned by `TRUE_SHIFT_DEG` on the spot."""
    from core.types import Pose2D

    return Pose2D(pose.x_m, pose.y_m, pose.theta_rad + math.radians(TRUE_SHIFT_DEG))


def _template(panorama: NDArray[np.uint8], params: ImageParams) -> NDArray[np.float32]:
    """The Gaussian-weighted frontal reference template of a taught panorama."""
    from core.image import normalise_patches, reference_template

    return reference_template(normalise_patches(panorama, params), params)


def _example(
    label: str,
    template: NDArray[np.float32],
    panorama: NDArray[np.uint8],
    lags: NDArray[np.float64],
    params: ImageParams,
) -> plots.IccExample:
    """One plotted row: the ICC of `template` against the measurement strip of `panorama`."""
    from core.image import measurement_strip, normalise_patches

    strip = measurement_strip(normalise_patches(panorama, params), params)
    icc = normalised_icc(template, strip)
    return plots.IccExample(label, template, strip, lags, icc, TRUE_SHIFT_DEG)


def _peak_table(rows: list[plots.IccExample]) -> tuple[str, list[dict[str, Any]]]:
    """A markdown table and the JSON records of each row's global ICC peak."""
    table = ["| measurement | peak shift (deg) | error (deg) | peak score |", "|---|---|---|---|"]
    data = []
    for r in rows:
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
    return "\n".join(table), data
