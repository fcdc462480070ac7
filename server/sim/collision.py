"""Collisions of the simulated robot's footprint with the world's solid things.

The P3-AT's body is a rectangle of 0.626 m x 0.505 m (ARIA's `p3at.p`: RobotLength 626,
RobotWidth 505, the turning centre in the middle). Solid things are the world's wall
segments (buildings, fences, hedges, stalls) and its billboard obstacles with a radius
(trunks, posts, benches, bins, bushes) as circles. A contact is reported like the robot's
bumper ring would: which end (front or rear) and which of its five segments, numbered left
to right as seen facing that end.

Geometry only: `SimRobotModel` asks whether a pose collides before it moves. The one piece
of state is a cache of the things near the last pose asked about (`Obstacles.near`), so a
check costs a few microseconds where nothing is near, whatever the size of the world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.types import Pose2D

F64 = NDArray[np.float64]

#: Half-length and half-width of the P3-AT body (m).
HALF_LENGTH_M = 0.313
HALF_WIDTH_M = 0.2525
#: Bumper segments on each end.
BUMPER_SEGMENTS = 5


@dataclass(frozen=True, slots=True)
class Contact:
    """Where the footprint touches something: `front` (else rear) and the bumper `segment`
    (0 = leftmost seen facing that end .. 4 = rightmost)."""

    front: bool
    segment: int


#: Radius of the circle around the turning centre that holds the footprint (m).
REACH_M = math.hypot(HALF_LENGTH_M, HALF_WIDTH_M)
#: How far the robot may move from where the nearby things were gathered (m).
NEAR_MARGIN_M = 1.0


@dataclass(frozen=True, slots=True, eq=False)
class Obstacles:
    """Solid things of a world.

    Attributes
    ----------
    a, b : (S, 2) wall segment end points (m).
    centres : (C, 2) round obstacle centres (m); `radii` (C,) their radii (m).
    """

    a: F64
    b: F64
    centres: F64
    radii: F64

    @staticmethod
    def none() -> Obstacles:
        """No solid things (an open plain)."""
        return Obstacles(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))

    def near(self, x_m: float, y_m: float, within_m: float) -> tuple[Obstacles, float]:
        """The things that come within `within_m` of (x_m, y_m), and the distance to the
        nearest of them (m; inf when there is none)."""
        p = np.array([x_m, y_m])
        e = self.b - self.a
        t = np.clip(
            np.einsum("ij,ij->i", p - self.a, e) / np.maximum(np.einsum("ij,ij->i", e, e), 1e-12),
            0.0, 1.0,
        )
        seg_d = np.hypot(*(self.a + t[:, None] * e - p).T)
        circ_d = np.hypot(*(self.centres - p).T) - np.where(self.radii > 0, self.radii, -np.inf)
        seg, circ = seg_d <= within_m, circ_d <= within_m
        nearest = float(min(seg_d.min(initial=math.inf), circ_d.min(initial=math.inf)))
        near = Obstacles(self.a[seg], self.b[seg], self.centres[circ], self.radii[circ])
        return near, nearest

    def contact(self, pose: Pose2D) -> Contact | None:
        """The contact of the footprint at `pose` with the nearest solid thing, or None."""
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        origin = np.array([pose.x_m, pose.y_m])
        rot = np.array([[c, s], [-s, c]])  # world -> body frame (x forward, y left)
        points = [_segment_contacts((self.a - origin) @ rot.T, (self.b - origin) @ rot.T)]
        points.append(_circle_contacts((self.centres - origin) @ rot.T, self.radii))
        hit = np.concatenate(points)
        if hit.shape[0] == 0:
            return None
        nearest = hit[int(np.argmin(np.hypot(hit[:, 0], hit[:, 1])))]
        return _bumper(float(nearest[0]), float(nearest[1]))


def _segment_contacts(p: F64, q: F64) -> F64:
    """(N, 2) body-frame contact points of segments p -> q that overlap the rectangle:
    the segment point nearest the centre (separating-axis test on x, y and the normal)."""
    if p.shape[0] == 0:
        return np.zeros((0, 2))
    lx, ly = HALF_LENGTH_M, HALF_WIDTH_M
    overlap = (
        (np.minimum(p[:, 0], q[:, 0]) <= lx) & (np.maximum(p[:, 0], q[:, 0]) >= -lx)
        & (np.minimum(p[:, 1], q[:, 1]) <= ly) & (np.maximum(p[:, 1], q[:, 1]) >= -ly)
    )
    d = q - p
    length = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    n = np.stack([-d[:, 1], d[:, 0]], axis=1) / length[:, None]
    reach = lx * np.abs(n[:, 0]) + ly * np.abs(n[:, 1])
    overlap &= np.abs(np.einsum("ij,ij->i", n, p)) <= reach
    if not overlap.any():
        return np.zeros((0, 2))
    p, d = p[overlap], d[overlap]
    t = np.clip(-np.einsum("ij,ij->i", p, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-12), 0, 1)
    out: F64 = p + t[:, None] * d
    return out


def _circle_contacts(centres: F64, radii: F64) -> F64:
    """(N, 2) body-frame points of the rectangle nearest each circle that overlaps it."""
    if centres.shape[0] == 0:
        return np.zeros((0, 2))
    nearest = np.stack(
        [
            np.clip(centres[:, 0], -HALF_LENGTH_M, HALF_LENGTH_M),
            np.clip(centres[:, 1], -HALF_WIDTH_M, HALF_WIDTH_M),
        ],
        axis=1,
    )
    gap = np.hypot(*(centres - nearest).T)
    solid = radii > 0
    out: F64 = nearest[solid & (gap <= radii)]
    return out


def _bumper(x_m: float, y_m: float) -> Contact:
    """The bumper segment that a contact at body-frame (x_m, y_m) presses: the end it is
    nearer, and its place across the width (a side contact presses the end's outer one)."""
    front = x_m >= 0.0
    across = (HALF_WIDTH_M - y_m) if front else (HALF_WIDTH_M + y_m)  # 0 .. 2 W, left to right
    segment = int(across / (2.0 * HALF_WIDTH_M) * BUMPER_SEGMENTS)
    return Contact(front=front, segment=min(BUMPER_SEGMENTS - 1, max(0, segment)))


def world_obstacles(walls_a: F64, walls_b: F64, centres: F64, radii: F64) -> Obstacles:
    """Obstacles from a world's wall segments and billboard obstacles (copies, float64)."""
    return Obstacles(
        np.asarray(walls_a, np.float64).reshape(-1, 2),
        np.asarray(walls_b, np.float64).reshape(-1, 2),
        np.asarray(centres, np.float64).reshape(-1, 2),
        np.asarray(radii, np.float64).reshape(-1),
    )


class ContactChecker:
    """`Obstacles.contact` through a cache of the things near the last pose checked
    (gathered again once the robot is `NEAR_MARGIN_M` away from where they were)."""

    def __init__(self, obstacles: Obstacles) -> None:
        self.obstacles = obstacles
        self._centre: tuple[float, float] | None = None
        self._near = obstacles
        self._nearest_m = 0.0  # distance from the centre to the nearest thing

    def contact(self, pose: Pose2D) -> Contact | None:
        """The contact of the footprint at `pose`, or None (as `Obstacles.contact`)."""
        c = self._centre
        moved = math.inf if c is None else math.hypot(pose.x_m - c[0], pose.y_m - c[1])
        if moved > NEAR_MARGIN_M:
            self._centre, moved = (pose.x_m, pose.y_m), 0.0
            self._near, self._nearest_m = self.obstacles.near(
                pose.x_m, pose.y_m, REACH_M + NEAR_MARGIN_M
            )
        if self._nearest_m - moved > REACH_M:  # nothing can reach the footprint
            return None
        return self._near.contact(pose)
