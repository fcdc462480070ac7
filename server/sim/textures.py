"""Texture atlases for the simulator: real photo textures shipped offline, plus procedural ones.

Photo sources are the image files that scikit-image ships inside its wheel
(`skimage/data/brick.png`, `gravel.png`, `grass.png`, `astronaut.png`, ...; CC0 or public domain
per their docstrings). They are read straight from the installed package directory with
`cv2.imread`, never through `skimage.data` fetchers, so nothing is downloaded at run time. A
missing file falls back to seeded procedural noise (`TextureAtlas.photo_sources` says which).

Two atlases are built:

* the opaque atlas `(L, AH, AW, 3) uint8` BGR of 256 x 256 tiles for ground, facades, stalls
  and the far skyline;
* the sprite atlas `(L, SH, SW, 4) uint8` BGRA of 128 x 128 tiles for alpha billboards (trees,
  bushes, posts, benches, pedestrians, shoppers).

Level `l` of an atlas is the full-resolution atlas low-passed to a footprint of about `2**l`
texels ("mipmaps without the downsampling"), blurred per tile with reflected borders so it
matches the mirror tiling used for look-ups (`mirror_index`). Keeping full resolution at every
level lets one flat gather serve every level.
"""

from __future__ import annotations

import functools
import importlib.util
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

TILE = 256
SPRITE = 128
LEVELS = 6

U8 = NDArray[np.uint8]

# name -> (tile row, tile col) in the opaque atlas
_OPAQUE_TILES: tuple[str, ...] = (
    "grass",
    "gravel",
    "path",
    "paving",
    "facade_brick",
    "facade_concrete",
    "facade_glass",
    "facade_sandstone",
    "facade_mural",
    "facade_shopfront",
    "stall_red",
    "stall_blue",
    "stall_green",
    "skyline",
    "hedge",
    "fence",
    # the laboratory's interior (`server.sim.lab`), after the outdoor tiles so theirs stay put
    "floor",
    "ceiling",
    "plaster",
    "lab_bench",
    "shelf",
    "crate",
    "doorway",
)
_OPAQUE_COLS = 4

_SPRITE_TILES: tuple[str, ...] = (
    "tree_round",
    "tree_tall",
    "tree_wide",
    "tree_sparse",
    "bush",
    "lamp_post",
    "bollard",
    "bench",
    "bin",
    "sign",
    *(f"person{i}_{f}" for i in range(8) for f in (0, 1)),
    # last, so that every tile before keeps its place: what a changed world adds
    # (`server.sim.world_change`)
    "car",
    "bike",
)
SPRITE_COLS = 8


@dataclass(frozen=True)
class TextureAtlas:
    """Opaque and sprite atlases with their tile tables.

    Attributes
    ----------
    opaque:
        `(LEVELS, AH, AW, 4) uint8` opaque atlas, B, G, R and a zero pad byte (so one texel
        is one uint32, see `opaque32`); level 0 sharpest.
    sprites:
        `(LEVELS, SH, SW, 4) uint8` BGRA sprite atlas.
    opaque_index, sprite_index:
        Tile name -> tile number (row-major in its atlas).
    photo_sources:
        Photo name -> True if the shipped file was found (else procedural stand-in).
    """

    opaque: NDArray[np.uint8]
    sprites: NDArray[np.uint8]
    opaque_index: dict[str, int]
    sprite_index: dict[str, int]
    photo_sources: dict[str, bool]

    @property
    def opaque32(self) -> NDArray[np.uint32]:
        """Flat uint32 view of `opaque` (one texel per item; no copy)."""
        return self.opaque.reshape(-1, 4).view(np.uint32).ravel()

    @property
    def sprites32(self) -> NDArray[np.uint32]:
        """Flat uint32 view of `sprites` (one BGRA texel per item; no copy)."""
        return self.sprites.reshape(-1, 4).view(np.uint32).ravel()

    def opaque_origin(self, tile: int) -> tuple[int, int]:
        """Top-left pixel (x0, y0) of opaque tile number `tile`."""
        return (tile % _OPAQUE_COLS) * TILE, (tile // _OPAQUE_COLS) * TILE

    def sprite_origin(self, tile: int) -> tuple[int, int]:
        """Top-left pixel (x0, y0) of sprite tile number `tile`."""
        return (tile % SPRITE_COLS) * SPRITE, (tile // SPRITE_COLS) * SPRITE


def mirror_index(q: NDArray[np.int64] | NDArray[np.int32], n: int) -> NDArray[np.int64]:
    """Mirror-tile integer texel coordinates `q` into `[0, n)` (period `2n`, no seams)."""
    m = np.mod(q, 2 * n)
    return np.where(m < n, m, 2 * n - 1 - m)


def skimage_data_dir() -> Path | None:
    """The installed `skimage/data` folder, or None if scikit-image is not installed."""
    spec = importlib.util.find_spec("skimage")
    if spec is None or spec.origin is None:
        return None
    return Path(spec.origin).parent / "data"


def _photo(
    name: str, shape: tuple[int, int], rng: np.random.Generator
) -> tuple[NDArray[np.uint8], bool]:
    """A shipped photo resized to `shape` (h, w) as BGR, or seeded noise if absent."""
    folder = skimage_data_dir()
    if folder is not None:
        for ext in (".png", ".jpg"):
            path = folder / f"{name}{ext}"
            if path.is_file():
                img = cv2.imread(str(path), cv2.IMREAD_COLOR)
                if img is not None:
                    size = (shape[1], shape[0])
                    resized = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
                    return np.asarray(resized, np.uint8), True
    noise = smooth_noise(shape, rng, scales=(4, 16, 64))
    grey = (noise * 255).astype(np.uint8)
    return np.asarray(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR), np.uint8), False


def smooth_noise(
    shape: tuple[int, int], rng: np.random.Generator, scales: tuple[int, ...] = (8, 32)
) -> NDArray[np.float32]:
    """Seeded multi-octave value noise in [0, 1], `(h, w) float32`."""
    h, w = shape
    acc = np.zeros(shape, np.float32)
    total = 0.0
    for s in scales:
        small = rng.random((max(2, h // s), max(2, w // s))).astype(np.float32)
        acc += cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC) * s
        total += s
    acc /= total
    lo, hi = float(acc.min()), float(acc.max())
    return (acc - lo) / max(hi - lo, 1e-6)


def _tint(
    grey: NDArray[np.uint8] | NDArray[np.float32],
    bgr: tuple[float, float, float],
    contrast: float = 1.0,
) -> NDArray[np.uint8]:
    """Colourise a grey texture: mean maps to `bgr` (0..255), detail scaled by `contrast`."""
    g = grey.astype(np.float32)
    if g.ndim == 3:
        g = g.mean(axis=2, dtype=np.float32)
    g = g / max(float(g.mean()), 1.0)
    g = np.float32(1.0) + (g - np.float32(1.0)) * np.float32(contrast)  # float32 throughout
    out: NDArray[np.float32] = g[..., None] * np.asarray(bgr, np.float32)[None, None, :]
    return np.clip(out, 0, 255).astype(np.uint8)


def _grey_of(img: U8) -> U8:
    return np.asarray(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), np.uint8) if img.ndim == 3 else img


def _gaussian(img: U8, sigma_px: float) -> U8:
    """Gaussian blur of standard deviation `sigma_px` (OpenCV's default reflected borders)."""
    return np.asarray(cv2.GaussianBlur(img, (0, 0), sigma_px), np.uint8)


def _facade(
    base: NDArray[np.uint8],
    rng: np.random.Generator,
    *,
    windows: tuple[int, int],
    window_frac: tuple[float, float],
    glass_bgr: tuple[int, int, int],
    reflection: NDArray[np.uint8] | None = None,
) -> NDArray[np.uint8]:
    """A facade tile: `base` material with a grid of framed windows (tile = one bay x one floor)."""
    tile = base.copy()
    nx, ny = windows
    cw, ch = TILE // nx, TILE // ny
    ww, wh = int(cw * window_frac[0]), int(ch * window_frac[1])
    for j in range(ny):
        for i in range(nx):
            x0 = i * cw + (cw - ww) // 2
            y0 = j * ch + int((ch - wh) * 0.45)
            frame = (40, 40, 45)
            cv2.rectangle(tile, (x0 - 4, y0 - 4), (x0 + ww + 4, y0 + wh + 6), frame, -1)
            if reflection is not None:
                ry = int(rng.integers(0, reflection.shape[0] - wh))
                rx = int(rng.integers(0, reflection.shape[1] - ww))
                glass = reflection[ry : ry + wh, rx : rx + ww].astype(np.float32) * 0.45
                glass += np.asarray(glass_bgr, np.float32) * 0.55
            else:
                shade = 0.75 + 0.5 * rng.random()
                grad = np.linspace(1.15, 0.7, wh, dtype=np.float32)[:, None, None]
                glass = np.asarray(glass_bgr, np.float32)[None, None, :] * grad * shade
                glass = np.broadcast_to(glass, (wh, ww, 3)).copy()
            tile[y0 : y0 + wh, x0 : x0 + ww] = np.clip(glass, 0, 255).astype(np.uint8)
            # mullion
            cv2.line(tile, (x0 + ww // 2, y0), (x0 + ww // 2, y0 + wh), frame, 3)
            # sill
            cv2.rectangle(
                tile, (x0 - 6, y0 + wh + 4), (x0 + ww + 6, y0 + wh + 10), (200, 200, 205), -1
            )
    return tile


def _stall(bgr: tuple[int, int, int], goods: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """A market-stall wall tile: striped canopy on top, goods on a table below."""
    tile = np.zeros((TILE, TILE, 3), np.uint8)
    stripe = TILE // 8
    for i in range(8):
        colour = bgr if i % 2 == 0 else (235, 235, 235)
        tile[: TILE // 4, i * stripe : (i + 1) * stripe] = colour
    tile[TILE // 4 : TILE // 2] = (30, 30, 35)  # shade under the canopy
    tile[TILE // 2 :] = goods[: TILE - TILE // 2]
    tile[int(TILE * 0.72) : int(TILE * 0.76)] = (60, 90, 120)  # table edge
    return tile


def _tree_sprite(
    rng: np.random.Generator,
    leaves: NDArray[np.uint8],
    *,
    crown: tuple[float, float],
    crown_centre: float,
    trunk_w: float,
    sparse: float = 0.0,
    colour: tuple[int, int, int] = (40, 110, 60),
) -> NDArray[np.uint8]:
    """A tree billboard (BGRA): noisy leafy crown with soft alpha over a trunk."""
    s = SPRITE
    yy, xx = np.mgrid[0:s, 0:s].astype(np.float32) / s
    rx, ry = crown
    d = ((xx - 0.5) / rx) ** 2 + ((yy - crown_centre) / ry) ** 2
    noise = smooth_noise((s, s), rng, scales=(4, 8, 16))
    crown_a = np.clip((1.0 - d) * 3.0 + (noise - 0.5) * 2.5 - sparse * (noise < 0.5), 0, 1)
    leaf = _tint(leaves, colour, contrast=1.6).astype(np.float32)
    leaf *= (0.65 + 0.6 * noise)[..., None] * (1.15 - 0.5 * yy)[..., None]
    trunk = (np.abs(xx - 0.5) < trunk_w / 2) & (yy > crown_centre)
    img = np.zeros((s, s, 4), np.float32)
    img[..., :3] = leaf
    img[..., 3] = crown_a * 255
    img[trunk, :3] = np.asarray((45, 60, 85), np.float32) * (0.8 + 0.4 * noise[trunk])[:, None]
    img[trunk, 3] = 255
    return np.clip(img, 0, 255).astype(np.uint8)


def _person_sprite(rng: np.random.Generator, frame: int) -> NDArray[np.uint8]:
    """A pedestrian billboard (BGRA), `frame` 0/1 = legs together/apart."""
    s = SPRITE
    img = np.zeros((s, s, 4), np.uint8)
    shirt = tuple(int(v) for v in rng.integers(30, 230, 3))
    trousers = tuple(int(v) for v in rng.integers(20, 110, 3))
    skin_v = int(rng.integers(90, 200))
    skin = (int(skin_v * 0.75), int(skin_v * 0.85), skin_v)
    hair = tuple(int(v) for v in rng.integers(10, 70, 3))
    cx = s // 2

    def fill(pts: list[tuple[float, float]], col: tuple[int, ...]) -> None:
        arr = np.asarray([[cx + px * s, py * s] for px, py in pts], np.int32)
        cv2.fillPoly(img, [arr], (*col[:3], 255))

    cv2.circle(img, (cx, int(0.07 * s)), int(0.055 * s), (*skin, 255), -1)
    cv2.circle(img, (cx, int(0.05 * s)), int(0.05 * s), (*hair, 255), -1)
    fill([(-0.16, 0.14), (0.16, 0.14), (0.19, 0.5), (-0.19, 0.5)], shirt)
    fill([(-0.22, 0.16), (-0.16, 0.14), (-0.18, 0.46), (-0.24, 0.45)], shirt)
    fill([(0.22, 0.16), (0.16, 0.14), (0.18, 0.46), (0.24, 0.45)], shirt)
    spread = 0.13 if frame else 0.03
    fill([(-0.14, 0.5), (-0.01, 0.5), (-0.03 - spread, 0.98), (-0.12 - spread, 0.98)], trousers)
    fill([(0.01, 0.5), (0.14, 0.5), (0.12 + spread, 0.98), (0.03 + spread, 0.98)], trousers)
    return img


def _prop_sprite(kind: str, rng: np.random.Generator) -> NDArray[np.uint8]:
    """Posts, benches, bins and signs as BGRA billboards."""
    s = SPRITE
    img = np.zeros((s, s, 4), np.uint8)
    if kind == "lamp_post":
        img[:, s // 2 - 6 : s // 2 + 6] = (55, 60, 60, 255)
        img[: s // 12, s // 2 - 24 : s // 2 + 24] = (180, 220, 230, 255)
    elif kind == "bollard":
        img[:, s // 2 - 30 : s // 2 + 30] = (70, 70, 75, 255)
        img[s // 10 : s // 5, s // 2 - 30 : s // 2 + 30] = (200, 210, 215, 255)
    elif kind == "bench":
        wood = (50, 90, 140, 255)
        img[int(s * 0.0) : int(s * 0.35), :] = wood
        img[int(s * 0.08) : int(s * 0.12), :] = (30, 55, 90, 255)
        img[int(s * 0.45) : int(s * 0.58), :] = wood
        img[int(s * 0.58) :, 8:20] = (40, 40, 40, 255)
        img[int(s * 0.58) :, s - 20 : s - 8] = (40, 40, 40, 255)
    elif kind == "bin":
        img[:, 10 : s - 10] = (40, 80, 40, 255)
        img[: s // 8, 4 : s - 4] = (30, 30, 30, 255)
    elif kind == "sign":
        img[:, s // 2 - 5 : s // 2 + 5] = (90, 90, 90, 255)
        col = tuple(int(v) for v in rng.integers(60, 230, 3))
        img[: int(s * 0.4), 8 : s - 8] = (*col, 255)
        img[int(s * 0.12) : int(s * 0.2), 20 : s - 20] = (250, 250, 250, 255)
    return img


def _vehicle_sprite(kind: str, rng: np.random.Generator) -> NDArray[np.uint8]:
    """A parked car (side view: body, windows, wheels) or a bicycle as a BGRA billboard."""
    s = SPRITE
    img = np.zeros((s, s, 4), np.uint8)
    if kind == "car":
        paint = tuple(int(v) for v in rng.integers(30, 220, 3))
        body = np.asarray([[2, 0.78 * s], [2, 0.5 * s], [0.22 * s, 0.45 * s], [0.32 * s, 0.2 * s],
                           [0.72 * s, 0.2 * s], [0.85 * s, 0.45 * s], [s - 3, 0.5 * s],
                           [s - 3, 0.78 * s]], np.int32)  # fmt: skip
        cv2.fillPoly(img, [body], (*paint, 255))
        glass = np.asarray([[0.36 * s, 0.25 * s], [0.68 * s, 0.25 * s], [0.78 * s, 0.44 * s],
                            [0.27 * s, 0.44 * s]], np.int32)  # fmt: skip
        cv2.fillPoly(img, [glass], (120, 95, 70, 255))
        img[int(0.25 * s) : int(0.44 * s), int(0.52 * s) : int(0.54 * s)] = (*paint, 255)
        for cx in (0.2, 0.8):
            cv2.circle(img, (int(cx * s), int(0.8 * s)), int(0.13 * s), (25, 25, 25, 255), -1)
            cv2.circle(img, (int(cx * s), int(0.8 * s)), int(0.06 * s), (150, 150, 150, 255), -1)
    elif kind == "bike":
        frame = tuple(int(v) for v in rng.integers(20, 230, 3))
        for cx in (0.22, 0.78):
            cv2.circle(img, (int(cx * s), int(0.72 * s)), int(0.2 * s), (20, 20, 20, 255), 4)
        pts = [(0.22, 0.72), (0.45, 0.4), (0.72, 0.4), (0.78, 0.72), (0.5, 0.72), (0.45, 0.4)]
        line = np.asarray([[x * s, y * s] for x, y in pts], np.int32)
        cv2.polylines(img, [line], False, (*frame, 255), 5)
        bars = (  # (x0, y0, x1, y1) in sprite fractions, colour, width (px)
            ((0.5, 0.72, 0.72, 0.4), (*frame, 255), 5),  # down tube
            ((0.72, 0.4, 0.7, 0.25), (60, 60, 60, 255), 4),  # stem
            ((0.62, 0.25, 0.78, 0.25), (60, 60, 60, 255), 4),  # handlebar
            ((0.4, 0.33, 0.5, 0.33), (30, 30, 30, 255), 6),  # saddle
        )
        for (x0, y0, x1, y1), colour, width in bars:
            a, b = (int(x0 * s), int(y0 * s)), (int(x1 * s), int(y1 * s))
            cv2.line(img, a, b, colour, width)
    return img


def _blur(src: NDArray[np.float32], sigma: float) -> NDArray[np.float32]:
    """Gaussian low-pass with reflected borders; wide kernels run on a downsampled copy."""
    h, w = src.shape[:2]
    f = 1
    while sigma / f > 2.5 and min(h, w) // (2 * f) >= 8:
        f *= 2
    if f == 1:
        return np.asarray(cv2.GaussianBlur(src, (0, 0), sigma, borderType=cv2.BORDER_REFLECT))
    small = cv2.resize(src, (w // f, h // f), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (0, 0), sigma / f, borderType=cv2.BORDER_REFLECT)
    # reflect-pad before upsampling so the edges interpolate like the mirror tiling
    pad = cv2.copyMakeBorder(small, 1, 1, 1, 1, cv2.BORDER_REFLECT)
    up = cv2.resize(pad, ((w // f + 2) * f, (h // f + 2) * f), interpolation=cv2.INTER_LINEAR)
    return np.asarray(up[f : f + h, f : f + w])


def level_stack(base: NDArray[np.uint8], tile: int, cols: int) -> NDArray[np.uint8]:
    """Per-tile Gaussian low-pass levels (reflected borders), `(LEVELS, *base.shape)`."""
    out = np.empty((LEVELS, *base.shape), np.uint8)
    out[0] = base
    rows = base.shape[0] // tile
    for r in range(rows):
        for c in range(cols):
            sl = (slice(r * tile, (r + 1) * tile), slice(c * tile, (c + 1) * tile))
            src = base[sl].astype(np.float32)
            if src.shape[-1] == 4:  # blur premultiplied colour
                a = src[..., 3:4] / 255.0
                src = np.concatenate([src[..., :3] * a, src[..., 3:4]], axis=2)
            for lvl in range(1, LEVELS):
                blurred = _blur(src, 0.6 * (2.0**lvl - 1.0))
                if blurred.shape[-1] == 4:
                    alpha = blurred[..., 3:4] / 255.0
                    rgb = np.where(alpha > 1e-3, blurred[..., :3] / np.maximum(alpha, 1e-3), 0)
                    blurred = np.concatenate([rgb, blurred[..., 3:4]], axis=2)
                out[lvl][sl] = np.clip(blurred + 0.5, 0, 255).astype(np.uint8)
    return out


def _pad4(bgr: NDArray[np.uint8]) -> NDArray[np.uint8]:
    out = np.zeros((*bgr.shape[:-1], 4), np.uint8)
    out[..., :3] = bgr
    return out


# photo name -> (h, w) it is resized to
_PHOTOS: dict[str, tuple[int, int]] = {
    "brick": (TILE, TILE),
    "gravel": (TILE, TILE),
    "grass": (TILE, TILE),
    "astronaut": (TILE, TILE),
    "coffee": (TILE, TILE),
    "chelsea": (TILE, TILE),
    "rocket": (TILE, TILE),
    "hubble_deep_field": (TILE, TILE),
    "camera": (TILE, TILE),
    "text": (TILE // 2, TILE),
}


@functools.lru_cache(maxsize=4)
def build_atlas(seed: int = 0) -> TextureAtlas:
    """Build (and cache per process) the texture atlases for `seed`.

    The photo textures are the same for every seed; the seed only varies procedural detail
    (window reflections, noise, sprite colours). Deterministic for a given seed.
    """
    rng = np.random.default_rng([seed, 0x7E57])  # drawn from in this order: photos, tiles, sprites
    photos: dict[str, U8] = {}
    found: dict[str, bool] = {}
    for name, shape in _PHOTOS.items():
        photos[name], found[name] = _photo(name, shape, rng)
    tiles = _opaque_tiles(photos, rng)
    # own generator: the outdoor tiles and the sprites draw exactly what they did before
    tiles.update(_interior_tiles(photos, np.random.default_rng([seed, 0x1AB])))
    opaque0 = _pack(tiles, _OPAQUE_TILES, TILE, _OPAQUE_COLS, 3)
    sprite0 = _pack(_sprite_tiles(photos, rng, seed), _SPRITE_TILES, SPRITE, SPRITE_COLS, 4)
    return TextureAtlas(
        opaque=_pad4(level_stack(opaque0, TILE, _OPAQUE_COLS)),
        sprites=level_stack(sprite0, SPRITE, SPRITE_COLS),
        opaque_index={n: i for i, n in enumerate(_OPAQUE_TILES)},
        sprite_index={n: i for i, n in enumerate(_SPRITE_TILES)},
        photo_sources=found,
    )


def _pack(tiles: dict[str, U8], names: tuple[str, ...], size: int, cols: int, channels: int) -> U8:
    """Tiles `names` laid out row-major, `cols` to a row, in one `(rows * size, cols * size,
    channels)` image (unused slots zero)."""
    rows = -(-len(names) // cols)
    out = np.zeros((rows * size, cols * size, channels), np.uint8)
    for i, name in enumerate(names):
        r, c = divmod(i, cols)
        out[r * size : (r + 1) * size, c * size : (c + 1) * size] = tiles[name]
    return out


def _opaque_tiles(photos: dict[str, U8], rng: np.random.Generator) -> dict[str, U8]:
    """The opaque tiles by name: ground, facades, stalls, skyline, hedge and fence."""
    brick, gravel, grass = photos["brick"], photos["gravel"], photos["grass"]
    astronaut, coffee, text = photos["astronaut"], photos["coffee"], photos["text"]
    tiles: dict[str, U8] = {}
    tiles["grass"] = _tint(_grey_of(grass), (60, 125, 85), contrast=1.3)
    tiles["gravel"] = _tint(_grey_of(gravel), (140, 165, 180), contrast=1.1)
    concrete = _gaussian(_grey_of(gravel), 2.0)
    tiles["path"] = _tint(concrete, (165, 168, 170), contrast=0.6)
    pav = np.asarray(cv2.rotate(_grey_of(brick), cv2.ROTATE_90_CLOCKWISE), np.uint8)
    tiles["paving"] = _tint(pav, (125, 140, 165), contrast=0.9)
    red_brick = _tint(_grey_of(brick), (60, 80, 150), contrast=1.2)
    tiles["facade_brick"] = _facade(
        red_brick,
        rng,
        windows=(2, 1),
        window_frac=(0.55, 0.55),
        glass_bgr=(95, 80, 70),
        reflection=photos["hubble_deep_field"],
    )
    conc = _tint(_gaussian(_grey_of(gravel), 1.0), (175, 180, 185), contrast=0.5)
    tiles["facade_concrete"] = _facade(
        conc, rng, windows=(3, 1), window_frac=(0.7, 0.5), glass_bgr=(110, 95, 80)
    )
    glass_base = np.full((TILE, TILE, 3), (120, 110, 100), np.uint8)
    tiles["facade_glass"] = _facade(
        glass_base,
        rng,
        windows=(4, 2),
        window_frac=(0.92, 0.85),
        glass_bgr=(150, 120, 90),
        reflection=photos["camera"],
    )
    sand = _tint(_grey_of(gravel), (150, 190, 215), contrast=0.7)
    tiles["facade_sandstone"] = _facade(
        sand, rng, windows=(2, 1), window_frac=(0.35, 0.6), glass_bgr=(70, 60, 55)
    )
    mural = np.concatenate(
        [astronaut[:, : TILE // 2], coffee[:, TILE // 4 : 3 * TILE // 4]], axis=1
    )
    tiles["facade_mural"] = np.asarray(cv2.addWeighted(mural, 0.85, red_brick, 0.15, 0), np.uint8)
    shop = conc.copy()
    shop[TILE // 3 :, 10 : TILE - 10] = cv2.resize(photos["chelsea"], (TILE - 20, TILE - TILE // 3))
    shop[TILE // 12 : TILE // 12 + TILE // 6, 10 : TILE - 10] = cv2.resize(
        text, (TILE - 20, TILE // 6)
    )
    tiles["facade_shopfront"] = shop
    tiles["stall_red"] = _stall((40, 40, 200), coffee)
    tiles["stall_blue"] = _stall((180, 90, 30), photos["rocket"])
    tiles["stall_green"] = _stall((50, 160, 60), astronaut)
    tiles["skyline"] = _tint(_gaussian(_grey_of(grass), 3.0), (70, 95, 80), contrast=2.0)
    tiles["hedge"] = _tint(_grey_of(grass), (35, 95, 50), contrast=1.8)
    fence = np.full((TILE, TILE, 3), (90, 95, 95), np.uint8)
    fence[:, ::32] = (40, 40, 40)
    fence[:: TILE // 3, :] = (40, 40, 40)
    tiles["fence"] = fence
    return tiles


def _interior_tiles(photos: dict[str, U8], rng: np.random.Generator) -> dict[str, U8]:
    """The laboratory's tiles: vinyl floor, a ceiling grid with light panels, plaster walls
    with posters, a whiteboard and a door, bench fronts, shelves, crates, and the dark
    doorway seen from afar. A wall tile's bottom row is its foot."""
    tiles: dict[str, U8] = {}
    speckle = smooth_noise((TILE, TILE), rng, scales=(2, 8, 32))
    floor = _tint(speckle, (150, 160, 168), contrast=0.35)
    shade = 0.88 + 0.24 * rng.random((5, 5))  # 0.512 m squares, each a slightly other batch
    floor = (floor * np.kron(shade, np.ones((52, 52)))[:TILE, :TILE, None]).astype(np.uint8)
    floor[::51], floor[:, ::51] = (95, 100, 105), (95, 100, 105)
    tiles["floor"] = floor
    ceiling = _tint(smooth_noise((TILE, TILE), rng, scales=(2, 8)), (222, 226, 228), 0.15)
    ceiling[::64], ceiling[:, ::64] = (150, 152, 155), (150, 152, 155)  # 0.64 m grid
    ceiling[68:124, 4:124] = (255, 255, 255)  # one light panel per 2.56 m tile
    ceiling[66:68, 2:126] = ceiling[124:126, 2:126] = (170, 170, 172)
    tiles["ceiling"] = ceiling
    plaster = _tint(smooth_noise((TILE, TILE), rng, scales=(4, 16, 64)), (196, 204, 206), 0.2)
    plaster[TILE - 9 :] = (70, 72, 75)  # skirting (tile = 4 m along, 3 m up)
    poster = cv2.resize(photos["astronaut"], (40, 52))
    plaster[100:152, 14:54] = poster
    board = 250 - (255 - cv2.resize(photos["text"], (80, 34))) // 3
    plaster[96:130, 80:160] = board
    plaster[94:96, 78:162] = plaster[130:132, 78:162] = (120, 120, 125)
    plaster[76:TILE - 9, 186:222] = (45, 85, 120)  # a wooden door, 2.1 m
    plaster[150:156, 214:218] = (180, 180, 185)
    tiles["plaster"] = plaster
    bench = np.full((TILE, TILE, 3), (88, 92, 96), np.uint8)  # 1.8 m along, 0.9 m up
    bench[:22] = (40, 40, 42)  # the worktop's edge
    for x0 in range(6, TILE, 64):
        cv2.rectangle(bench, (x0, 34), (x0 + 52, 200), (140, 146, 150), -1)
        cv2.rectangle(bench, (x0 + 18, 60), (x0 + 34, 66), (60, 60, 64), -1)
    bench[214:] = (30, 30, 32)  # the shadow under the bench
    tiles["lab_bench"] = bench
    shelf = np.full((TILE, TILE, 3), (60, 75, 90), np.uint8)  # 1.2 m along, 2 m up
    for y0 in range(0, TILE, 64):
        shelf[y0 : y0 + 6] = (120, 130, 140)
        x = 4
        while x < TILE - 8:
            w = int(rng.integers(6, 22))
            h = int(rng.integers(30, 56))
            colour = tuple(int(c) for c in rng.integers(30, 230, 3))
            shelf[y0 + 64 - h : y0 + 64, x : x + w] = colour
            x += w + int(rng.integers(0, 4))
    tiles["shelf"] = shelf
    crate = _tint(smooth_noise((TILE, TILE), rng, scales=(2, 16)), (70, 125, 165), 0.3)
    crate[118:138] = (150, 170, 185)  # tape
    crate[:4], crate[-4:], crate[:, :4], crate[:, -4:] = ((50, 85, 115),) * 4
    tiles["crate"] = crate
    # the doorway from afar: the lamp-lit corridor's average, blurred by the distance
    tiles["doorway"] = _tint(smooth_noise((TILE, TILE), rng, scales=(8, 32)), (150, 156, 160), 0.3)
    return tiles


def _sprite_tiles(photos: dict[str, U8], rng: np.random.Generator, seed: int) -> dict[str, U8]:
    """The sprite tiles by name: trees and bushes, props, and two walking frames of each of
    the eight pedestrians (their colours from their own `seed`-derived generator)."""
    leaves = np.asarray(
        cv2.resize(_grey_of(photos["grass"]), (SPRITE, SPRITE), interpolation=cv2.INTER_AREA),
        np.uint8,
    )
    sprites: dict[str, U8] = {
        "tree_round": _tree_sprite(
            rng, leaves, crown=(0.48, 0.36), crown_centre=0.38, trunk_w=0.07
        ),
        "tree_tall": _tree_sprite(
            rng, leaves, crown=(0.42, 0.45), crown_centre=0.45, trunk_w=0.06, colour=(45, 95, 55)
        ),
        "tree_wide": _tree_sprite(
            rng, leaves, crown=(0.5, 0.3), crown_centre=0.32, trunk_w=0.08, colour=(40, 120, 80)
        ),
        "tree_sparse": _tree_sprite(
            rng,
            leaves,
            crown=(0.46, 0.4),
            crown_centre=0.4,
            trunk_w=0.05,
            sparse=1.0,
            colour=(50, 120, 95),
        ),
        "bush": _tree_sprite(
            rng, leaves, crown=(0.5, 0.5), crown_centre=0.55, trunk_w=0.0, colour=(35, 100, 55)
        ),
    }
    for kind in ("lamp_post", "bollard", "bench", "bin", "sign"):
        sprites[kind] = _prop_sprite(kind, rng)
    for i in range(8):
        for f in (0, 1):  # same colours in both walking frames
            sprites[f"person{i}_{f}"] = _person_sprite(np.random.default_rng([seed, 0xFEE7, i]), f)
    vehicles = np.random.default_rng([seed, 0xCA2])  # its own: the tiles above stay as they were
    for kind in ("car", "bike"):
        sprites[kind] = _vehicle_sprite(kind, vehicles)
    return sprites
