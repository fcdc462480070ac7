"""Where the rays of a panorama meet the ceilings of `World.roofs` (indoors, issue 17).

The renderer's world is 2.5-D: walls stand on the ground and the sky is above them. Under a
roof a ray that rises above every wall's top meets the ceiling instead: the plane
z = `Roofs.height` over the roofed rectangle, seen from below. This module finds those
pixels; the renderer textures and lights them like the ground.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from server.sim.world import Roofs

F32 = NDArray[np.float32]


@dataclass(frozen=True, slots=True, eq=False)
class CeilingHits:
    """The pixels that see a ceiling (flat indices into the rows above the horizon),
    the hit points (m, world frame), the distance along the ray (m) and the roof's tile."""

    index: NDArray[np.int64]
    x_m: F32
    y_m: F32
    t_m: F32
    material: NDArray[np.int32]


def ceiling_hits(
    roofs: Roofs,
    x_m: float,
    y_m: float,
    cos_phi: F32,
    sin_phi: F32,
    tan_el: F32,
    camera_height_m: float,
    depth: F32,
) -> CeilingHits | None:
    """The ceiling seen from (x_m, y_m) by each pixel of the rows above the horizon.

    Parameters
    ----------
    cos_phi, sin_phi : (W,) world ray directions of the columns.
    tan_el : (R,) tangent of each row's elevation (R rows above the horizon).
    depth : (R, W) distance (m) along each ray to what the pixel sees so far (inf: sky);
        a ceiling hit must be nearer.

    Returns
    -------
    None when no pixel sees a ceiling.
    """
    best_t = np.full(depth.shape, np.inf, np.float32)
    best_k = np.full(depth.shape, -1, np.int64)
    up = tan_el > 1e-4
    for k in range(roofs.count):
        rise = roofs.height[k] - camera_height_m
        if rise <= 0:
            continue
        t = np.where(up, np.float32(rise) / np.maximum(tan_el, 1e-4), np.inf).astype(np.float32)
        with np.errstate(invalid="ignore"):  # inf x 0 (a level ray due north): NaN, no hit
            hx = x_m + t[:, None] * cos_phi[None, :]
            hy = y_m + t[:, None] * sin_phi[None, :]
        x0, y0, x1, y1 = roofs.rect[k]
        inside = (hx >= x0) & (hx <= x1) & (hy >= y0) & (hy <= y1)
        tt = np.broadcast_to(t[:, None], depth.shape)
        win = inside & (tt < depth) & (tt < best_t)
        best_t[win] = tt[win]
        best_k[win] = k
    index = np.flatnonzero(best_k >= 0)
    if not index.size:
        return None
    cols = index % depth.shape[1]
    t = best_t.ravel()[index]
    return CeilingHits(
        index,
        (x_m + t * cos_phi[cols]).astype(np.float32),
        (y_m + t * sin_phi[cols]).astype(np.float32),
        t,
        roofs.material[best_k.ravel()[index]].astype(np.int32),
    )
