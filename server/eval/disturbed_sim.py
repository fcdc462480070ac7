"""The simulator with a sweep's disturbances (`experiments.Disturbance`) applied to a repeat.

- *occlusion*: people standing beside the taught path (0.5-2.5 m either side of it, so the
  robot's way stays clear), as many as it takes to change the target fraction of the
  panorama (`CoverageScene.people_covering`): the fraction is measured, not assumed, by
  rendering the ideal panorama along the taught path with and without them at a fixed gain;
- *exposure*: the camera's auto-gain aims `exposure_stops` EV off the condition's target
  (`Condition.exposure_bias`), a camera whose exposure differs from the teaching camera's;
- *speed*: the simulated P3-AT's settable maximum is raised (never above its top speed) so
  the robot can drive as fast as the sweep asks.

`DisturbedSim` is `SimHardware` with those hooks; everything else is the simulator's own.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.camera import CameraModel
from core.types import Pose2D
from server.services.ground_truth import arclength, heading_at, point_at
from server.sim.conditions import condition as lookup_condition
from server.sim.hardware import SimHardware
from server.sim.occluders import Occluders, Pedestrian
from server.sim.render import Renderer
from server.sim.robot_model import ModelLimits
from server.sim.world import World

#: People beside the path per metre of it at most (both sides together).
MAX_PEOPLE_PER_M = 60.0
#: Their distance from the taught path's centre line (m): the robot (0.5 m wide) passes.
PEOPLE_OFFSET_M = (0.5, 2.5)
#: The coverage renders' fixed gain (the condition's gain ceiling set to the floor of the
#: auto-gain), so that people change only the pixels they cover, not the exposure.
COVERAGE_GAIN = 0.25
#: A pixel counts as covered when the people change its grey level by more than this (DN).
COVERED_DN = 3
#: Panoramas rendered along the path to measure the covered fraction.
COVERAGE_POSES = 16


def people_beside(path_xy: ArrayLike, count: int, *, seed: int) -> tuple[Pedestrian, ...]:
    """The first `count` of a seeded sequence of people standing beside the (N, 2) path.

    Prefixes nest (more people only add to fewer), so the covered fraction grows with
    `count`.
    """
    xy = np.asarray(path_xy, dtype=np.float64)
    s_all = arclength(xy)
    rng = np.random.default_rng([seed, 0x0CC1])
    total = max(1, math.ceil(MAX_PEOPLE_PER_M * float(s_all[-1])))
    s = rng.uniform(0.0, float(s_all[-1]), total)
    side = np.where(rng.random(total) < 0.5, -1.0, 1.0)
    offset = rng.uniform(*PEOPLE_OFFSET_M, total) * side
    person = rng.integers(8, size=total)
    height = rng.uniform(1.55, 1.9, total)
    width = rng.uniform(0.5, 0.62, total)
    centre = np.asarray(point_at(xy, s), dtype=np.float64).reshape(-1, 2)
    heading = np.asarray(heading_at(xy, s), dtype=np.float64).ravel()
    left = np.stack([-np.sin(heading), np.cos(heading)], axis=1)
    at = centre + offset[:, None] * left
    return tuple(
        Pedestrian(
            a=(float(at[k, 0]), float(at[k, 1])),
            b=(float(at[k, 0]), float(at[k, 1])),
            offset_m=0.0,
            speed_mps=0.0,
            phase_s=0.0,
            person=int(person[k]),
            height_m=float(height[k]),
            width_m=float(width[k]),
        )
        for k in range(min(count, total))
    )


def path_poses(path_xy: ArrayLike, n: int = COVERAGE_POSES) -> list[Pose2D]:
    """`n` poses evenly along the (N, 2) path, heading along it."""
    xy = np.asarray(path_xy, dtype=np.float64)
    s = np.linspace(0.0, float(arclength(xy)[-1]), n)
    here = np.asarray(point_at(xy, s), np.float64).reshape(-1, 2)
    heading = np.asarray(heading_at(xy, s), np.float64).ravel()
    return [Pose2D(float(p[0]), float(p[1]), float(h)) for p, h in zip(here, heading, strict=True)]


@dataclass(frozen=True, slots=True, eq=False)
class CoverageScene:
    """Where a covered fraction is measured: the world, the camera model, the repeat's
    lighting condition (a name) and the renderer's seed."""

    world: World
    camera_model: CameraModel
    condition: str
    seed: int = 0

    def panoramas(
        self, people: Sequence[Pedestrian], poses: Sequence[Pose2D]
    ) -> list[NDArray[np.uint8]]:
        """Ideal grey panoramas at `poses` with `people`, exposed at the fixed
        `COVERAGE_GAIN`."""
        fixed = replace(lookup_condition(self.condition), gain_max=COVERAGE_GAIN)
        renderer = Renderer(
            self.world, self.camera_model, fixed, seed=self.seed,
            occluders=Occluders(tuple(people)),
        )  # fmt: skip
        return [renderer.render_panorama(p, 0.0, grey=True) for p in poses]

    def covered(
        self,
        people: Sequence[Pedestrian],
        poses: Sequence[Pose2D],
        *,
        empty: Sequence[NDArray[np.uint8]] | None = None,
    ) -> float:
        """Mean fraction of panorama pixels that `people` change (> `COVERED_DN`) at
        `poses`; `empty` are `panoramas((), poses)` (rendered when not given)."""
        if not people:
            return 0.0
        if empty is None:
            empty = self.panoramas((), poses)
        crowded = self.panoramas(people, poses)
        changed = [
            np.abs(a.astype(np.int16) - b.astype(np.int16)) > COVERED_DN
            for a, b in zip(empty, crowded, strict=True)
        ]
        return float(np.mean([c.mean() for c in changed]))

    def people_covering(
        self, path_xy: ArrayLike, target: float
    ) -> tuple[tuple[Pedestrian, ...], float]:
        """The fewest people beside the path that cover at least `target` of the panorama,
        and the fraction they cover (bisection on the nested `people_beside` prefixes; when
        even the most do not reach `target`, all of them and what they cover)."""
        if target <= 0:
            return (), 0.0
        everyone = people_beside(path_xy, 10**9, seed=self.seed)
        poses = path_poses(path_xy)
        empty = self.panoramas((), poses)
        lo, hi = 0, len(everyone)
        best = self.covered(everyone, poses, empty=empty)
        if best < target:
            return everyone, best
        while hi - lo > 1:  # covered(lo) < target <= covered(hi)
            mid = (lo + hi) // 2
            c = self.covered(everyone[:mid], poses, empty=empty)
            if c >= target:
                hi, best = mid, c
            else:
                lo = mid
        return everyone[:hi], best


class DisturbedSim(SimHardware):
    """`SimHardware` plus people beside the route and an exposure offset (module docstring).

    Parameters
    ----------
    extra_people : people added to whatever `occluders` names.
    exposure_stops : auto-gain target offset (EV) of every camera this builds.
    max_speed_mps : the robot's settable maximum speed (m/s; None: the simulator's).
    measured : what was measured of the disturbance (kept as `measured`).
    **kwargs : `SimHardware`'s.
    """

    def __init__(
        self,
        *,
        extra_people: Sequence[Pedestrian] = (),
        exposure_stops: float = 0.0,
        max_speed_mps: float | None = None,
        measured: Mapping[str, float] | None = None,
        **kwargs: Any,
    ) -> None:
        self.measured = dict(measured or {})
        self.extra_people = tuple(extra_people)
        self.exposure_stops = float(exposure_stops)
        if max_speed_mps is not None:
            top = ModelLimits().top_speed_mps
            if not 0 < max_speed_mps <= top:
                raise ValueError(f"max_speed_mps must be in (0, {top:g}], got {max_speed_mps}")
            model_kwargs = dict(kwargs.pop("model_kwargs", None) or {})
            model_kwargs["limits"] = ModelLimits(max_speed_mps=max_speed_mps)
            kwargs["model_kwargs"] = model_kwargs
        super().__init__(**kwargs)
        if max_speed_mps is not None:
            self.robot.max_speed_mps = max_speed_mps

    def _build_occluders(self) -> Any:
        base = super()._build_occluders()
        if not self.extra_people:
            return base
        return replace(base, pedestrians=base.pedestrians + self.extra_people)

    def _build_camera(self, condition: str) -> Any:
        camera = super()._build_camera(condition)
        if self.exposure_stops:
            renderer = camera.renderer
            cond = renderer.cond
            renderer.condition = replace(
                cond, exposure_bias=cond.exposure_bias + self.exposure_stops
            )
        return camera
