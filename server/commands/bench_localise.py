"""`retrace bench` entry: global localisation along a 1 km route (`core.global_localisation`).

Figures (medians, one core: OpenCV limited to one thread while measuring):

* `localise_1km_ms` / `localise_1km_cpu_ms` - one panorama localised along a 1 km route of
  2858 references 0.35 m apart (textures blended smoothly along it), the route's coarse
  index already built (as the console keeps it for the route last localised on);
* `localise_1km_cold_ms` - the same with the index built first (a route's first query);
* `localise_index_mb_per_km` - the coarse index's memory;
* `localise_1km_error_m` - the found distance minus the true one (a sanity check);
* `baselines.localise_1km_exhaustive_ms` - the navigator's ICC (full resolution, +/- 38 deg,
  template spectra built on the fly, as `core.start_check` does) against every reference,
  one direction only: what the coarse-to-fine search saves.
"""

from __future__ import annotations

from typing import Any

_N_REFS = 2858  # 1 km at 0.35 m
_SPACING_M = 0.35


def localise_benchmarks(*, quick: bool = False) -> dict[str, Any]:
    import cv2
    import numpy as np

    from core.global_localisation import RouteIndex, localise
    from core.image import strip_geometry
    from core.params import NavParams
    from core.references import ArraySource
    from core.route import Route, strip_width
    from core.start_check import reference_peaks
    from server.commands.bench import _medians_ms

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        params = NavParams()
        ip = params.image
        h, w = 70, 360
        ws = strip_width(w, ip.patch_px, ip.template_fov_deg)
        rng = np.random.default_rng(1)
        # scenes that change smoothly along the route: textures every 10 references,
        # blended linearly in between
        keys = rng.integers(0, 256, (_N_REFS // 10 + 2, h, ws), dtype=np.uint8)
        keys = np.stack([cv2.GaussianBlur(s, (0, 0), 1.5) for s in keys]).astype(np.float32)
        pos = np.arange(_N_REFS) / 10.0
        lo, frac = pos.astype(int), (pos - pos.astype(int))[:, None, None]
        strips = np.round(keys[lo] * (1 - frac) + keys[lo + 1] * frac).astype(np.uint8)
        del keys
        d = np.arange(_N_REFS, dtype=np.float64) * _SPACING_M
        route = Route(
            references=ArraySource(strips), panorama_width=w, patch_px=ip.patch_px,
            template_fov_deg=ip.template_fov_deg, distances_m=d,
            poses=np.column_stack([d, np.zeros_like(d), np.zeros_like(d)]),
            sharp_turn=np.zeros(_N_REFS, bool), profile_distance_m=d.copy(),
            profile_theta_rad=np.zeros_like(d),
        )
        # a panorama whose frontal region is reference `k`'s, the rest texture
        k = 1717
        g = strip_geometry(w, ip)
        m = ip.patch_px // 2
        cols = np.arange(g.template_cols[0] - m, g.template_cols[-1] + 1 + m) % w
        pano = np.asarray(cv2.GaussianBlur(rng.integers(0, 256, (h, w), dtype=np.uint8),
                                           (0, 0), 1.5), np.uint8)
        pano[:, cols] = strips[k]
        index = RouteIndex(route, params)
        warm_ms, warm_cpu = _medians_ms(
            lambda: localise(route, pano, params, index=index), repeats=5 if quick else 21
        )
        cold_ms, _ = _medians_ms(
            lambda: localise(route, pano, params), repeats=2 if quick else 5, warmup=1
        )
        found = localise(route, pano, params, index=index)
        every = np.arange(_N_REFS)
        exhaustive_ms, _ = _medians_ms(
            lambda: reference_peaks(route, pano, params, every), repeats=1 if quick else 3,
            warmup=0 if quick else 1,
        )
    finally:
        cv2.setNumThreads(threads)
    return {
        "localise_1km_ms": round(warm_ms, 2),
        "localise_1km_cpu_ms": round(warm_cpu, 2),
        "localise_1km_cold_ms": round(cold_ms, 1),
        "localise_index_mb_per_km": round(index.nbytes / 1e6 * 1000.0 / route.length_m, 1),
        "localise_1km_error_m": round(found.distance_m - float(d[k]), 3),
        "baselines": {"localise_1km_exhaustive_ms": round(exhaustive_ms, 1)},
    }
