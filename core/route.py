"""A taught route: reference images, their place along the route and the teaching odometry.

The route keeps, per reference, the grey pixels of the frontal template region plus a
margin of half a patch on each side (enough to patch-normalise the template exactly as the
full panorama would be), not the Fourier coefficients: spectra are computed on demand for
the few references near the robot (`core.navigator` caches them), so memory per reference
is H x (W/2 + patch) bytes and the per-frame cost does not depend on route length.
Deviation from the paper, which stores every template's Fourier coefficients on disk.

Along-route distance 0 is the first reference. The teaching heading profile (heading vs
distance at every logged frame) feeds the Kalman prediction (Eq. 10).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.errors import InvalidRoute
from core.image import normalise_patches, strip_geometry
from core.params import ImageParams, NavParams
from core.selection import ReferenceSelection, TeachingLog

ROUTE_FORMAT_VERSION = 1


@dataclass(frozen=True, slots=True, eq=False)
class Route:
    """References of a taught route (see the module docstring).

    Attributes
    ----------
    strips : (N, H, Wt + 2 m) uint8 grey template regions of the references, where Wt is
        the template width and m = patch // 2 the normalisation margin.
    panorama_width : W of the panoramas the references were cut from (px = 360 deg).
    patch_px, template_fov_deg : the image parameters the strips were cut for.
    distances_m : (N,) along-route distance of each reference (m), non-decreasing, [0] = 0.
    poses : (N, 3) teaching odometry x_m, y_m, theta_rad at each reference.
    sharp_turn : (N,) bool, reference lies in a sharp turn.
    profile_distance_m, profile_theta_rad : (M,) teaching heading vs distance, every frame.
    """

    strips: NDArray[np.uint8]
    panorama_width: int
    patch_px: int
    template_fov_deg: float
    distances_m: NDArray[np.float64]
    poses: NDArray[np.float64]
    sharp_turn: NDArray[np.bool_]
    profile_distance_m: NDArray[np.float64]
    profile_theta_rad: NDArray[np.float64]

    def __post_init__(self) -> None:
        s = self.strips
        if not isinstance(s, np.ndarray) or s.dtype != np.uint8 or s.ndim != 3:
            raise InvalidRoute("route strips must be an (N, H, Ws) uint8 array")
        n = s.shape[0]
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
        g = strip_geometry(self.panorama_width, self._image_params())
        if s.shape[2] != g.template_cols.shape[0] + 2 * (self.patch_px // 2):
            raise InvalidRoute(
                f"strip width {s.shape[2]} does not match a {self.panorama_width}-px panorama"
            )

    def _image_params(self) -> ImageParams:
        return ImageParams(patch_px=self.patch_px, template_fov_deg=self.template_fov_deg)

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
        d = log.distances_m()
        theta = np.unwrap(log.poses[:, 2])
        return cls(
            strips=strips,
            panorama_width=int(log.panoramas.shape[2]),
            patch_px=params.image.patch_px,
            template_fov_deg=params.image.template_fov_deg,
            distances_m=selection.distances_m - selection.distances_m[0],
            poses=np.column_stack([log.poses[idx, :2], theta[idx]]).astype(np.float64),
            sharp_turn=selection.sharp_turn.astype(bool),
            profile_distance_m=(d - selection.distances_m[0]).astype(np.float64),
            profile_theta_rad=theta.astype(np.float64),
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
        return cls(
            strips=crop_strips(pano, params.image),
            panorama_width=int(pano.shape[2]),
            patch_px=params.image.patch_px,
            template_fov_deg=params.image.template_fov_deg,
            distances_m=d - d[0],
            poses=np.stack([x, y, th], axis=1),
            sharp_turn=sharp,
            profile_distance_m=d - d[0],
            profile_theta_rad=th.copy(),
        )

    # ---------------------------------------------------------------- serialisation
    def to_arrays(self) -> dict[str, NDArray[np.generic]]:
        """Plain arrays for storage (e.g. `numpy.savez_compressed`); see `from_arrays`."""
        return {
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

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[np.generic]]) -> Route:
        """Route from `to_arrays()` output (raises `InvalidRoute` on a bad mapping)."""
        try:
            version = int(np.asarray(arrays["format_version"]).ravel()[0])
            if version != ROUTE_FORMAT_VERSION:
                raise InvalidRoute(f"unsupported route format version {version}")
            geometry = np.asarray(arrays["geometry"]).ravel()
            return cls(
                strips=np.ascontiguousarray(arrays["strips"], dtype=np.uint8),
                panorama_width=int(geometry[0]),
                patch_px=int(geometry[1]),
                template_fov_deg=float(np.asarray(arrays["template_fov_deg"]).ravel()[0]),
                distances_m=np.asarray(arrays["distances_m"], dtype=np.float64),
                poses=np.asarray(arrays["poses"], dtype=np.float64),
                sharp_turn=np.asarray(arrays["sharp_turn"], dtype=bool),
                profile_distance_m=np.asarray(arrays["profile_distance_m"], dtype=np.float64),
                profile_theta_rad=np.asarray(arrays["profile_theta_rad"], dtype=np.float64),
            )
        except KeyError as error:
            raise InvalidRoute(f"route arrays lack {error}") from error

    # ------------------------------------------------------------------- properties
    @property
    def n_references(self) -> int:
        return int(self.strips.shape[0])

    @property
    def length_m(self) -> float:
        """Distance from the first to the last reference (m)."""
        return float(self.distances_m[-1])

    @property
    def panorama_height(self) -> int:
        return int(self.strips.shape[1])

    @property
    def nbytes(self) -> int:
        """Bytes held by the route's arrays (uncompressed)."""
        return int(sum(a.nbytes for a in self.to_arrays().values()))

    def heading_at(self, distance_m: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """Teaching odometry heading (rad) at along-route distance(s), interpolated."""
        return np.asarray(
            np.interp(distance_m, self.profile_distance_m, self.profile_theta_rad),
            dtype=np.float64,
        )

    def template(self, index: int, params: ImageParams) -> NDArray[np.float32]:
        """(H, Wt) float32 weighted, normalised template of reference `index`."""
        if params.patch_px != self.patch_px or params.template_fov_deg != self.template_fov_deg:
            raise ValueError(
                "image parameters differ from those the route was built with "
                f"(patch {self.patch_px}, template {self.template_fov_deg} deg)"
            )
        m = self.patch_px // 2
        norm = normalise_patches(self.strips[index], params, wrap=False)
        g = strip_geometry(self.panorama_width, params)
        out: NDArray[np.float32] = norm[:, m : norm.shape[1] - m] * g.weight[None, :]
        return out


def crop_strips(panoramas: NDArray[np.uint8], params: ImageParams) -> NDArray[np.uint8]:
    """(N, H, Wt + 2 m) template regions (+ normalisation margin) of (N, H, W) panoramas."""
    if panoramas.ndim != 3 or panoramas.dtype != np.uint8:
        raise ValueError(f"panoramas must be (N, H, W) uint8, got {panoramas.dtype}")
    w = panoramas.shape[2]
    g = strip_geometry(w, params)
    m = params.patch_px // 2
    cols = np.arange(g.template_cols[0] - m, g.template_cols[-1] + 1 + m) % w
    return np.ascontiguousarray(panoramas[:, :, cols])
