"""Image pre-processing: unwarp, greyscale, patch normalisation, templates and strips.

Paper Section IV-C/IV-D. The same steps apply to reference and measurement images:
grey -> unwarp to azimuth x elevation -> patch normalisation (Eq. 8). A reference *template*
is the frontal 180 deg of a normalised reference panorama times a Gaussian azimuth weight;
a *measurement strip* is the frontal 180 deg +/- the search range of the current one.

Deviation: the raw BGR frame is remapped first and converted to grey afterwards (both
linear, so this equals grey-then-remap up to rounding) because it touches 70 x 360 pixels
instead of 640 x 480.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from core.camera import UnwarpMap
from core.params import ImageParams

U8 = NDArray[np.uint8]
F32 = NDArray[np.float32]


def check_image(image: object, name: str) -> NDArray[np.generic]:
    if not isinstance(image, np.ndarray):
        raise TypeError(f"{name} must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise TypeError(f"{name} must be uint8, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] in (3, 4):
        return image
    if image.ndim == 2:
        return image
    raise ValueError(f"{name} must be (H, W) grey or (H, W, 3) BGR, got shape {image.shape}")


def to_grey(image: NDArray[np.uint8]) -> U8:
    """(H, W) uint8 grey from (H, W) grey or (H, W, 3|4) BGR(A) uint8."""
    image = check_image(image, "image")  # type: ignore[assignment]
    if image.ndim == 2:
        return image
    code = cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
    return np.asarray(cv2.cvtColor(image, code), dtype=np.uint8)


def unwarp(raw: NDArray[np.uint8], unwarp_map: UnwarpMap) -> U8:
    """Unwarp a raw donut frame (grey or BGR uint8) to an (H, W) uint8 grey panorama.

    Bilinear sampling through the precomputed tables; samples outside the frame are 0.
    """
    raw = check_image(raw, "raw frame")  # type: ignore[assignment]
    if raw.shape[:2] != unwarp_map.raw_shape:
        raise ValueError(
            f"raw frame is {raw.shape[1]}x{raw.shape[0]} but the unwarp map was built for "
            f"{unwarp_map.raw_shape[1]}x{unwarp_map.raw_shape[0]}"
        )
    y0, y1, x0, x1 = unwarp_map.roi
    pano = cv2.remap(
        raw[y0:y1, x0:x1],
        unwarp_map.map1,
        unwarp_map.map2,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return to_grey(np.asarray(pano, dtype=np.uint8))


def _window_counts(n: int, patch: int) -> NDArray[np.float64]:
    half = patch // 2
    r = np.arange(n)
    counts: NDArray[np.float64] = (
        np.minimum(r + half, n - 1) - np.maximum(r - half, 0) + 1
    ).astype(np.float64)
    return counts


@lru_cache(maxsize=16)
def _inv_counts(height: int, width: int, patch: int, wrap: bool = False) -> NDArray[np.float32]:
    """(H, W) 1 / pixels inside each clipped window; with `wrap` the rows alone are clipped."""
    rows = _window_counts(height, patch)[:, None]
    cols = np.full((1, width), float(patch)) if wrap else _window_counts(width, patch)[None, :]
    inv = (1.0 / (rows * cols)).astype(np.float32)
    inv.setflags(write=False)
    return inv


@lru_cache(maxsize=16)
def _filled(height: int, width: int, value: float) -> NDArray[np.float32]:
    """Read-only (H, W) float32 array of `value` (rounded to float32)."""
    out = np.full((height, width), np.float32(value), np.float32)
    out.setflags(write=False)
    return out


def normalise_patches(
    panorama: NDArray[np.uint8], params: ImageParams, *, wrap: bool = True
) -> F32:
    """Patch normalisation, Eq. 8: (I - mu) / sigma over a patch x patch neighbourhood.

    mu and sigma (population) come from box sums of I and I^2 (both window ends
    included; float32 on I - 128, exact for 8-bit input). With `wrap` (a full 360 deg
    panorama) azimuth wraps around; otherwise, and
    always at the top and bottom rows, the neighbourhood holds only the pixels that exist.
    sigma is floored at `params.sigma_floor`, so flat regions give finite values near 0,
    never NaN or inf.

    Parameters
    ----------
    panorama : (H, W) uint8 panorama (or an azimuth strip of one, with `wrap=False`).
    params : image parameters (`patch_px`, `sigma_floor`).
    wrap : the image spans 360 deg of azimuth.

    Returns
    -------
    (H, W) float32 normalised image.
    """
    if not isinstance(panorama, np.ndarray):
        raise TypeError(f"panorama must be a numpy array, got {type(panorama).__name__}")
    if panorama.ndim != 2:
        raise ValueError(f"panorama must be 2-D (H, W), got shape {panorama.shape}")
    if panorama.dtype != np.uint8:
        raise TypeError(f"panorama must be uint8, got {panorama.dtype}")
    patch = params.patch_px
    half = patch // 2
    h, w = panorama.shape
    if w <= patch:
        raise ValueError(f"panorama width {w} must exceed the patch size {patch}")
    # centred on 128 so float32 box sums of squares stay exact (< 2^24); with `wrap` the
    # image is written once into a buffer padded by half a patch of wrapped columns
    padded = w + 2 * half if wrap else w
    src = np.empty((h, padded), np.float32)
    inner = src[:, half : half + w] if wrap else src
    np.subtract(panorama, np.float32(128.0), out=inner)
    if wrap:
        src[:, :half] = src[:, w : w + half]
        src[:, half + w :] = src[:, half : 2 * half]
    inv = _inv_counts(h, padded if wrap else w, patch, wrap)
    # box sums of I and I^2 (boxFilter of the squares: faster than sqrBoxFilter, and
    # exact either way, since every partial sum is an integer below 2^24); the arithmetic
    # below runs over the padded width (contiguous), the padding is cut off at the end
    mean = cv2.boxFilter(
        src, cv2.CV_32F, (patch, patch), normalize=False, borderType=cv2.BORDER_CONSTANT
    )
    var = np.multiply(src, src)
    cv2.boxFilter(
        var, cv2.CV_32F, (patch, patch), dst=var, normalize=False,
        borderType=cv2.BORDER_CONSTANT,
    )
    np.multiply(mean, inv, out=mean)
    np.multiply(var, inv, out=var)
    var -= np.multiply(mean, mean)
    np.maximum(var, _filled(h, padded, params.sigma_floor**2), out=var)  # (a scalar: 3x slower)
    cv2.sqrt(var, dst=var)  # IEEE square root, as np.sqrt, in 2/3 of its time
    out = np.subtract(src, mean, out=mean)
    out /= var
    if wrap:
        result: F32 = np.ascontiguousarray(out[:, half : half + w])
        return result
    return out


@dataclass(frozen=True, slots=True, eq=False)
class StripGeometry:
    """Where templates and measurement strips sit in a W-column panorama.

    Attributes
    ----------
    width : panorama width W (columns = 360 deg).
    template_cols : (Wt,) panorama columns of the template (the frontal 180 deg).
    strip_cols : (Wm,) panorama columns of the measurement strip (mod W), Wm = Wt + 2 s.
    search_px : s, the search range (px); lags run -s..+s.
    weight : (Wt,) Gaussian azimuth weight of the template columns.
    fft_len : FFT length along azimuth (>= Wm, a fast size).
    deg_per_px : 360 / W.
    """

    width: int
    template_cols: NDArray[np.intp]
    strip_cols: NDArray[np.intp]
    search_px: int
    weight: NDArray[np.float32]
    fft_len: int
    deg_per_px: float

    @property
    def n_lags(self) -> int:
        """Number of correlation lags, 2 s + 1."""
        return 2 * self.search_px + 1

    def lags_deg(self) -> NDArray[np.float64]:
        """(2 s + 1,) shift of each lag (deg): -s..+s times 360 / W."""
        lags = np.arange(-self.search_px, self.search_px + 1, dtype=np.float64)
        out: NDArray[np.float64] = lags * self.deg_per_px
        return out


@lru_cache(maxsize=32)
def strip_geometry(width: int, params: ImageParams) -> StripGeometry:
    """Template / strip geometry for a panorama `width` columns wide (cached)."""
    if width < 8:
        raise ValueError(f"panorama width must be >= 8, got {width}")
    deg_per_px = 360.0 / width
    n_t = max(2, round(params.template_fov_deg / deg_per_px))
    s = max(1, round(params.search_deg / deg_per_px))
    first = width // 2 - n_t // 2
    template_cols = np.arange(first, first + n_t)
    strip_cols = np.arange(first - s, first + n_t + s) % width
    bearings = (template_cols + 0.5) * deg_per_px - 180.0
    weight = np.exp(-0.5 * (bearings / params.weight_sigma_deg) ** 2).astype(np.float32)
    fft_len = n_t + 2 * s
    for arr in (template_cols, strip_cols, weight):
        arr.setflags(write=False)
    return StripGeometry(
        width=width,
        template_cols=template_cols,
        strip_cols=strip_cols,
        search_px=s,
        weight=weight,
        fft_len=fft_len,
        deg_per_px=deg_per_px,
    )


def template_rows(height: int, params: ImageParams) -> slice:
    """Rows of a `height`-row panorama that templates and measurement strips keep: the top
    `params.template_rows` (all when 0; `ImageParams.template_rows`)."""
    n = params.template_rows
    return slice(0, height if n == 0 else min(n, height))


def reference_template(normalised: F32, params: ImageParams) -> F32:
    """(Ht, Wt) float32 template: frontal 180 deg of a normalised panorama x Gaussian weight,
    its top `template_rows`."""
    if normalised.ndim != 2:
        raise ValueError(f"normalised panorama must be 2-D, got shape {normalised.shape}")
    g = strip_geometry(normalised.shape[1], params)
    rows = template_rows(normalised.shape[0], params)
    out: F32 = normalised[rows, g.template_cols] * g.weight[None, :]
    return out


def measurement_strip(normalised: F32, params: ImageParams) -> F32:
    """(Ht, Wt + 2 s) float32 strip: frontal 180 deg +/- the search range (wraps), its top
    `template_rows`."""
    if normalised.ndim != 2:
        raise ValueError(f"normalised panorama must be 2-D, got shape {normalised.shape}")
    g = strip_geometry(normalised.shape[1], params)
    rows = template_rows(normalised.shape[0], params)
    out: F32 = np.ascontiguousarray(normalised[rows, g.strip_cols])
    return out


def strip_source_cols(width: int, params: ImageParams, offset: int = 0) -> NDArray[np.intp]:
    """Panorama columns (mod W) of the measurement strip plus half a patch either side.

    `offset` (px) turns the strip: W // 2 centres it on the rear (`core.parallax`).
    """
    g = strip_geometry(width, params)
    m = params.patch_px // 2
    first = (g.template_cols[0] - g.search_px) - m + offset
    out: NDArray[np.intp] = np.arange(first, first + g.fft_len + 2 * m) % width
    return out


def column_runs(columns: NDArray[np.intp]) -> tuple[slice, ...]:
    """`columns` (panorama column indices) as runs of consecutive columns, in order."""
    cols = np.asarray(columns, dtype=np.intp)
    if cols.ndim != 1 or cols.shape[0] == 0:
        raise ValueError(f"columns must be a non-empty 1-D array, got shape {cols.shape}")
    breaks = np.flatnonzero(np.diff(cols) != 1) + 1
    starts = [0, *breaks.tolist()]
    ends = [*breaks.tolist(), cols.shape[0]]
    return tuple(
        slice(int(cols[a]), int(cols[b - 1]) + 1) for a, b in zip(starts, ends, strict=True)
    )


def take_columns(image: F32, runs: tuple[slice, ...], rows: slice = slice(None)) -> F32:
    """Contiguous `image[rows][:, columns]` for the `column_runs` of `columns`: the same
    values as the fancy index, copied run by run (a slice copy is 3x cheaper)."""
    if len(runs) == 1:
        one: F32 = np.ascontiguousarray(image[rows, runs[0]])
        return one
    out: F32 = np.concatenate([image[rows, r] for r in runs], axis=1)
    return out


def normalised_strip(source: NDArray[np.uint8], params: ImageParams) -> F32:
    """(Ht, Wm) normalised measurement strip from its `strip_source_cols` pixels (H, Wm + 2m),
    its top `template_rows` (normalised over the full height first).

    Equals `measurement_strip(normalise_patches(panorama))` at a fraction of the cost.
    """
    m = params.patch_px // 2
    norm = normalise_patches(source, params, wrap=False)
    out: F32 = norm[template_rows(norm.shape[0], params), m : norm.shape[1] - m]
    return out


def preprocess(
    image: NDArray[np.uint8], params: ImageParams, unwarp_map: UnwarpMap | None = None
) -> F32:
    """Raw frame (needs `unwarp_map`) or (H, W) uint8 panorama -> normalised panorama.

    A 2-D image whose shape equals the map's panorama shape, or any 2-D image when no map
    is given, is taken as a panorama; anything else is a raw frame.
    """
    arr = check_image(image, "image")
    if unwarp_map is not None and arr.shape[:2] == unwarp_map.raw_shape:
        pano = unwarp(image, unwarp_map)
    elif arr.ndim == 2:
        pano = image
    else:
        raise ValueError(
            f"image of shape {arr.shape} is neither a panorama nor a raw frame "
            + ("(no unwarp map given)" if unwarp_map is None else
               f"of the unwarp map's shape {unwarp_map.raw_shape}")
        )
    return normalise_patches(pano, params)
