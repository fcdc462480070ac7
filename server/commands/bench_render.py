"""`retrace bench` entry: `render_ms`, one simulated 640 x 480 raw frame including the donut warp.

Measures the simulator's `Renderer.render_raw` (ray casting at panorama resolution, lighting,
billboards, auto-gain, tone curve, donut remap, wobble, noise, JPEG round trip) on the
default campus world along the long route under the teaching condition, with a few
pedestrians about, on one core (OpenCV limited to one thread). Target: <= 20 ms.

Baselines measured in the same run: the ideal 360 x 70 panorama (`render_panorama`, no
camera model) and the camera stage alone (donut warp + noise + JPEG of a fixed panorama).
`render_campus_ms`: the same frames under the `campus` realism preset (terrain tilt,
vibration, motion blur, rolling shutter, drift, flare, mirror dirt), each frame preceded by
an untimed one 0.15 m and 0.25 s earlier so that the camera moves at 0.6 m/s as it does in
a run. `render_indoor_ms`: the same under `campus` with the laboratory's interior built
(`server.sim.lab`), at frames spread from 3 m before its door to the long route's end (the
corridor and the cluttered hall: more walls and hits per column, and the ceiling).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

TARGET_MS = 20.0


@dataclass(frozen=True, slots=True)
class RenderBench:
    """Median and 90th-percentile per-frame wall times (ms); `render_cpu_ms` = median CPU time
    of the process per raw frame (less sensitive to other load on a shared machine)."""

    render_ms: float
    render_p90_ms: float
    render_cpu_ms: float
    panorama_ms: float
    camera_stage_ms: float
    campus_ms: float
    campus_p90_ms: float
    campus_cpu_ms: float
    indoor_ms: float
    indoor_p90_ms: float
    indoor_cpu_ms: float
    frames: int
    target_ms: float = TARGET_MS


def bench_render(frames: int = 60, *, seed: int = 0) -> RenderBench:
    """Time `frames` raw renders at poses spread along the long route (one core)."""
    import cv2

    from core.types import Pose2D
    from server.data import SIM_CAMERA_FILE
    from server.formats import read_camera_model
    from server.sim.occluders import Occluders, crowd
    from server.sim.realism import realism
    from server.sim.render import Renderer
    from server.sim.terrain import build_terrain
    from server.sim.world import build_world

    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        world = build_world("campus", seed=seed)
        model = read_camera_model(SIM_CAMERA_FILE)
        route = world.routes["long"]
        people = crowd(world, 30, seed=seed)
        r = Renderer(
            world, model, "12:37-sunny", seed=seed, occluders=Occluders(pedestrians=people)
        )
        campus = realism("campus")
        rc = Renderer(
            world,
            model,
            "12:37-sunny",
            seed=seed,
            occluders=Occluders(pedestrians=people),
            options=campus.render_options(),
            terrain=build_terrain(world, campus.terrain, seed=seed),
        )
        lab_world = build_world("campus", seed=seed, indoor=True)
        ri = Renderer(
            lab_world,
            model,
            "12:37-sunny",
            seed=seed,
            options=campus.render_options(),
            terrain=build_terrain(lab_world, campus.terrain, seed=seed),
        )
        poses = [route.point_at(s) for s in np.linspace(0.0, route.length_m, frames)]
        last = np.linspace(route.length_m - 17.0, route.length_m, frames)  # 3 m before the door
        inside = [route.point_at(s) for s in last]
        poses = [
            Pose2D(p.x_m, p.y_m, p.theta_rad + 0.05 * math.sin(i)) for i, p in enumerate(poses)
        ]
        r.render_raw(poses[0], 0.0)  # warm caches
        r.render_panorama(poses[0], 0.0)
        rc.render_raw(poses[0], 0.0)
        ri.render_raw(inside[0], 0.0)
        raw_t, pano_t, cam_t, cpu_t, campus_t, campus_cpu = [], [], [], [], [], []
        indoor_t, indoor_cpu = [], []
        for i, pose in enumerate(poses):
            t_s = 0.25 * (i + 1)
            t0, c0 = time.perf_counter(), time.process_time()
            r.render_raw(pose, t_s)
            raw_t.append(time.perf_counter() - t0)
            cpu_t.append(time.process_time() - c0)
            t0 = time.perf_counter()
            r.render_panorama(pose, t_s)
            pano_t.append(time.perf_counter() - t0)
            back = 0.15  # m: 0.6 m/s over the 0.25 s before the timed frame
            rc.render_raw(_behind(pose, back), t_s - 0.25)
            t0, c0 = time.perf_counter(), time.process_time()
            rc.render_raw(pose, t_s)
            campus_t.append(time.perf_counter() - t0)
            campus_cpu.append(time.process_time() - c0)
            ri.render_raw(_behind(inside[i], back), t_s - 0.25)
            t0, c0 = time.perf_counter(), time.process_time()
            ri.render_raw(inside[i], t_s)
            indoor_t.append(time.perf_counter() - t0)
            indoor_cpu.append(time.process_time() - c0)
        fixed = r._tone(r._render_linear(poses[0], 0.0, r._raw_geom), 1.0)
        rng = np.random.default_rng(0)
        for i in range(frames):
            t0 = time.perf_counter()
            roi = r._donut.warp_roi(fixed, r._wobble(0.25 * i))
            roi = r._add_noise(roi, 2.0, rng)
            _ok, buf = cv2.imencode(".jpg", roi, [cv2.IMWRITE_JPEG_QUALITY, 80])
            r._donut.place(np.asarray(cv2.imdecode(buf, cv2.IMREAD_COLOR), np.uint8))
            cam_t.append(time.perf_counter() - t0)
    finally:
        cv2.setNumThreads(threads)
    ms = 1e3
    return RenderBench(
        render_ms=float(np.median(raw_t) * ms),
        render_p90_ms=float(np.percentile(raw_t, 90) * ms),
        render_cpu_ms=float(np.median(cpu_t) * ms),
        panorama_ms=float(np.median(pano_t) * ms),
        camera_stage_ms=float(np.median(cam_t) * ms),
        campus_ms=float(np.median(campus_t) * ms),
        campus_p90_ms=float(np.percentile(campus_t, 90) * ms),
        campus_cpu_ms=float(np.median(campus_cpu) * ms),
        indoor_ms=float(np.median(indoor_t) * ms),
        indoor_p90_ms=float(np.percentile(indoor_t, 90) * ms),
        indoor_cpu_ms=float(np.median(indoor_cpu) * ms),
        frames=frames,
    )


def _behind(pose: Any, back_m: float) -> Any:
    """The pose `back_m` behind `pose`, turned 0.05 rad: where the camera was a frame before."""
    from core.types import Pose2D

    c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
    return Pose2D(pose.x_m - back_m * c, pose.y_m - back_m * s, pose.theta_rad - 0.05)


def render_benchmarks() -> dict[str, Any]:
    """`retrace bench` registry entry (`server.commands.bench.BENCHMARKS`)."""
    b = bench_render()
    return {
        "render_ms": round(b.render_ms, 2),
        "render_p90_ms": round(b.render_p90_ms, 2),
        "render_cpu_ms": round(b.render_cpu_ms, 2),
        "render_campus_ms": round(b.campus_ms, 2),
        "render_campus_p90_ms": round(b.campus_p90_ms, 2),
        "render_campus_cpu_ms": round(b.campus_cpu_ms, 2),
        "render_indoor_ms": round(b.indoor_ms, 2),
        "render_indoor_p90_ms": round(b.indoor_p90_ms, 2),
        "render_indoor_cpu_ms": round(b.indoor_cpu_ms, 2),
        "baselines": {
            "render_panorama_ms": round(b.panorama_ms, 2),
            "render_camera_stage_ms": round(b.camera_stage_ms, 2),
        },
    }


def main() -> None:  # pragma: no cover - manual entry point
    print(json.dumps(asdict(bench_render())))


if __name__ == "__main__":  # pragma: no cover
    main()
