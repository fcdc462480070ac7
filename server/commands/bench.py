"""`retrace bench [--json]`: per-stage timings beside baselines measured in the same run.

Core figures (medians, one core: OpenCV limited to one thread while measuring):

* `preprocess_ms` - one 640 x 480 BGR frame -> normalised 360 x 70 panorama (remap straight
  from BGR through precomputed tables, grey, patch normalisation by box sums);
* `icc11_ms` - one normalised measurement against 11 stored references (row FFT of the
  measurement strip, Eq. 9 products summed over rows, inverse at the 77 lags);
* `update_ms` - a whole navigator step from a raw frame (the navigator unwarps and
  normalises only what its strips need: the top `Navigator.frame_rows` rows, of every
  column with the rear template, of the frontal strip's columns without it);
* `replay_fps` - navigator steps per second over stored panoramas (as a recorded run
  replays), spectrum-cache misses included;
* `*_cpu_ms`, `replay_cpu_fps` - the same measurements in thread CPU time, which stays
  meaningful when other processes share the cores (wall time then includes waiting);
* `baselines` - `icc11_spatial_ms` (direct spatial correlation) and `icc11_numpy_fft_ms`
  (one plain numpy FFT correlation per reference), same inputs, same run; and the previous
  per-frame path (`core.previous`, before issue 19's speed work, bit-identical outputs),
  timed interleaved with the current one: `preprocess_previous_ms`, `icc11_previous_ms`,
  `update_previous_ms` (+ `_cpu_`), `replay_previous_fps` (+ `_cpu_`); `*_speedup` in the
  result is previous over current (CPU time).
* `update_experiences{1,3}[_cpu]_ms`, `update_experiences_ratio_3_1` - the update with the
  teaching alone and with two experiences more (`server.commands.bench_experiences`).

Extending (simulator `render_ms`, console teleop latency, ...): append an entry to
`BENCHMARKS`, a tuple of `(name, "package.module:function")`. The function takes no
arguments and returns a flat dict of JSON-able metrics (medians, `_ms` / `_fps` names),
optionally with a `"baselines"` dict; its keys are merged into the output object (a key
clash is an error) and its baselines into `"baselines"`. Entries are imported lazily; one
that raises is reported under `"errors"` and makes the command exit 1. Keep each entry
well under 20 s: the whole command must finish in < 60 s. `--only NAME` runs one entry.
Longer entries go in `OPTIONAL` and run only when named: `--route-km K` runs "scale"
(`server.commands.bench_scale`: `rss_mb`, `update_ms` and `update_ratio_10km_50m` on a
synthetic K km route against a 50 m one, and the console's memory on it).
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
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from core.camera import UnwarpMap
    from core.image import StripGeometry
    from core.params import NavParams
    from core.route import Route

BENCHMARKS: tuple[tuple[str, str], ...] = (
    ("core", "server.commands.bench:core_benchmarks"),
    ("render", "server.commands.bench_render:render_benchmarks"),
    ("teleop", "server.commands.bench_teleop:teleop_benchmarks"),
    ("localise", "server.commands.bench_localise:localise_benchmarks"),
    ("experiences", "server.commands.bench_experiences:experience_benchmarks"),
)

#: Entries run only when asked for (`--only NAME`, or their own option): longer than the
#: 20 s of a default entry. "scale" is `--route-km K` (`server.commands.bench_scale`).
OPTIONAL: tuple[tuple[str, str], ...] = (
    ("scale", "server.commands.bench_scale:scale_benchmarks"),
)


def add_parser(subparsers: Any) -> None:
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "bench", help="time the navigation stages against baselines", description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--only", metavar="NAME", action="append",
        help="run only this entry (repeatable): "
        + ", ".join(n for n, _ in BENCHMARKS + OPTIONAL),
    )
    parser.add_argument(
        "--route-km", metavar="K", type=float,
        help="memory (rss_mb) and navigator update on a synthetic K km route against a 50 m "
        "one, and the console's memory on it: the scale entry alone (a minute or two)",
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


def _paired_medians_ms(
    fns: tuple[Callable[[], object], ...], repeats: int, warmup: int = 3
) -> list[tuple[float, float]]:
    """`_medians_ms` of each of `fns`, called in turn within each repeat, so that a load
    from other processes falls on all of them alike (a before/after in the same run)."""
    for fn in fns:
        for _ in range(warmup):
            fn()
    wall: list[list[float]] = [[] for _ in fns]
    cpu: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            fn()
            wall[i].append(time.perf_counter() - t0)
            cpu[i].append(time.thread_time() - c0)
    return [
        (statistics.median(w) * 1e3, statistics.median(c) * 1e3)
        for w, c in zip(wall, cpu, strict=True)
    ]


def _load(spec: str) -> Callable[..., dict[str, Any]]:
    module_name, _, func_name = spec.partition(":")
    func: Callable[..., dict[str, Any]] = getattr(importlib.import_module(module_name), func_name)
    return func


_N_REFS = 200  # references in the benchmark route, 0.35 m apart
#: Baselines that implement `correlate_spectra`'s maths (`_same_maths_icc`).
_SAME_MATHS = ("icc11_scipy_fft_ms", "icc11_pyfftw_ms")


def core_benchmarks(*, quick: bool = False) -> dict[str, Any]:
    """The core figures of issue 3 (see the module docstring); `quick` = few repeats."""
    import cv2

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        inputs = _core_inputs()
        stages = _stage_timings(inputs, quick)
        update, prefetch_ms = _update_timings(inputs, quick)
        replay = _replay_timings(inputs, quick)
    finally:
        cv2.setNumThreads(threads)
    same = {k: v for k, v in stages.items() if k in _SAME_MATHS}
    (update_ms, update_cpu), (prev_ms, prev_cpu) = update
    (replay_fps, replay_cpu_fps), (prev_fps, prev_cpu_fps) = replay
    return {
        "preprocess_ms": round(stages["preprocess_ms"], 4),
        "icc11_ms": round(stages["icc11_ms"], 4),
        "update_ms": round(update_ms, 4),
        "replay_fps": round(replay_fps, 1),
        # the same runs in thread CPU time (robust when other processes share the cores)
        "preprocess_cpu_ms": round(stages["preprocess_cpu_ms"], 4),
        "icc11_cpu_ms": round(stages["icc11_cpu_ms"], 4),
        "update_cpu_ms": round(update_cpu, 4),
        "replay_cpu_fps": round(replay_cpu_fps, 1),
        "prefetch_ms": round(prefetch_ms, 4),
        # the previous per-frame path over the current one, same run (CPU time)
        "preprocess_speedup": round(stages["preprocess_previous_cpu_ms"]
                                    / stages["preprocess_cpu_ms"], 3),
        "icc11_speedup": round(stages["icc11_previous_cpu_ms"] / stages["icc11_cpu_ms"], 3),
        "update_speedup": round(prev_cpu / update_cpu, 3),
        "replay_speedup": round(replay_cpu_fps / prev_cpu_fps, 3),
        # ours over the fastest other implementation of the same maths, same run
        "icc11_ratio_to_best": round(stages["icc11_ms"] / min(same.values()), 3),
        "baselines": {
            "icc11_spatial_ms": round(stages["icc11_spatial_ms"], 3),
            "icc11_numpy_fft_ms": round(stages["icc11_numpy_fft_ms"], 4),
            **{name: round(ms, 4) for name, ms in same.items()},
            "preprocess_previous_ms": round(stages["preprocess_previous_ms"], 4),
            "icc11_previous_ms": round(stages["icc11_previous_ms"], 4),
            "update_previous_ms": round(prev_ms, 4),
            "update_previous_cpu_ms": round(prev_cpu, 4),
            "replay_previous_fps": round(prev_fps, 1),
            "replay_previous_cpu_fps": round(prev_cpu_fps, 1),
        },
    }


@dataclass(frozen=True, eq=False)
class _CoreInputs:
    """What the core benchmarks run on.

    Attributes
    ----------
    params : default navigation parameters.
    raw : (480, 640, 3) uint8 textured BGR donut frame; `umap` its unwarp map.
    base : (H, W) uint8 panorama unwarped from `raw`.
    panos : (N, H, W) uint8 route panoramas: `base` rolled a few px, plus noise.
    route : the route of `panos`, references 0.35 m apart.
    """

    params: NavParams
    raw: NDArray[np.uint8]
    umap: UnwarpMap
    base: NDArray[np.uint8]
    panos: NDArray[np.uint8]
    route: Route


def _core_inputs() -> _CoreInputs:
    """Seeded inputs: the sim camera model (the default model without `server.data`)."""
    import cv2
    import numpy as np

    from core.camera import CameraModel, build_unwarp_map
    from core.image import unwarp
    from core.params import NavParams
    from core.route import Route

    rng = np.random.default_rng(0)
    params = NavParams()
    try:
        from server.data import SIM_CAMERA_FILE
        from server.formats import read_camera_model

        model = read_camera_model(SIM_CAMERA_FILE)
    except (ImportError, OSError):
        model = CameraModel()
    # a textured 640 x 480 BGR donut frame and a route of panoramas from its texture
    texture = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    raw = np.asarray(cv2.GaussianBlur(texture, (0, 0), 2), np.uint8)
    umap = build_unwarp_map(model, raw.shape)
    base = unwarp(raw, umap)
    shifts = np.round(4 * np.sin(np.arange(_N_REFS) / 9.0)).astype(int)
    panos = np.stack([np.roll(base, int(k), axis=1) for k in shifts])
    noise = rng.integers(-6, 7, panos.shape)
    panos = np.clip(panos.astype(np.int16) + noise, 0, 255).astype(np.uint8)
    route = Route.from_panoramas(panos, np.arange(_N_REFS, dtype=np.float64) * 0.35, params)
    return _CoreInputs(params, raw, umap, base, panos, route)


def _stage_timings(inputs: _CoreInputs, quick: bool) -> dict[str, float]:
    """Pre-processing and the 11-reference ICC (wall and CPU ms), and the two ICC
    baselines (wall ms), under the keys of the output."""
    import numpy as np

    from core import previous
    from core.icc import (
        correlate_spectra,
        icc_numpy_fft,
        icc_spatial,
        measurement_spectrum,
        template_energy,
        template_spectrum,
    )
    from core.image import measurement_strip, normalise_patches, strip_geometry, unwarp
    params, route = inputs.params, inputs.route
    (preprocess_ms, preprocess_cpu), (pre_prev_ms, pre_prev_cpu) = _paired_medians_ms(
        (
            lambda: normalise_patches(unwarp(inputs.raw, inputs.umap), params.image),
            lambda: previous.normalise_patches(unwarp(inputs.raw, inputs.umap), params.image),
        ),
        repeats=30 if quick else 300,
    )
    g = strip_geometry(route.panorama_width, params.image)
    templates = np.stack([route.template(i, params.image) for i in range(11)])
    bank = np.stack([template_spectrum(t, g) for t in templates])  # (11, F, H)
    spectra = bank.transpose(1, 0, 2)
    energy = np.array([template_energy(t, g) for t in templates])
    strip = measurement_strip(normalise_patches(inputs.base, params.image), params.image)

    def icc11() -> object:
        lam = correlate_spectra(spectra, measurement_spectrum(strip, g), g)
        return lam / energy[:, None]

    def icc11_previous() -> object:
        lam = previous.correlate_spectra(spectra, measurement_spectrum(strip, g), g)
        return lam / energy[:, None]

    (icc11_ms, icc11_cpu), (icc_prev_ms, icc_prev_cpu) = _paired_medians_ms(
        (icc11, icc11_previous), repeats=50 if quick else 500
    )
    spatial_ms = _median_ms(
        lambda: [icc_spatial(t, strip) for t in templates],
        repeats=1 if quick else 5,
        warmup=0 if quick else 1,
    )
    numpy_fft_ms = _median_ms(
        lambda: icc_numpy_fft(templates, strip), repeats=10 if quick else 100
    )
    ours = np.asarray(icc11())
    same_maths = {}
    for name, fn in _same_maths_icc(spectra, energy, strip, g).items():
        if not np.allclose(np.asarray(fn()), ours, rtol=1e-4, atol=1e-4):
            raise RuntimeError(f"baseline {name} does not compute the same ICC")
        same_maths[name] = _median_ms(fn, repeats=50 if quick else 500)
    return {
        "preprocess_ms": preprocess_ms,
        "preprocess_cpu_ms": preprocess_cpu,
        "icc11_ms": icc11_ms,
        "icc11_cpu_ms": icc11_cpu,
        "preprocess_previous_ms": pre_prev_ms,
        "preprocess_previous_cpu_ms": pre_prev_cpu,
        "icc11_previous_ms": icc_prev_ms,
        "icc11_previous_cpu_ms": icc_prev_cpu,
        "icc11_spatial_ms": spatial_ms,
        "icc11_numpy_fft_ms": numpy_fft_ms,
        **same_maths,
    }


def _same_maths_icc(
    spectra: NDArray[np.complex64],
    energy: NDArray[np.float64],
    strip: NDArray[np.float32],
    geometry: StripGeometry,
) -> dict[str, Callable[[], object]]:
    """Other implementations of `correlate_spectra` on the same stored spectra: the row
    FFT by scipy.fft and, when installed, by a planned pyFFTW transform (FFTW_MEASURE, one
    thread), then the same batched multiply-sum and 77-lag inverse. Keyed by metric name."""
    import numpy as np
    import scipy.fft

    from core.icc import _inverse_basis

    basis = _inverse_basis(geometry.fft_len, geometry.n_lags)
    f, k, _h = spectra.shape

    def rest(meas: NDArray[np.complex64]) -> object:  # meas (F, H)
        prod = np.matmul(spectra, meas[:, :, None]).reshape(f, k)
        stacked = np.ascontiguousarray(prod.T).view(np.float32)  # (K, 2F): Re, Im pairs
        return (stacked @ basis) / energy[:, None]

    out: dict[str, Callable[[], object]] = {
        "icc11_scipy_fft_ms": lambda: rest(scipy.fft.rfft(strip, axis=1).T),
    }
    try:
        import pyfftw
    except ImportError:
        return out
    buf = pyfftw.empty_aligned(strip.shape, dtype="float32")
    plan = pyfftw.builders.rfft(buf, axis=1, threads=1, planner_effort="FFTW_MEASURE")

    def with_fftw() -> object:
        buf[:] = strip
        return rest(plan().T)

    out["icc11_pyfftw_ms"] = with_fftw
    return out


def _update_timings(
    inputs: _CoreInputs, quick: bool
) -> tuple[tuple[tuple[float, float], tuple[float, float]], float]:
    """Median (wall, CPU) ms of a navigator step from the raw frame, for the current and
    the previous path (`core.previous.PreviousNavigator`, stepped in turn on the same
    frames), and the median wall ms of the `prefetch` that follows each current step as in
    a run (first 5 steps out)."""
    from core.navigator import Navigator
    from core.previous import PreviousNavigator
    from core.types import OdometryIncrement

    route = inputs.route
    navs = (
        Navigator(route, inputs.params, inputs.umap),
        PreviousNavigator(route, inputs.params, inputs.umap),
    )
    odom = OdometryIncrement(0.15, 0.15, 0.0)
    states = [nav.initial_state() for nav in navs]
    times: list[list[float]] = [[], []]
    cpu_times: list[list[float]] = [[], []]
    prefetch = []
    for _ in range(40 if quick else 300):
        for i, nav in enumerate(navs):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            state, _out = nav.step(states[i], inputs.raw, odom)
            times[i].append(time.perf_counter() - t0)
            cpu_times[i].append(time.thread_time() - c0)
            if state.distance_m > route.length_m - 2.0:
                state = nav.initial_state()
            t0 = time.perf_counter()
            nav.prefetch(state)
            if i == 0:
                prefetch.append(time.perf_counter() - t0)
            states[i] = state
    current, prev = (
        (statistics.median(times[i][5:]) * 1e3, statistics.median(cpu_times[i][5:]) * 1e3)
        for i in range(2)
    )
    return (current, prev), statistics.median(prefetch[5:]) * 1e3


def _replay_timings(
    inputs: _CoreInputs, quick: bool
) -> tuple[tuple[float, float], tuple[float, float]]:
    """(wall, CPU) navigator steps per second over the stored panoramas, 15 cm a step, for
    the current and the previous path, stepped in turn frame by frame."""
    from core.navigator import Navigator
    from core.previous import PreviousNavigator
    from core.types import OdometryIncrement

    navs = (Navigator(inputs.route, inputs.params), PreviousNavigator(inputs.route, inputs.params))
    odom = OdometryIncrement(0.15, 0.15, 0.0)
    states = [nav.initial_state() for nav in navs]
    n_frames = (_N_REFS - 3) * 35 // 15  # 15 cm steps over references 35 cm apart
    if quick:
        n_frames //= 8
    frames = [inputs.panos[min(i * 15 // 35, _N_REFS - 1)] for i in range(n_frames)]
    wall = [0.0, 0.0]
    cpu = [0.0, 0.0]
    for frame in frames:
        for i, nav in enumerate(navs):
            c0 = time.thread_time()
            t0 = time.perf_counter()
            states[i], _out = nav.step(states[i], frame, odom)
            wall[i] += time.perf_counter() - t0
            cpu[i] += time.thread_time() - c0
    current, prev = (
        (n_frames / max(wall[i], 1e-9), n_frames / max(cpu[i], 1e-9)) for i in range(2)
    )
    return current, prev


def collect(
    only: list[str] | None = None, *, route_km: float | None = None
) -> tuple[dict[str, Any], bool]:
    """Run the registered benchmarks (`BENCHMARKS`, or those of `only`, which may name
    `OPTIONAL` ones; `route_km` runs "scale" alone on a route that long); returns (merged
    result, all succeeded)."""
    names = {n for n, _ in BENCHMARKS + OPTIONAL}
    for name in only or []:
        if name not in names:
            raise ValueError(f"unknown benchmark {name!r}; known: {', '.join(sorted(names))}")
    if route_km is not None:
        only = ["scale"]
    result: dict[str, Any] = {"baselines": {}}
    errors: dict[str, str] = {}
    for name, spec in BENCHMARKS + OPTIONAL:
        if (only and name not in only) or (not only and (name, spec) in OPTIONAL):
            continue
        kwargs: dict[str, Any] = (
            {"route_km": route_km} if name == "scale" and route_km is not None else {}
        )
        try:
            # Entries may start servers that print banners (viser): keep stdout for the result.
            with contextlib.redirect_stdout(sys.stderr):
                part = dict(_load(spec)(**kwargs))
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
    result, ok = collect(args.only, route_km=args.route_km)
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
