"""`retrace bench --route-km K`: memory and per-frame cost on a K km route (issue 19).

Builds a synthetic K km route and a 50 m one in a temporary route database through the
store's API (scenes that change smoothly along the route: random textures every 3.5 m,
blended linearly in between; a reference every 0.35 m stored as the console stores them,
front | rear strips, but in JPEG at quality 90 (see `CODEC`); a teaching frame every 5 cm
with the odometry only and a 1 x 1 placeholder image). Then, each in a fresh process that
imports only what the navigator needs (nothing else that ran in `retrace bench` counts):

* drives the navigator (ZK, default parameters, parallax on) on noisy panoramas 0.15 m
  apart along the long route from its middle and along the 50 m one (from its start, again
  near its end), the two interleaved step by step so that both see the same machine load,
  the routes read by window from the store (`server.store.references.StoreReferences`);
  then localises one panorama globally along the long route (`core.global_localisation`:
  the coarse scan streamed from the store);
* drives the 50 m route alone the same number of steps: the memory baseline.

Figures (K = 10 names them `*_10km_*`): `scale_build_s` (writing both routes),
`scale_references`, `scale_db_mb`, `scale_in_memory_strips_mb` (what the strips would take
in memory); `rss_mb` / `rss_peak_mb` (VmRSS / VmHWM of the navigator process after
driving both routes; `rss_imports_mb` before loading any), `rss_50m_mb` / `rss_50m_peak_mb`
(the 50 m route alone); `update_ms`, `update_50m_ms` (median navigator step, panorama in,
command out; `*_cpu_ms` in thread CPU time) and `update_ratio_10km_50m`; `scale_drive_m`;
`scale_cache`, the long route's strip cache while driving (block look-ups: hits, misses
read at once, waits for the prefetch thread, the longest stall in ms); `localise_10km_ms`
(`_cpu_ms`: process CPU time); and, with `console=True`, the whole console:
`retrace serve --sim` started on the database, VmRSS idle (`console_idle_rss_mb`), then
after listing the routes, localising on and asking for a run on the 50 m route
(`console_50m_*`) and the long one (`console_rss_mb`, `console_rss_peak_mb`); the runs are
refused (409: the simulator's camera does not see the synthetic scenes). Linux (/proc).
"""

from __future__ import annotations

import json
import math
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

SPACING_M = 0.35  # between references (the default selection's)
KEY_M = 3.5  # between the random scenes blended along the route
FRAME_M = 0.05  # between teaching frames
STEP_M = 0.15  # between panoramas of the drive
SHORT_M = 50.0
HEIGHT, WIDTH = 70, 360
#: JPEG at 90, not the console's WebP at 85 (`server.services.references`): WebP takes ~3 ms
#: to encode a strip here (90 s for 10 km), JPEG 0.13 ms; decoding (on the prefetch thread)
#: 0.06 ms against 0.3 ms a strip.
CODEC = "jpeg:90"
_CHUNK = 256  # references synthesised at a time


# ------------------------------------------------------------------- the synthetic world
def _keys(first: int, last: int, seed: int) -> NDArray[np.uint8]:
    """(last - first, H, W) uint8 scene textures first..last-1 (each its own seed)."""
    import cv2

    out = np.empty((last - first, HEIGHT, WIDTH), np.uint8)
    for k in range(first, last):
        rng = np.random.default_rng([seed, k])
        texture = rng.integers(0, 256, (HEIGHT, WIDTH), dtype=np.uint8)
        out[k - first] = cv2.GaussianBlur(texture, (0, 0), 1.5, borderType=cv2.BORDER_WRAP)
    return out


def panoramas_at(distance_m: NDArray[np.float64], seed: int) -> NDArray[np.uint8]:
    """(N, H, W) uint8 panoramas at increasing along-route distances (m): the two nearest
    scenes blended linearly (OpenCV's weighted sum, ~20 us a panorama)."""
    import cv2

    pos = np.asarray(distance_m, np.float64) / KEY_M
    lo = np.floor(pos).astype(np.intp)
    first = int(lo[0])
    keys = _keys(first, int(lo[-1]) + 2, seed)
    frac = pos - lo
    out = np.empty((pos.shape[0], HEIGHT, WIDTH), np.uint8)
    for i in range(pos.shape[0]):
        a, f = int(lo[i]) - first, float(frac[i])
        cv2.addWeighted(keys[a], 1.0 - f, keys[a + 1], f, 0.0, dst=out[i])
    return out


def build_route(store: Any, length_m: float, *, seed: int) -> tuple[int, int, int]:
    """Write a synthetic straight route of `length_m` (see the module docstring) through
    the store's API; returns (route id, reference set id, reference count)."""
    from core.params import NavParams
    from core.route import crop_rear_strips, crop_strips
    from server.store import ReferenceEntry, TeachFrame

    params = NavParams()
    n_frames = round(length_m / FRAME_M) + 1
    per_ref = round(SPACING_M / FRAME_M)
    frame_d: NDArray[np.float64] = np.arange(n_frames, dtype=np.float64) * FRAME_M
    ref_rows = np.arange(0, n_frames, per_ref)
    ref_d = frame_d[ref_rows]
    route_id = store.create_route(f"synthetic {length_m / 1000:g} km", info={"synthetic": True})
    tiny = np.zeros((1, 1), np.uint8)
    store.add_teach_frames(
        route_id,
        (TeachFrame(0.1 * i, float(d), 0.0, 0.0, float(d), float(d), tiny)
         for i, d in enumerate(frame_d)),
        batch=8192,
    )
    store.finish_route(route_id)
    _, rear_fov = crop_rear_strips(np.zeros((1, HEIGHT, WIDTH), np.uint8), params)

    def images() -> Iterator[NDArray[np.uint8]]:
        for a in range(0, ref_d.shape[0], _CHUNK):
            panos = panoramas_at(ref_d[a : a + _CHUNK], seed)
            rear, _ = crop_rear_strips(panos, params)
            parts = [crop_strips(panos, params.image)] + ([rear] if rear is not None else [])
            yield from np.concatenate(parts, axis=2)

    meta = {
        "synthetic": {"seed": seed, "key_m": KEY_M},
        "patch_px": params.image.patch_px,
        "template_fov_deg": params.image.template_fov_deg,
        "rear_fov_deg": rear_fov,
        "panorama_width": WIDTH,
        "panorama_height": HEIGHT,
        "codec": CODEC,
    }
    entries = [
        ReferenceEntry(int(r), float(d), False) for r, d in zip(ref_rows, ref_d, strict=True)
    ]
    rec = store.add_reference_set(
        route_id, meta, entries, images(), length_m=float(ref_d[-1]), codec=CODEC, batch=2048
    )
    return route_id, int(rec.id), len(entries)


# ------------------------------------------------------------------------- measuring
def memory_mb() -> tuple[float, float]:
    """(VmRSS, VmHWM) of this process (MB), from /proc/self/status."""
    return _status_mb(Path("/proc/self/status"))


def _status_mb(path: Path) -> tuple[float, float]:
    fields = {}
    for line in path.read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            fields[key] = int(value.split()[0]) / 1024.0
    return fields["VmRSS"], fields["VmHWM"]


def drive(db: str, set_ids: list[int], *, seed: int, steps: int) -> dict[str, Any]:
    """The navigator part, in the fresh process (see the module docstring): drive every
    route of `set_ids` `steps` steps of `STEP_M`, interleaved step by step, the first from
    its middle, the others from their start (again when near their end); then localise
    once along the first. Medians and the cache counts are the first route's; `*_others`
    the others'."""
    import cv2

    from core.global_localisation import localise
    from core.navigator import Navigator
    from core.params import NavParams
    from core.types import OdometryIncrement
    from server.services.references import load_route
    from server.store import RouteStore

    cv2.setNumThreads(1)
    imports_mb, _ = memory_mb()
    params = NavParams()
    odom = OdometryIncrement(STEP_M, STEP_M, 0.0)
    rng = np.random.default_rng(seed + 1)
    with RouteStore(db) as store:
        routes = [load_route(store, s) for s in set_ids]
        loaded_mb, _ = memory_mb()
        navs = [Navigator(r, params) for r in routes]
        starts = [0.5 * routes[0].length_m] + [0.0] * (len(routes) - 1)
        laps = [int((r.length_m - s - 2.0) / STEP_M) for r, s in zip(routes, starts, strict=True)]
        states = [nav.initial_state(s) for nav, s in zip(navs, starts, strict=True)]
        wall: list[list[float]] = [[] for _ in routes]
        cpu: list[list[float]] = [[] for _ in routes]
        driven = 0.0
        for i in range(steps):
            for k, nav in enumerate(navs):
                j = i % laps[k]
                if j == 0 and i:
                    states[k] = nav.initial_state(starts[k])
                pano = panoramas_at(np.array([starts[k] + j * STEP_M]), seed + k)[0]
                noisy = np.clip(pano + rng.integers(-4, 5, pano.shape), 0, 255).astype(np.uint8)
                c0, t0 = time.thread_time(), time.perf_counter()
                states[k], out = nav.step(states[k], noisy, odom if j else OdometryIncrement(
                    0.0, 0.0, 0.0))
                wall[k].append(time.perf_counter() - t0)
                cpu[k].append(time.thread_time() - c0)
                if k == 0:
                    driven = out.diagnostics.distance_m - starts[0]
        rss, peak = memory_mb()
        stats = routes[0].references.stats()  # type: ignore[attr-defined]
        result: dict[str, Any] = {
            "rss_mb": round(rss, 1),
            "rss_peak_mb": round(peak, 1),
            "rss_imports_mb": round(imports_mb, 1),
            "rss_loaded_mb": round(loaded_mb, 1),
            "drive_m": round(driven, 1),
            "cache": {
                "hits": stats.hits,
                "misses": stats.misses,
                "waits": stats.waits,
                "prefetched": stats.prefetched,
                "evicted": stats.evicted,
                "max_stall_ms": round(stats.max_stall_ms, 2),
                "capacity_refs": stats.capacity * routes[0].references.block,  # type: ignore[attr-defined]
            },
        }
        medians = [statistics.median(w[5:]) * 1e3 for w in wall]
        cpu_medians = [statistics.median(c[5:]) * 1e3 for c in cpu]
        result["update_ms"] = round(medians[0], 4)
        result["update_cpu_ms"] = round(cpu_medians[0], 4)
        result["update_p95_ms"] = round(float(np.percentile(wall[0][5:], 95)) * 1e3, 4)
        if len(routes) > 1:
            result["update_others_ms"] = round(medians[1], 4)
            result["update_others_cpu_ms"] = round(cpu_medians[1], 4)
            result["update_ratio"] = round(medians[0] / medians[1], 3)
            result["update_cpu_ratio"] = round(cpu_medians[0] / cpu_medians[1], 3)
            at = 0.3 * routes[0].length_m + 0.1
            probe = panoramas_at(np.array([at]), seed)[0]
            c0, t0 = time.process_time(), time.perf_counter()
            found = localise(routes[0], probe, params)
            result["localise_ms"] = round((time.perf_counter() - t0) * 1e3, 1)
            result["localise_cpu_ms"] = round((time.process_time() - c0) * 1e3, 1)
            result["localise_error_m"] = round(found.distance_m - at, 2)
            after, after_peak = memory_mb()
            result["rss_after_localise_mb"] = round(after, 1)
            result["rss_peak_after_localise_mb"] = round(after_peak, 1)
    return result


def _child(db: str, set_ids: list[int], seed: int, steps: int) -> dict[str, Any]:
    """`drive` in a fresh interpreter (`python -m server.commands.bench_scale`)."""
    child = subprocess.run(
        [sys.executable, "-m", "server.commands.bench_scale", db, str(seed), str(steps),
         *map(str, set_ids)],
        capture_output=True, text=True, check=False,
    )
    if child.returncode != 0:
        raise RuntimeError(f"the navigator process failed: {child.stderr.strip()[-800:]}")
    out: dict[str, Any] = json.loads(child.stdout)
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _call(url: str, body: dict[str, Any] | None = None, timeout_s: float = 120.0) -> Any:
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method="GET" if body is None else "POST")
    req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=timeout_s) as resp:
            return json.loads(resp.read() or b"null")
    except urllib.error.HTTPError as error:  # a refused run (409) is an answer too
        return {"status": error.code, "detail": json.loads(error.read() or b"null")}


def console_rss(routes_db: Path, route_id: int, short_id: int) -> dict[str, Any]:
    """`retrace serve --sim` on `routes_db`: RSS idle, after listing the routes, localising
    on and asking for a run on the 50 m route `short_id`, then on the long route
    `route_id` (see the module docstring)."""
    port = _free_port()
    env = {**os.environ, "RETRACE_ROUTES_DB": str(routes_db)}
    env.pop("RETRACE_CONFIG", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "server", "serve", "--sim", "--port", str(port)],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    base = f"http://127.0.0.1:{port}"
    status = Path(f"/proc/{proc.pid}/status")
    out: dict[str, Any] = {}
    try:
        deadline = time.monotonic() + 90.0
        while True:
            try:
                _call(base + "/api/status", timeout_s=2.0)
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError("retrace serve --sim did not start") from None
                time.sleep(0.5)
        time.sleep(5.0)  # the simulator's first frames, the live view's first clients
        out["console_idle_rss_mb"] = round(_status_mb(status)[0], 1)
        listed = _call(base + "/api/routes")
        out["console_routes"] = len(listed) if isinstance(listed, list) else None
        for name, rid in (("50m", short_id), ("long", route_id)):
            t0 = time.perf_counter()
            found = _call(base + f"/api/routes/{rid}/localise", {})
            seconds = time.perf_counter() - t0
            run = _call(base + "/api/runs", {"route_id": rid, "method": "zk"})
            rss, peak = _status_mb(status)
            key = "console" if name == "long" else "console_50m"
            out[f"{key}_rss_mb"] = round(rss, 1)
            out[f"{key}_rss_peak_mb"] = round(peak, 1)
            out[f"{key}_localise_s"] = round(seconds, 2)
            out[f"{key}_on_route"] = found.get("on_route") if isinstance(found, dict) else None
            out[f"{key}_run_status"] = run.get("status", 200) if isinstance(run, dict) else None
    finally:
        proc.terminate()
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return out


def scale_benchmarks(
    route_km: float = 10.0, *, steps: int = 1200, console: bool = True, seed: int = 0
) -> dict[str, Any]:
    """Build both routes, drive them in fresh processes and (optionally) measure the
    console (see the module docstring)."""
    from server.store import RouteStore

    if not (math.isfinite(route_km) and 0.1 <= route_km <= 100.0):
        raise ValueError(f"route_km must be in [0.1, 100], got {route_km!r}")
    km = f"{route_km:g}km"
    with tempfile.TemporaryDirectory(prefix="retrace-scale-") as tmp:
        routes_db = Path(tmp) / "routes_db"
        t0 = time.perf_counter()
        with RouteStore.open_in(routes_db, synchronous="NORMAL", image_codec="raw") as store:
            long_id, long_set, n_refs = build_route(store, route_km * 1000.0, seed=seed)
            short_id, short_set, _ = build_route(store, SHORT_M, seed=seed + 1)
            db = str(store.path)
            in_memory = _strip_bytes(store, long_set, n_refs)
        build_s = time.perf_counter() - t0
        both = _child(db, [long_set, short_set], seed, steps)
        short = _child(db, [short_set], seed + 1, steps)
        out: dict[str, Any] = {
            "route_km": route_km,
            "scale_build_s": round(build_s, 1),
            "scale_references": n_refs,
            "scale_db_mb": round(os.path.getsize(db) / 1e6, 1),
            "scale_in_memory_strips_mb": round(in_memory / 1e6, 1),
            "rss_mb": both["rss_mb"],
            "rss_peak_mb": both["rss_peak_mb"],
            "rss_imports_mb": both["rss_imports_mb"],
            "rss_50m_mb": short["rss_mb"],
            "rss_50m_peak_mb": short["rss_peak_mb"],
            "update_ms": both["update_ms"],
            "update_cpu_ms": both["update_cpu_ms"],
            "update_p95_ms": both["update_p95_ms"],
            "update_50m_ms": both["update_others_ms"],
            "update_50m_cpu_ms": both["update_others_cpu_ms"],
            f"update_ratio_{km}_50m": both["update_ratio"],
            f"update_cpu_ratio_{km}_50m": both["update_cpu_ratio"],
            "scale_drive_m": both["drive_m"],
            "scale_cache": both["cache"],
            f"localise_{km}_ms": both["localise_ms"],
            f"localise_{km}_cpu_ms": both["localise_cpu_ms"],
            f"localise_{km}_error_m": both["localise_error_m"],
            "rss_after_localise_mb": both["rss_after_localise_mb"],
            "rss_peak_after_localise_mb": both["rss_peak_after_localise_mb"],
        }
        if console:
            out.update(console_rss(routes_db, long_id, short_id))
    return out


def _strip_bytes(store: Any, set_id: int, n_refs: int) -> int:
    """Bytes the strips of set `set_id` take in memory (what an in-memory route holds)."""
    first = store.reference_images(set_id, 0, 1)
    return int(n_refs * first[0].nbytes)


def main(argv: list[str]) -> int:
    """The fresh navigator process: DB SEED STEPS SET_ID... -> one JSON object."""
    db, seed, steps, *sets = argv
    print(json.dumps(drive(db, [int(s) for s in sets], seed=int(seed), steps=int(steps))))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
