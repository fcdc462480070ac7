"""A taught route: reference images, their place along the route and the teaching odometry.

The route keeps, per reference, the grey pixels of the frontal template region plus a
margin of half a patch on each side (enough to patch-normalise the template exactly as the
full panorama would be), not the Fourier coefficients: spectra are computed on demand for
the few references near the robot (`core.navigator` caches them), so memory per reference
is H x (W/2 + patch) bytes and the per-frame cost does not depend on route length.
Deviation from the paper, which stores every template's Fourier coefficients on disk.
Beyond the paper: with `parallax.rear_fov_deg` > 0 each reference also keeps the rear
template region (`rear_strips`, for `core.parallax`).

The strips come from the route's `references`, a `core.references.ReferenceSource`: all in
memory (`ArraySource`, what `build`, `from_panoramas` and `from_arrays` make) or read by
window from the route database, so that a route's memory does not grow with its length
either (issue 19). Everything else (distances, poses, heading profile) is in memory.

Along-route distance 0 is the first reference. The teaching heading profile (heading vs
distance at every logged frame) feeds the Kalman prediction (Eq. 10).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.errors import InvalidRoute
from core.image import normalise_patches, strip_geometry, template_rows
from core.parallax import rear_image_params, rear_offset
from core.params import ImageParams, NavParams
from core.references import ArraySource, ReferenceSource
from core.selection import ReferenceSelection, TeachingLog

ROUTE_FORMAT_VERSION = 2
_READABLE_VERSIONS = (1, 2)  # 1: no rear strips


@dataclass(frozen=True, slots=True, eq=False)
class Route:
    """References of a taught route (see the module docstring).

    Attributes
    ----------
    references : the source of the strips: per reference an (H, Wt + 2 m) uint8 grey
        template region, where Wt is the template width and m = patch // 2 the
        normalisation margin, and with rear templates an (H, Wr + 2 m) rear region.
    panorama_width : W of the panoramas the references were cut from (px = 360 deg).
    patch_px, template_fov_deg : the image parameters the strips were cut for.
    distances_m : (N,) along-route distance of each reference (m), non-decreasing, [0] = 0.
    poses : (N, 3) teaching odometry x_m, y_m, theta_rad at each reference.
    sharp_turn : (N,) bool, reference lies in a sharp turn.
    profile_distance_m, profile_theta_rad : (M,) teaching heading vs distance, every frame.
    rear_fov_deg : the rear template width the rear strips were cut for (deg; 0 without).
    """

    references: ReferenceSource
    panorama_width: int
    patch_px: int
    template_fov_deg: float
    distances_m: NDArray[np.float64]
    poses: NDArray[np.float64]
    sharp_turn: NDArray[np.bool_]
    profile_distance_m: NDArray[np.float64]
    profile_theta_rad: NDArray[np.float64]
    rear_fov_deg: float = 0.0

    def __post_init__(self) -> None:
        src = self.references
        n = src.n_references
        height, front_width = src.front_shape
        if n < 2:
            raise InvalidRoute(f"a route needs at least 2 references, got {n}")
        for name, arr, shape in (
            ("distances_m", self.distances_m, (n,)),
            ("poses", self.poses, (n, 3)),
            ("sharp_turn", self.sharp_turn, (n,)),
        ):
            if not isinstance(arr, np.ndarray) or arr.shape != shape:
                raise InvalidRoute(f"route {name} must have shape {shape}")
        d = self.distances_m
        if not np.all(np.isfinite(d)) or np.any(np.diff(d) < 0):
            raise InvalidRoute("reference distances must be finite and non-decreasing")
        if not d[-1] > d[0]:
            raise InvalidRoute("a route must have a positive length")
        pd, pt = self.profile_distance_m, self.profile_theta_rad
        if pd.ndim != 1 or pd.shape != pt.shape or pd.shape[0] < 2:
            raise InvalidRoute("heading profile must be two equal (M >= 2,) arrays")
        if np.any(np.diff(pd) < 0) or not np.all(np.isfinite(pt)):
            raise InvalidRoute("heading profile distances must be non-decreasing, finite")
        if front_width != strip_width(self.panorama_width, self.patch_px, self.template_fov_deg):
            raise InvalidRoute(
                f"strip width {front_width} does not match a {self.panorama_width}-px panorama"
            )
        rear = src.rear_shape
        if rear is not None:
            if not 0 < self.rear_fov_deg <= 180:
                raise InvalidRoute(f"rear_fov_deg must be in (0, 180], got {self.rear_fov_deg}")
            width = strip_width(self.panorama_width, self.patch_px, self.rear_fov_deg)
            if rear != (height, width):
                raise InvalidRoute(f"rear strips must have shape {(n, height, width)}")

    # ----------------------------------------------------------------- construction
    @classmethod
    def build(cls, log: TeachingLog, selection: ReferenceSelection, params: NavParams) -> Route:
        """Route from a teaching log and a reference selection of it."""
        idx = selection.indices
        if idx.shape[0] < 2:
            raise InvalidRoute(f"a route needs at least 2 references, got {idx.shape[0]}")
        if idx.min() < 0 or idx.max() >= log.n_frames:
            raise InvalidRoute("selection indices are outside the teaching log")
        strips = crop_strips(log.panoramas[idx], params.image)
        rear, rear_fov = crop_rear_strips(log.panoramas[idx], params)
        d = log.distances_m()
        theta = np.unwrap(log.poses[:, 2])
        return cls(
            references=ArraySource(strips, rear),
            panorama_width=int(log.panoramas.shape[2]),
            patch_px=params.image.patch_px,
            template_fov_deg=params.image.template_fov_deg,
            distances_m=selection.distances_m - selection.distances_m[0],
            poses=np.column_stack([log.poses[idx, :2], theta[idx]]).astype(np.float64),
            sharp_turn=selection.sharp_turn.astype(bool),
            profile_distance_m=(d - selection.distances_m[0]).astype(np.float64),
            profile_theta_rad=theta.astype(np.float64),
            rear_fov_deg=rear_fov,
        )

    @classmethod
    def from_panoramas(
        cls,
        panoramas: NDArray[np.uint8],
        distances_m: NDArray[np.float64],
        params: NavParams,
        *,
        theta_rad: NDArray[np.float64] | None = None,
        sharp_turn: NDArray[np.bool_] | None = None,
    ) -> Route:
        """Route straight from reference panoramas (N, H, W) and their distances (N,).

        Poses are laid along a straight line unless `theta_rad` (N,) gives the headings;
        the heading profile is the references' own headings.
        """
        pano = np.asarray(panoramas)
        if pano.ndim != 3 or pano.dtype != np.uint8:
            raise ValueError(f"panoramas must be (N, H, W) uint8, got {pano.dtype} {pano.shape}")
        n = pano.shape[0]
        d = np.asarray(distances_m, dtype=np.float64)
        th = np.zeros(n) if theta_rad is None else np.unwrap(np.asarray(theta_rad, np.float64))
        if d.shape != (n,) or th.shape != (n,):
            raise ValueError("distances_m and theta_rad must have one value per panorama")
        steps = np.diff(d, prepend=d[:1])
        x = np.cumsum(steps * np.cos(th))
        y = np.cumsum(steps * np.sin(th))
        sharp = np.zeros(n, bool) if sharp_turn is None else np.asarray(sharp_turn, bool)
        rear, rear_fov = crop_rear_strips(pano, params)
        return cls(
            references=ArraySource(crop_strips(pano, params.image), rear),
            panorama_width=int(pano.shape[2]),
            patch_px=params.image.patch_px,
            template_fov_deg=params.image.template_fov_deg,
            distances_m=d - d[0],
            poses=np.stack([x, y, th], axis=1),
            sharp_turn=sharp,
            profile_distance_m=d - d[0],
            profile_theta_rad=th.copy(),
            rear_fov_deg=rear_fov,
        )

    # ---------------------------------------------------------------- serialisation
    def to_arrays(self) -> dict[str, NDArray[np.generic]]:
        """Plain arrays for storage (e.g. `numpy.savez_compressed`); see `from_arrays`.

        Holds every strip: reads the whole route from a windowed source."""
        out: dict[str, NDArray[np.generic]] = {
            "format_version": np.asarray([ROUTE_FORMAT_VERSION], dtype=np.int64),
            "strips": self.strips,
            "geometry": np.asarray([self.panorama_width, self.patch_px], dtype=np.int64),
            "template_fov_deg": np.asarray([self.template_fov_deg], dtype=np.float64),
            "distances_m": self.distances_m,
            "poses": self.poses,
            "sharp_turn": self.sharp_turn,
            "profile_distance_m": self.profile_distance_m,
            "profile_theta_rad": self.profile_theta_rad,
        }
        rear = self.rear_strips
        if rear is not None:
            out["rear_strips"] = rear
            out["rear_fov_deg"] = np.asarray([self.rear_fov_deg], dtype=np.float64)
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[np.generic]]) -> Route:
        """Route from `to_arrays()` output (raises `InvalidRoute` on a bad mapping)."""
        try:
            version = int(np.asarray(arrays["format_version"]).ravel()[0])
            if version not in _READABLE_VERSIONS:
                raise InvalidRoute(f"unsupported route format version {version}")
            geometry = np.asarray(arrays["geometry"]).ravel()
            rear = arrays.get("rear_strips")
            return cls(
                references=ArraySource(
                    np.ascontiguousarray(arrays["strips"], dtype=np.uint8),
                    None if rear is None else np.ascontiguousarray(rear, np.uint8),
                ),
                panorama_width=int(geometry[0]),
                patch_px=int(geometry[1]),
                template_fov_deg=float(np.asarray(arrays["template_fov_deg"]).ravel()[0]),
                distances_m=np.asarray(arrays["distances_m"], dtype=np.float64),
                poses=np.asarray(arrays["poses"], dtype=np.float64),
                sharp_turn=np.asarray(arrays["sharp_turn"], dtype=bool),
                profile_distance_m=np.asarray(arrays["profile_distance_m"], dtype=np.float64),
                profile_theta_rad=np.asarray(arrays["profile_theta_rad"], dtype=np.float64),
                rear_fov_deg=(
                    0.0 if rear is None else float(np.asarray(arrays["rear_fov_deg"]).ravel()[0])
                ),
            )
        except KeyError as error:
            raise InvalidRoute(f"route arrays lack {error}") from error

    # ------------------------------------------------------------------- properties
    @property
    def n_references(self) -> int:
        return self.references.n_references

    @property
    def length_m(self) -> float:
        """Distance from the first to the last reference (m)."""
        return float(self.distances_m[-1])

    @property
    def panorama_height(self) -> int:
        return self.references.front_shape[0]

    @property
    def has_rear(self) -> bool:
        """The references have rear strips (`core.parallax`)."""
        return self.references.rear_shape is not None

    @property
    def strips(self) -> NDArray[np.uint8]:
        """(N, H, Wt + 2 m) every front strip: reads the whole route from a windowed source
        (for small routes, tests and export; the navigator reads by window)."""
        return self.references.front(0, self.n_references)

    @property
    def rear_strips(self) -> NDArray[np.uint8] | None:
        """(N, H, Wr + 2 m) every rear strip, or None (reads the whole route, as `strips`)."""
        return self.references.rear(0, self.n_references) if self.has_rear else None

    @property
    def nbytes(self) -> int:
        """Bytes of the route's arrays (uncompressed, as `to_arrays` would hold them)."""
        n = self.n_references
        shapes = [self.references.front_shape, self.references.rear_shape]
        strips = sum(n * s[0] * s[1] for s in shapes if s is not None)
        meta = (
            self.distances_m, self.poses, self.sharp_turn, self.profile_distance_m,
            self.profile_theta_rad,
        )
        header = 8 * (5 if self.has_rear else 4)  # version, geometry (2), fov(s)
        return int(strips + sum(a.nbytes for a in meta) + header)

    def heading_at(self, distance_m: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """Teaching odometry heading (rad) at along-route distance(s), interpolated."""
        return np.asarray(
            np.interp(distance_m, self.profile_distance_m, self.profile_theta_rad),
            dtype=np.float64,
        )

    def turn_rate_at(self, distance_m: float, half_window_m: float = 0.25) -> float:
        """Heading change per metre of the taught route around `distance_m` (rad/m)."""
        a, b = self.heading_at(
            np.array([distance_m - half_window_m, distance_m + half_window_m])
        )
        return float(b - a) / (2.0 * half_window_m)

    def template(self, index: int, params: ImageParams) -> NDArray[np.float32]:
        """(Ht, Wt) float32 weighted, normalised template of reference `index`."""
        self._check_params(params)
        return self._weighted(self.references.front(index, index + 1)[0], params)

    def templates_at(
        self, indices: NDArray[np.intp], params: ImageParams
    ) -> Iterator[NDArray[np.float32]]:
        """`template` of each of the increasing `indices` in turn, the strips read in one
        pass (a scan over part of the route: `core.references.ReferenceSource.front_at`)."""
        self._check_params(params)
        for strip in self.references.front_at(indices):
            yield self._weighted(strip, params)

    def _check_params(self, params: ImageParams) -> None:
        if params.patch_px != self.patch_px or params.template_fov_deg != self.template_fov_deg:
            raise ValueError(
                "image parameters differ from those the route was built with "
                f"(patch {self.patch_px}, template {self.template_fov_deg} deg)"
            )

    def rear_image_params(self, params: ImageParams) -> ImageParams:
        """The frontal image parameters `params` with the route's rear template width."""
        if not self.has_rear:
            raise ValueError("the route has no rear strips")
        if params.patch_px != self.patch_px:
            raise ValueError(f"patch {params.patch_px} px differs from the route's {self.patch_px}")
        return rear_image_params(params, self.rear_fov_deg)

    def rear_template(self, index: int, params: ImageParams) -> NDArray[np.float32]:
        """(H, Wr) float32 weighted, normalised rear template of reference `index`.

        `params` are the frontal image parameters; the width is the route's `rear_fov_deg`.
        """
        rear = self.rear_image_params(params)
        return self._weighted(self.references.rear(index, index + 1)[0], rear)

    def _weighted(self, strip: NDArray[np.uint8], params: ImageParams) -> NDArray[np.float32]:
        return weighted_template(strip, params, self.panorama_width)


def weighted_template(
    strip: NDArray[np.uint8], params: ImageParams, panorama_width: int
) -> NDArray[np.float32]:
    """(Ht, Wt) float32 weighted, normalised template from a stored template region
    (`crop_strips`) of a panorama `panorama_width` columns wide: its top `template_rows`,
    normalised over the full height first."""
    m = params.patch_px // 2
    norm = normalise_patches(strip, params, wrap=False)
    g = strip_geometry(panorama_width, params)
    rows = template_rows(norm.shape[0], params)
    out: NDArray[np.float32] = norm[rows, m : norm.shape[1] - m] * g.weight[None, :]
    return out


def strip_width(panorama_width: int, patch_px: int, fov_deg: float) -> int:
    """Columns of a stored template region: the template's plus half a patch either side."""
    g = strip_geometry(panorama_width, ImageParams(patch_px=patch_px, template_fov_deg=fov_deg))
    return int(g.template_cols.shape[0]) + 2 * (patch_px // 2)


def crop_strips(
    panoramas: NDArray[np.uint8], params: ImageParams, offset: int = 0
) -> NDArray[np.uint8]:
    """(N, H, Wt + 2 m) template regions (+ normalisation margin) of (N, H, W) panoramas.

    `offset` (px) turns the region: W // 2 cuts the rear template (`core.parallax`).
    """
    if panoramas.ndim != 3 or panoramas.dtype != np.uint8:
        raise ValueError(f"panoramas must be (N, H, W) uint8, got {panoramas.dtype}")
    w = panoramas.shape[2]
    g = strip_geometry(w, params)
    m = params.patch_px // 2
    cols = (np.arange(g.template_cols[0] - m, g.template_cols[-1] + 1 + m) + offset) % w
    return np.ascontiguousarray(panoramas[:, :, cols])


def crop_rear_strips(
    panoramas: NDArray[np.uint8], params: NavParams
) -> tuple[NDArray[np.uint8] | None, float]:
    """Rear template regions of (N, H, W) panoramas and their width (deg), or (None, 0.0)
    when `params.parallax.rear_fov_deg` is 0."""
    if params.parallax.rear_fov_deg <= 0:
        return None, 0.0
    rear = rear_image_params(params.image, params.parallax.rear_fov_deg)
    strips = crop_strips(panoramas, rear, rear_offset(panoramas.shape[2]))
    return strips, rear.template_fov_deg
