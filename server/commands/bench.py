"""`retrace bench [--json]`: per-stage timings beside baselines measured in the same run.

Core figures (medians, one core: OpenCV limited to one thread while measuring):

* `preprocess_ms` - one 640 x 480 BGR frame -> normalised 360 x 70 panorama (remap straight
  from BGR through precomputed tables, grey, patch normalisation by box sums);
* `icc11_ms` - one normalised measurement against 11 stored references (row FFT of the
  measurement strip, Eq. 9 products summed over rows, inverse at the 77 lags);
* `update_ms` - a whole navigator step from a raw frame (the navigator only unwarps and
  normalises the measurement strip it needs);
* `replay_fps` - navigator steps per second over stored panoramas (as a recorded run
  replays), spectrum-cache misses included;
* `*_cpu_ms`, `replay_cpu_fps` - the same measurements in thread CPU time, which stays
  meaningful when other processes share the cores (wall time then includes waiting);
* `baselines` - `icc11_spatial_ms` (direct spatial correlation) and `icc11_numpy_fft_ms`
  (one plain numpy FFT correlation per reference), same inputs, same run.

Extending (simulator `render_ms`, console teleop latency, ...): append an entry to
`BENCHMARKS`, a tuple of `(name, "package.module:function")`. The function takes no
arguments and returns a flat dict of JSON-able metrics (medians, `_ms` / `_fps` names),
optionally with a `"baselines"` dict; its keys are merged into the output object (a key
clash is an error) and its baselines into `"baselines"`. Entries are imported lazily; one
that raises is reported under `"errors"` and makes the command exit 1. Keep each entry
well under 20 s: the whole command must finish in < 60 s. `--only NAME` runs one entry.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

BENCHMARKS: tuple[tuple[str, str], ...] = (
    ("core", "server.commands.bench:core_benchmarks"),
    ("render", "server.commands.bench_render:render_benchmarks"),
    ("teleop", "server.commands.bench_teleop:teleop_benchmarks"),
)


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "bench", help="time the navigation stages against baselines", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--only", metavar="NAME", action="append",
        help=f"run only this entry (repeatable): {', '.join(n for n, _ in BENCHMARKS)}",
    )
    parser.set_defaults(func=run)


def _median_ms(fn: Callable[[], object], repeats: int, warmup: int = 3) -> float:
    return _medians_ms(fn, repeats, warmup)[0]


def _medians_ms(
    fn: Callable[[], object], repeats: int, warmup: int = 3
) -> tuple[float, float]:
    """(wall, thread-CPU) medians (ms); CPU time is what matters when cores are shared."""
    for _ in range(warmup):
        fn()
    wall, cpu = [], []
    for _ in range(repeats):
        c0 = time.thread_time()
        t0 = time.perf_counter()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
    return statistics.median(wall) * 1e3, statistics.median(cpu) * 1e3


def _load(spec: str) -> Callable[[], dict[str, Any]]:
    module_name, _, func_name = spec.partition(":")
    func: Callable[[], dict[str, Any]] = getattr(importlib.import_module(module_name), func_name)
    return func


def core_benchmarks(*, quick: bool = False) -> dict[str, Any]:
    """The core figures of issue 3 (see the module docstring); `quick` = few repeats."""
    import cv2
    import numpy as np

    from core.camera import CameraModel, build_unwarp_map
    from core.icc import correlate_spectra, icc_numpy_fft, icc_spatial, measurement_spectrum
    from core.image import (
        measurement_strip,
        normalise_patches,
        strip_geometry,
        unwarp,
    )
    from core.navigator import Navigator
    from core.params import NavParams
    from core.route import Route
    from core.types import OdometryIncrement
    from server.formats import read_camera_model

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        rng = np.random.default_rng(0)
        params = NavParams()
        try:
            from server.data import SIM_CAMERA_FILE

            model = read_camera_model(SIM_CAMERA_FILE)
        except (ImportError, OSError):
            model = CameraModel()
        # a textured 640 x 480 BGR donut frame and a route of panoramas from its texture
        raw = cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), (0, 0), 2)
        umap = build_unwarp_map(model, raw.shape)
        base = unwarp(raw, umap)
        n_refs = 200
        shifts = np.round(4 * np.sin(np.arange(n_refs) / 9.0)).astype(int)
        panos = np.stack([np.roll(base, int(k), axis=1) for k in shifts])
        noise = rng.integers(-6, 7, panos.shape)
        panos = np.clip(panos.astype(np.int16) + noise, 0, 255).astype(np.uint8)
        route = Route.from_panoramas(panos, np.arange(n_refs) * 0.35, params)

        preprocess_ms, preprocess_cpu = _medians_ms(
            lambda: normalise_patches(unwarp(raw, umap), params.image), repeats=30 if quick else 300
        )

        g = strip_geometry(route.panorama_width, params.image)
        templates = np.stack([route.template(i, params.image) for i in range(11)])
        from core.icc import template_energy, template_spectrum

        bank = np.stack([template_spectrum(t, g) for t in templates])  # (11, F, H)
        spectra = bank.transpose(1, 0, 2)
        energy = np.array([template_energy(t, g) for t in templates])
        strip = measurement_strip(normalise_patches(base, params.image), params.image)

        def icc11() -> object:
            lam = correlate_spectra(spectra, measurement_spectrum(strip, g), g)
            return lam / energy[:, None]

        icc11_ms, icc11_cpu = _medians_ms(icc11, repeats=50 if quick else 500)
        spatial_ms = _median_ms(
            lambda: [icc_spatial(t, strip) for t in templates],
            repeats=1 if quick else 5,
            warmup=0 if quick else 1,
        )
        numpy_fft_ms = _median_ms(
            lambda: icc_numpy_fft(templates, strip), repeats=10 if quick else 100
        )

        nav = Navigator(route, params, umap)
        odom = OdometryIncrement(0.15, 0.15, 0.0)
        state = nav.initial_state()
        times, cpu_times = [], []
        for _ in range(40 if quick else 300):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            state, _out = nav.step(state, raw, odom)
            times.append(time.perf_counter() - t0)
            cpu_times.append(time.thread_time() - c0)
            if state.distance_m > route.length_m - 2.0:
                state = nav.initial_state()
        update_ms = statistics.median(times[5:]) * 1e3
        update_cpu = statistics.median(cpu_times[5:]) * 1e3

        replay = Navigator(route, params)
        state = replay.initial_state()
        n_frames = (n_refs - 3) * 35 // 15  # 15 cm steps over references 35 cm apart
        if quick:
            n_frames //= 8
        frames = [panos[min(i * 15 // 35, n_refs - 1)] for i in range(n_frames)]
        c0 = time.thread_time()
        t0 = time.perf_counter()
        for frame in frames:
            state, _out = replay.step(state, frame, odom)
        replay_fps = n_frames / (time.perf_counter() - t0)
        replay_cpu_fps = n_frames / max(time.thread_time() - c0, 1e-9)
    finally:
        cv2.setNumThreads(threads)
    return {
        "preprocess_ms": round(preprocess_ms, 4),
        "icc11_ms": round(icc11_ms, 4),
        "update_ms": round(update_ms, 4),
        "replay_fps": round(replay_fps, 1),
        # the same runs in thread CPU time (robust when other processes share the cores)
        "preprocess_cpu_ms": round(preprocess_cpu, 4),
        "icc11_cpu_ms": round(icc11_cpu, 4),
        "update_cpu_ms": round(update_cpu, 4),
        "replay_cpu_fps": round(replay_cpu_fps, 1),
        "baselines": {
            "icc11_spatial_ms": round(spatial_ms, 3),
            "icc11_numpy_fft_ms": round(numpy_fft_ms, 4),
        },
    }


def collect(only: list[str] | None = None) -> tuple[dict[str, Any], bool]:
    """Run the registered benchmarks; returns (merged result, all succeeded)."""
    names = {n for n, _ in BENCHMARKS}
    for name in only or []:
        if name not in names:
            raise ValueError(f"unknown benchmark {name!r}; known: {', '.join(sorted(names))}")
    result: dict[str, Any] = {"baselines": {}}
    errors: dict[str, str] = {}
    for name, spec in BENCHMARKS:
        if only and name not in only:
            continue
        try:
            # Entries may start servers that print banners (viser): keep stdout for the result.
            with contextlib.redirect_stdout(sys.stderr):
                part = dict(_load(spec)())
        except Exception as error:
            errors[name] = f"{type(error).__name__}: {error}"
            continue
        result["baselines"].update(part.pop("baselines", {}))
        clash = sorted(set(part) & set(result))
        if clash:
            errors[name] = f"metric name(s) already used: {', '.join(clash)}"
            continue
        result.update(part)
    if errors:
        result["errors"] = errors
    return result, not errors


def run(args: argparse.Namespace) -> int:
    result, ok = collect(args.only)
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            if key not in ("baselines", "errors"):
                print(f"{key}: {value}")
        for key in ("baselines", "errors"):
            for sub, v in result.get(key, {}).items():
                print(f"{key}.{sub}: {v}")
    if not ok:
        print("retrace bench: some benchmarks failed (see errors)", file=sys.stderr)
    return 0 if ok else 1
