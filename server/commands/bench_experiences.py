"""`retrace bench` entry "experiences": the navigator update with 1 and 3 experiences.

Issue 18: the navigator matches every experience (the teaching plus the kept runs), so its
update cost grows with their number. Measured on the core benchmark's inputs
(`server.commands.bench._core_inputs`: a 200-reference route, a raw 640 x 480 frame): the
teaching alone (`experiences` 1, as the issue counts them) and the teaching plus two
experiences of the same places with other noise (3), stepped alternately in the same run
so that both see the same machine load. Medians over the steps (the first 5 out), wall and
thread-CPU ms, and the ratio 3 : 1 (target of the issue: <= 1.5).
"""

from __future__ import annotations

import statistics
import time
from typing import Any


def experience_benchmarks(*, quick: bool = False) -> dict[str, Any]:
    import cv2
    import numpy as np

    from core.experiences import Experience
    from core.navigator import Navigator
    from core.references import ArraySource
    from core.route import crop_rear_strips, crop_strips
    from core.types import OdometryIncrement
    from server.commands.bench import _core_inputs

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        inputs = _core_inputs()
        params, route = inputs.params, inputs.route
        rng = np.random.default_rng(1)
        experiences = []
        for k in range(2):
            noise = rng.integers(-12, 13, inputs.panos.shape)
            panos = np.clip(inputs.panos.astype(np.int16) + noise, 0, 255).astype(np.uint8)
            rear, _fov = crop_rear_strips(panos, params)
            experiences.append(Experience(
                ArraySource(crop_strips(panos, params.image), rear),
                np.full(route.n_references, 0.01 * (k + 1)), f"bench {k + 1}",
            ))  # fmt: skip
        navs = {
            1: Navigator(route, params, inputs.umap),
            3: Navigator(route, params, inputs.umap, experiences=tuple(experiences)),
        }
        states = {e: nav.initial_state() for e, nav in navs.items()}
        wall: dict[int, list[float]] = {1: [], 3: []}
        cpu: dict[int, list[float]] = {1: [], 3: []}
        odom = OdometryIncrement(0.15, 0.15, 0.0)
        for _ in range(40 if quick else 300):
            for e, nav in navs.items():
                c0 = time.thread_time()
                t0 = time.perf_counter()
                states[e], _out = nav.step(states[e], inputs.raw, odom)
                wall[e].append(time.perf_counter() - t0)
                cpu[e].append(time.thread_time() - c0)
                if states[e].distance_m > route.length_m - 2.0:
                    states[e] = nav.initial_state()
                nav.prefetch(states[e])  # as a run does, after the command
    finally:
        cv2.setNumThreads(threads)
    med = {
        (kind, e): statistics.median(series[e][5:]) * 1e3
        for kind, series in (("wall", wall), ("cpu", cpu))
        for e in (1, 3)
    }
    return {
        "update_experiences1_ms": round(med["wall", 1], 4),
        "update_experiences3_ms": round(med["wall", 3], 4),
        "update_experiences1_cpu_ms": round(med["cpu", 1], 4),
        "update_experiences3_cpu_ms": round(med["cpu", 3], 4),
        "update_experiences_ratio_3_1": round(med["cpu", 3] / med["cpu", 1], 3),
    }
