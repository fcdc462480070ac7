"""The texture atlas in another season, or wet (issue 17; beyond the paper, whose campus
was taught and repeated within months but whose future work names seasons).

`seasonal_atlas` returns the atlas of `server.sim.textures` with
- `foliage`: the leaf density of trees and bushes (1 = as taught, 0 = bare): the crown's
  alpha thinned by a seeded mask, what remains turned towards autumn brown;
- `grass_dry`: the lawn turned from green towards straw (0 = as taught, 1 = dry);
- `wet`: path, paving and gravel darkened as after rain (0 = dry, 1 = soaked: x0.6).
The colour changes are linear per texel, so they are applied to every mip level as it is;
the thinned crowns are built again level by level (`textures.level_stack`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from server.sim.textures import (
    SPRITE,
    SPRITE_COLS,
    TILE,
    TextureAtlas,
    build_atlas,
    level_stack,
    smooth_noise,
)

#: Sprites with leaves.
LEAFY = ("tree_round", "tree_tall", "tree_wide", "tree_sparse", "bush")
#: Ground tiles that darken when wet.
WETTABLE = ("path", "paving", "gravel")
#: BGR the leaves turn towards in autumn, and the lawn when dry.
AUTUMN_BGR = (30.0, 105.0, 175.0)
STRAW_BGR = (80.0, 160.0, 185.0)
#: A soaked surface reflects this fraction of its dry light.
WET_FACTOR = 0.6


def _check(name: str, value: float) -> float:
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    return float(value)


def _blend(pixels: NDArray[np.uint8], target: tuple[float, ...], amount: float) -> None:
    """Move `pixels` (..., >= 3 BGR channels, in place) towards `target` scaled by each
    pixel's own brightness (the texture stays), by `amount` (0..1)."""
    bgr = pixels[..., :3].astype(np.float32)
    lum = bgr.mean(axis=-1, keepdims=True) / 128.0
    out = (1.0 - amount) * bgr + amount * lum * np.asarray(target, np.float32)
    pixels[..., :3] = np.clip(out + 0.5, 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=8)
def seasonal_atlas(
    seed: int = 0, foliage: float = 1.0, grass_dry: float = 0.0, wet: float = 0.0
) -> TextureAtlas:
    """`build_atlas(seed)` in the season and wetness given (module docstring); the atlas
    itself when nothing changes. Cached per process."""
    foliage = _check("foliage", foliage)
    grass_dry = _check("grass_dry", grass_dry)
    wet = _check("wet", wet)
    base = build_atlas(seed)
    if foliage == 1.0 and grass_dry == 0.0 and wet == 0.0:
        return base
    opaque = base.opaque.copy()
    if grass_dry > 0:
        x0, y0 = base.opaque_origin(base.opaque_index["grass"])
        _blend(opaque[:, y0 : y0 + TILE, x0 : x0 + TILE], STRAW_BGR, 0.7 * grass_dry)
    if wet > 0:
        scale = 1.0 - (1.0 - WET_FACTOR) * wet
        for name in WETTABLE:
            x0, y0 = base.opaque_origin(base.opaque_index[name])
            tile = opaque[:, y0 : y0 + TILE, x0 : x0 + TILE, :3]
            tile[:] = np.clip(tile.astype(np.float32) * scale + 0.5, 0, 255).astype(np.uint8)
    sprites = base.sprites
    if foliage < 1.0:
        sprite0 = base.sprites[0].copy()
        rng = np.random.default_rng([seed, 0xFA11])
        for name in LEAFY:
            x0, y0 = base.sprite_origin(base.sprite_index[name])
            tile = sprite0[y0 : y0 + SPRITE, x0 : x0 + SPRITE]
            noise = smooth_noise((SPRITE, SPRITE), rng, scales=(2, 4, 8))
            keep = noise <= np.quantile(noise, foliage)  # `foliage` of the texels kept
            g = tile[..., 1].astype(np.int16)
            green = (g > tile[..., 0]) & (g > tile[..., 2])  # leaves; the trunk is brown
            leaves = green & (tile[..., 3] > 0)
            tile[..., 3] = np.where(leaves & ~keep, 0, tile[..., 3])
            crown = tile[leaves & keep]
            _blend(crown, AUTUMN_BGR, 0.8 * (1.0 - foliage))
            tile[leaves & keep] = crown
        sprites = level_stack(sprite0, SPRITE, SPRITE_COLS)
    return replace(base, opaque=opaque, sprites=sprites)
