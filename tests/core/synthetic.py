"""A tiny procedural world for core tests: vertical features around a straight route.

Each feature is a vertical object (x, y, height, radius, brightness); its image in the
panorama is a Gaussian in bearing (angular width ~ radius / distance) times a soft step in
elevation (from the ground to the top of the object). The panorama is the sum of the
features over a fixed background, rendered as one matrix product, grey uint8.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.camera import CameraModel


@dataclass(frozen=True)
class FeatureWorld:
    features: NDArray[np.float64]  # (F, 5): x, y, height, radius, brightness
    camera_height_m: float = 1.3

    @classmethod
    def random(
        cls, seed: int = 0, n: int = 300, length_m: float = 30.0, spread_m: float = 25.0,
        min_lateral_m: float = 2.0,
    ) -> FeatureWorld:
        rng = np.random.default_rng(seed)
        x = rng.uniform(-spread_m, length_m + spread_m, n)
        side = rng.choice([-1.0, 1.0], n)
        y = side * rng.uniform(min_lateral_m, spread_m, n)
        h = rng.uniform(0.5, 8.0, n)
        r = rng.uniform(0.1, 1.5, n)
        b = rng.uniform(-1.0, 1.0, n)
        return cls(np.stack([x, y, h, r, b], axis=1))

    def panorama(
        self, x: float, y: float, theta: float, camera: CameraModel | None = None,
        noise: float = 0.0, rng: np.random.Generator | None = None,
    ) -> NDArray[np.uint8]:
        cam = camera or CameraModel()
        bear = np.deg2rad(cam.bearings_deg()).astype(np.float32)  # clockwise from ahead
        elev = np.deg2rad(cam.elevations_deg()).astype(np.float32)
        f = self.features
        dx, dy = f[:, 0] - x, f[:, 1] - y
        dist = np.maximum(np.hypot(dx, dy), 0.3)
        # bearing of the feature, clockwise from the robot's heading
        fb = (-(np.arctan2(dy, dx) - theta)).astype(np.float32)
        diff = (bear[None, :] - fb[:, None] + np.float32(math.pi)) % np.float32(
            2 * math.pi
        ) - np.float32(math.pi)
        inv_w = (1.0 / np.maximum(f[:, 3] / dist, 0.01)).astype(np.float32)
        z = diff * inv_w[:, None]
        cols = np.exp(np.float32(-0.5) * z * z) * f[:, 4].astype(np.float32)[:, None]
        top = np.arctan2(f[:, 2] - self.camera_height_m, dist).astype(np.float32)
        bottom = np.arctan2(-self.camera_height_m, dist).astype(np.float32)
        soft = np.float32(0.02)
        rows = (1 / (1 + np.exp(-(top[None, :] - elev[:, None]) / soft))) * (
            1 / (1 + np.exp(-(elev[:, None] - bottom[None, :]) / soft))
        )
        img = 128.0 + 40.0 * np.einsum("rf,fc->rc", rows, cols).astype(np.float64)
        img += 20.0 * np.sin(elev * 3.0)[:, None]
        if noise > 0:
            g = rng or np.random.default_rng(0)
            img += g.normal(0.0, noise, img.shape)
        return np.clip(img, 0, 255).astype(np.uint8)


#: The straight test route of the navigator tests: references every 35 cm over 12 m.
ROUTE_LENGTH_M = 12.0
ROUTE_SPACING_M = 0.35


def straight_route_panoramas(world: FeatureWorld) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
    """Reference panoramas (N, H, W) along y = 0 heading +x, and their distances (N,) (m)."""
    d = np.arange(0.0, ROUTE_LENGTH_M + 1e-9, ROUTE_SPACING_M)
    return np.stack([world.panorama(x, 0.0, 0.0) for x in d]), d


def blurred_texture(seed: int, shape: tuple[int, int] = (70, 360)) -> NDArray[np.float64]:
    """Unit-variance Gaussian noise blurred by 1.5 px (a panorama's texture, grey levels
    about 128 + 30 x it)."""
    import cv2

    rng = np.random.default_rng(seed)
    out = np.asarray(cv2.GaussianBlur(rng.normal(0.0, 1.0, shape), (0, 0), 1.5), np.float64)
    return out / out.std()


def texture_image(texture: NDArray[np.float64]) -> NDArray[np.uint8]:
    """`texture` as a uint8 panorama: 128 + 30 x it, clipped."""
    return np.clip(128 + 30 * texture, 0, 255).astype(np.uint8)


def ghosted(
    texture: NDArray[np.float64], ghost_px: int, top: int, weight: float = 0.3
) -> NDArray[np.uint8]:
    """`texture` with a copy of itself `ghost_px` columns round, `weight` strong, in its top
    `top` rows and a strong negative one in the rows below, as a uint8 panorama: the top
    rows' ICC gets a second peak there (faint at the default weight), which the rows below
    cancel in the ICC over every row."""
    out = texture.copy()
    out[:top] += weight * np.roll(texture[:top], -ghost_px, axis=1)
    out[top:] -= 1.1 * np.roll(texture[top:], -ghost_px, axis=1)
    return texture_image(out)
