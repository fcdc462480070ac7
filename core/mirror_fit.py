"""Find the mirror in raw catadioptric frames: its centre and the usable annulus.

Per frame: grey, blurred; from a centre guess (Hough candidates, then the previous
estimate) the image is sampled on `n_angles` rays (polar grid, 1 px radial steps). On
each ray the strongest local maxima of the radial derivative ``|dI/dr|`` (after a light
smoothing along the angle, which favours circular edges) are edge candidates. A RANSAC
circle fit over the candidates scores a circle by its *support*: the number of rays with
a candidate within `inlier_tol_px`. The outer edge (the mirror's rim, or the end of its
image) is the best-supported large circle; the inner edge (the camera's own reflection or
the mirror's hole) the best-supported small circle about the same centre. Inliers (one per
ray) are refitted by geometric least squares (Gauss-Newton on ``|p - c| - r``), and the
rays are re-sampled from the new centre twice.

Over several frames ("edges" cue) each frame is fitted alone; a frame whose centre or
radii differ from the median by more than `agree_tol_px` is reported as disagreeing and
left out; the result is a least-squares refit of the pooled inliers of the agreeing frames.
A real mirror's rim is often only a faint line (the MiniOmni frames of
`../shared/data/real-omni/`); given >= 3 frames in which the scene changes, the "motion"
cue fits the same way the per-pixel standard deviation over the frames (`motion_image`),
where the mirror is what changes and the housing and the camera's reflection do not.
The usable outer radius is the rim's, limited to the largest circle inside the frame.

Angles follow `core.camera`: a point at angle a and radius rho from the centre (cx, cy)
is the raw pixel (cx + rho cos a, cy - rho sin a). All lengths are pixels.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


class MirrorFitError(ValueError):
    """The frames do not allow a mirror fit (the message says why, for the operator)."""


class MirrorNotFound(MirrorFitError):
    """No circular mirror edge in a frame."""


class MirrorCropped(MirrorFitError):
    """The mirror's rim lies too far outside the frame to fit it."""


CROPPED_SUPPORT = 0.8  # a rim cut by the frame is reported as such only when it is clear


@dataclass(frozen=True, slots=True)
class FitParams:
    """Tunables of `fit_mirror`.

    Attributes
    ----------
    n_angles : rays sampled around the centre guess.
    blur_sigma_px : Gaussian blur before the derivatives (px).
    candidates_per_ray : strongest derivative maxima kept per ray.
    min_edge_dn : a candidate's ``|dI/dr|`` must reach this (grey levels per px).
    inlier_tol_px : a candidate within this distance of a circle supports it (px).
    ransac_iterations : circle hypotheses per RANSAC search.
    min_support : fraction of the rays that see a circle (inside the frame) which must
        support it; below it the frame has no mirror.
    min_visible : fraction of the rim that must lie inside the frame; below it the mirror
        is cropped.
    min_inner_px : smallest inner radius searched (px).
    agree_tol_px : frames whose centre or radii differ from the median by more disagree (px).
    refinements : re-sampling passes from the refined centre.
    seed : RANSAC random seed (fits are deterministic).
    """

    n_angles: int = 360
    blur_sigma_px: float = 1.2
    candidates_per_ray: int = 4
    min_edge_dn: float = 1.0
    inlier_tol_px: float = 1.5
    ransac_iterations: int = 600
    min_support: float = 0.5
    min_visible: float = 0.6
    min_inner_px: float = 8.0
    agree_tol_px: float = 2.0
    refinements: int = 2
    seed: int = 0


@dataclass(frozen=True, slots=True)
class Circle:
    """A fitted circle: centre (cx, cy), radius r, RMS residual and support (px, fraction)."""

    cx: float
    cy: float
    r: float
    residual_px: float
    support: float
    points: F64 = field(repr=False, compare=False)  # (N, 2) inlier x, y


@dataclass(frozen=True, slots=True)
class FrameFit:
    """One frame's fit: the rim (outer) and the hole or camera reflection (inner)."""

    outer: Circle
    inner: Circle
    visible: float  # fraction of the outer circle inside the frame

    @property
    def center_px(self) -> tuple[float, float]:
        return self.outer.cx, self.outer.cy

    @property
    def radius_px(self) -> tuple[float, float]:
        """(inner, outer) radii (px); the inner edge is fitted about the outer's centre."""
        return self.inner.r, self.outer.r


@dataclass(frozen=True, slots=True)
class MirrorFit:
    """The combined fit over frames.

    Attributes
    ----------
    center_px : (x, y) mirror centre (px).
    radius_px : (inner, outer) usable radii (px); the outer one is limited to the frame.
    rim_radius_px : the fitted outer edge (px), before the frame limit.
    residual_px : RMS distance of the pooled edge inliers from the fitted circles (px).
    frames_used : indices of the frames that agree and went into the result.
    disagreeing : indices of the frames whose own fit disagrees (left out).
    frames : each frame's own fit (None where it failed); the motion image's with the
        motion cue.
    cue : "edges" or "motion" (see `fit_mirror`).
    warnings : sentences for the operator (rim cut by the frame, off-centre reflection).
    """

    center_px: tuple[float, float]
    radius_px: tuple[float, float]
    rim_radius_px: float
    residual_px: float
    frames_used: tuple[int, ...]
    disagreeing: tuple[int, ...]
    frames: tuple[FrameFit | None, ...]
    cue: str = "edges"
    warnings: tuple[str, ...] = ()


# ---------------------------------------------------------------------- circle maths
def circle_through(p: F64) -> F64:
    """Circumcircles of point triples: (M, 3, 2) -> (M, 3) cx, cy, r (NaN if collinear)."""
    ax, ay = p[:, 0, 0], p[:, 0, 1]
    bx, by = p[:, 1, 0], p[:, 1, 1]
    qx, qy = p[:, 2, 0], p[:, 2, 1]
    d = 2.0 * (ax * (by - qy) + bx * (qy - ay) + qx * (ay - by))
    a2, b2, q2 = ax * ax + ay * ay, bx * bx + by * by, qx * qx + qy * qy
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (a2 * (by - qy) + b2 * (qy - ay) + q2 * (ay - by)) / d
        uy = (a2 * (qx - bx) + b2 * (ax - qx) + q2 * (bx - ax)) / d
    r = np.hypot(ax - ux, ay - uy)
    out = np.stack([ux, uy, r], axis=1)
    out[np.abs(d) < 1e-9] = np.nan
    return out


def fit_circle(points: F64, *, iterations: int = 10) -> tuple[float, float, float]:
    """Geometric least-squares circle through (N >= 3, 2) points: (cx, cy, r) in px.

    Algebraic (Kasa) start, then Gauss-Newton on the residuals ``|p - c| - r``.
    """
    if len(points) < 3:
        raise ValueError("a circle fit needs at least 3 points")
    x, y = points[:, 0], points[:, 1]
    a = np.stack([x, y, np.ones_like(x)], axis=1)
    sol, *_ = np.linalg.lstsq(a, x * x + y * y, rcond=None)
    cx, cy = sol[0] / 2.0, sol[1] / 2.0
    r = math.sqrt(max(sol[2] + cx * cx + cy * cy, 1e-12))
    for _ in range(iterations):
        dx, dy = x - cx, y - cy
        dist = np.maximum(np.hypot(dx, dy), 1e-9)
        res = dist - r
        jac = np.stack([-dx / dist, -dy / dist, -np.ones_like(dx)], axis=1)
        step, *_ = np.linalg.lstsq(jac, -res, rcond=None)
        cx, cy, r = cx + step[0], cy + step[1], r + step[2]
        if float(np.max(np.abs(step))) < 1e-4:
            break
    return float(cx), float(cy), float(abs(r))


def _radius_about(points: F64, cx: float, cy: float) -> float:
    return float(np.mean(np.hypot(points[:, 0] - cx, points[:, 1] - cy)))


def visible_fraction(cx: float, cy: float, r: float, shape: tuple[int, int], n: int = 720) -> float:
    """Fraction of the circle (cx, cy, r) that lies inside a frame of `shape` (H, W)."""
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    x, y = cx + r * np.cos(a), cy - r * np.sin(a)
    h, w = shape
    return float(np.mean((x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)))


def _visible_many(circles: F64, shape: tuple[int, int], n: int = 90) -> F64:
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    x = circles[:, 0:1] + circles[:, 2:3] * np.cos(a)[None, :]
    y = circles[:, 1:2] - circles[:, 2:3] * np.sin(a)[None, :]
    h, w = shape
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    return np.asarray(inside.mean(axis=1), np.float64)


# ---------------------------------------------------------------------- edge candidates
@dataclass(frozen=True, slots=True)
class _Candidates:
    xy: F64  # (P, 2) candidate points
    ray: NDArray[np.intp]  # (P,) ray index of each candidate, sorted
    r: F64  # (P,) radius from the sampling centre
    cos: F64  # (n,) ray directions
    sin: F64


def _grey(image: NDArray[np.generic]) -> NDArray[np.float32]:
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        img = cv2.cvtColor(np.ascontiguousarray(img), code)
    if img.ndim != 2:
        raise MirrorFitError(f"expected a grey or colour image, got shape {img.shape}")
    if img.dtype == np.uint16:
        return (img.astype(np.float32) / 257.0).astype(np.float32)
    return img.astype(np.float32)


def _edge_candidates(
    blurred: NDArray[np.float32], cx: float, cy: float, p: FitParams
) -> _Candidates:
    h, w = blurred.shape
    r_max = math.hypot(max(cx, w - cx), max(cy, h - cy))
    radii = np.arange(2.0, r_max, 1.0)
    a = np.arange(p.n_angles) * (2 * math.pi / p.n_angles)
    ca, sa = np.cos(a), np.sin(a)
    mx = (cx + radii[None, :] * ca[:, None]).astype(np.float32)
    my = (cy - radii[None, :] * sa[:, None]).astype(np.float32)
    polar = cv2.remap(blurred, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    inside = (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)
    # smooth along the angle (wraps): circular edges add up, others blur out
    polar = (np.roll(polar, 1, axis=0) + polar + np.roll(polar, -1, axis=0)) / 3.0
    d = np.zeros_like(polar)
    d[:, 1:-1] = 0.5 * (polar[:, 2:] - polar[:, :-2])
    mag = np.abs(d)
    ok = inside.copy()
    ok[:, 1:] &= inside[:, :-1]
    ok[:, :-1] &= inside[:, 1:]
    mag[~ok] = 0.0
    peak = np.zeros_like(ok)
    peak[:, 1:-1] = (mag[:, 1:-1] >= mag[:, :-2]) & (mag[:, 1:-1] > mag[:, 2:])
    peak &= mag >= p.min_edge_dn
    score = np.where(peak, mag, -1.0)
    k = min(p.candidates_per_ray, score.shape[1])
    top = np.argpartition(-score, k - 1, axis=1)[:, :k]
    rows = np.repeat(np.arange(p.n_angles), k)
    cols = top.ravel()
    keep = score[rows, cols] > 0
    rows, cols = rows[keep], cols[keep]
    # sub-pixel: parabola through the three magnitudes
    nxt = np.minimum(cols + 1, mag.shape[1] - 1)
    m0, m1, m2 = mag[rows, cols - 1], mag[rows, cols], mag[rows, nxt]
    den = m0 - 2 * m1 + m2
    off = np.where(np.abs(den) > 1e-9, 0.5 * (m0 - m2) / np.where(den == 0, 1, den), 0.0)
    rr = radii[cols] + np.clip(off, -0.5, 0.5)
    order = np.argsort(rows, kind="stable")
    rows, rr = rows[order], rr[order]
    xy = np.stack([cx + rr * ca[rows], cy - rr * sa[rows]], axis=1)
    return _Candidates(xy=xy, ray=rows.astype(np.intp), r=rr, cos=ca, sin=sa)


def _support(
    circles: F64, cand: _Candidates, mask: NDArray[np.bool_], tol: float
) -> NDArray[np.intp]:
    """(M,) number of distinct rays with a candidate (within `mask`) near each circle."""
    xy, ray = cand.xy[mask], cand.ray[mask]
    if len(xy) == 0:
        return np.zeros(len(circles), np.intp)
    dist = np.abs(
        np.hypot(xy[None, :, 0] - circles[:, 0:1], xy[None, :, 1] - circles[:, 1:2])
        - circles[:, 2:3]
    )
    near = dist <= tol
    starts = np.flatnonzero(np.r_[True, ray[1:] != ray[:-1]])
    per_ray = np.add.reduceat(near, starts, axis=1) > 0
    return np.asarray(per_ray.sum(axis=1), np.intp)


def _ransac(
    cand: _Candidates,
    mask: NDArray[np.bool_],
    rng: np.random.Generator,
    p: FitParams,
    shape: tuple[int, int],
    *,
    r_range: tuple[float, float],
    center_near: tuple[float, float, float] | None = None,
    prefer: Literal["support", "outer"] = "support",
) -> tuple[F64, int] | None:
    """The best circle hypothesis (cx, cy, r) among the `mask` candidates, and its support."""
    idx = np.flatnonzero(mask)
    if len(idx) < 3:
        return None
    m = p.ransac_iterations
    pick = rng.integers(0, len(idx), size=(m, 3))
    circles = circle_through(cand.xy[idx[pick]])
    good = np.isfinite(circles).all(axis=1)
    good &= (circles[:, 2] >= r_range[0]) & (circles[:, 2] <= r_range[1])
    h, w = shape
    good &= (circles[:, 0] >= 0) & (circles[:, 0] <= w - 1)
    good &= (circles[:, 1] >= 0) & (circles[:, 1] <= h - 1)
    if center_near is not None:
        x0, y0, tol = center_near
        good &= np.hypot(circles[:, 0] - x0, circles[:, 1] - y0) <= tol
    circles = circles[good]
    if len(circles) == 0:
        return None
    sup = _support(circles, cand, mask, p.inlier_tol_px).astype(np.float64)
    # a circle partly outside the frame can only be supported where it is inside
    vis = _visible_many(circles, shape)
    frac = sup / np.maximum(vis * p.n_angles, 1.0)
    ok = (frac >= p.min_support) & (vis >= 0.5 * p.min_visible)
    if not ok.any():
        best = int(np.argmax(sup))
        return circles[best], -int(sup[best])  # negative: not enough support
    if prefer == "outer":
        # the rim: the largest circle with nearly the best support
        strong = ok & (sup >= 0.8 * sup[ok].max())
        best = int(np.flatnonzero(strong)[np.argmax(circles[strong, 2])])
    else:
        best = int(np.flatnonzero(ok)[np.argmax(sup[ok])])
    return circles[best], int(sup[best])


def _refine(
    circle: F64, cand: _Candidates, mask: NDArray[np.bool_], p: FitParams, support: int
) -> Circle:
    """Least-squares refit on the inliers (the nearest candidate per ray), twice."""
    cx, cy, r = (float(v) for v in circle)
    pts = cand.xy[:0]
    for tol in (2.0 * p.inlier_tol_px, p.inlier_tol_px):
        dist = np.abs(np.hypot(cand.xy[:, 0] - cx, cand.xy[:, 1] - cy) - r)
        dist = np.where(mask, dist, np.inf)
        best = np.full(p.n_angles, np.inf)
        np.minimum.at(best, cand.ray, dist)
        sel = (dist <= tol) & (dist == best[cand.ray])
        if sel.sum() < 3:
            break
        pts = cand.xy[sel]
        cx, cy, r = fit_circle(pts)
    res = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy) - r if len(pts) else np.array([np.nan])
    return Circle(
        cx=cx,
        cy=cy,
        r=r,
        residual_px=float(np.sqrt(np.mean(res**2))),
        support=support / p.n_angles,
        points=pts,
    )


# ---------------------------------------------------------------------- per frame
def _seeds(grey: NDArray[np.float32]) -> list[tuple[float, float]]:
    """Centre guesses: the frame centre and the strongest Hough circle centres (found on a
    4x smaller copy: guesses only need to be within a few tens of pixels)."""
    h, w = grey.shape
    seeds = [((w - 1) / 2.0, (h - 1) / 2.0)]
    k = 4 if min(h, w) >= 256 else 1
    small = cv2.resize(np.clip(grey, 0, 255).astype(np.uint8), (w // k, h // k),
                       interpolation=cv2.INTER_AREA)
    sh, sw = small.shape
    found = cv2.HoughCircles(
        cv2.GaussianBlur(small, (0, 0), 1.0),
        cv2.HOUGH_GRADIENT,
        dp=1,
        minDist=max(2, min(sh, sw) // 20),
        param1=60,
        param2=20,
        minRadius=int(0.2 * min(sh, sw)),
        maxRadius=int(0.75 * max(sh, sw)),
    )
    if found is not None:
        seeds += [(float(c[0]) * k + (k - 1) / 2, float(c[1]) * k + (k - 1) / 2)
                  for c in found[0, :3]]
    return seeds


def _fit_outer(blurred: NDArray[np.float32], grey: NDArray[np.float32], p: FitParams) -> Circle:
    h, w = blurred.shape
    rng = np.random.default_rng(p.seed)
    size = min(h, w)
    best: Circle | None = None
    best_support = -1
    for seed in _seeds(grey):
        cand = _edge_candidates(blurred, seed[0], seed[1], p)
        mask = cand.r >= 0.15 * size
        found = _ransac(
            cand, mask, rng, p, (h, w), r_range=(0.15 * size, float(max(h, w))), prefer="outer"
        )
        if found is None:
            continue
        circle, support = found
        if support > best_support:
            best_support = support
            best = _refine(circle, cand, mask, p, max(support, 0))
    if best is None or best_support < 0:
        raise MirrorNotFound(
            "no mirror found: no circular edge is seen by at least "
            f"{100 * p.min_support:.0f}% of the rays around it"
        )
    outer = best
    for _ in range(p.refinements):
        cand = _edge_candidates(blurred, outer.cx, outer.cy, p)
        mask = np.abs(cand.r - outer.r) <= 4.0 * p.inlier_tol_px + 2.0
        circle = np.array([[outer.cx, outer.cy, outer.r]])
        support = int(_support(circle, cand, mask, p.inlier_tol_px)[0])
        outer = _refine(circle[0], cand, mask, p, support)
    visible = visible_fraction(outer.cx, outer.cy, outer.r, (h, w))
    if visible < p.min_visible and outer.support < CROPPED_SUPPORT * visible:
        raise MirrorNotFound(
            "no mirror found: the best circular edge lies mostly outside the frame and is "
            f"seen by only {100 * outer.support / visible:.0f}% of the rays inside it"
        )
    if visible < p.min_visible:
        raise MirrorCropped(
            f"the mirror is cropped: only {100 * visible:.0f}% of its rim (centre "
            f"({outer.cx:.0f}, {outer.cy:.0f}), radius {outer.r:.0f} px) lies inside the "
            f"{w} x {h} image; at least {100 * p.min_visible:.0f}% is needed"
        )
    if outer.support < p.min_support * visible:
        raise MirrorNotFound(
            f"no mirror found: the best circular edge is seen by only {100 * outer.support:.0f}% "
            "of the rays"
        )
    return outer


def _fit_inner(blurred: NDArray[np.float32], outer: Circle, p: FitParams) -> Circle:
    """The best-supported circle about the rim's centre, well inside it (1-D Hough in r)."""
    cand = _edge_candidates(blurred, outer.cx, outer.cy, p)
    r_hi = 0.7 * outer.r
    mask = (cand.r >= p.min_inner_px) & (cand.r <= r_hi)
    nb = math.ceil(r_hi) + 2
    hit = np.zeros((p.n_angles, nb), bool)
    ray, r = cand.ray[mask], cand.r[mask]
    span = math.floor(p.inlier_tol_px)
    for off in range(-span, span + 1):
        hit[ray, np.clip(np.rint(r).astype(np.intp) + off, 0, nb - 1)] = True
    support = hit.sum(axis=0)
    support[: int(p.min_inner_px)] = 0
    r0 = float(np.argmax(support))
    n = int(support[int(r0)])
    if n < p.min_support * p.n_angles:
        raise MirrorNotFound(
            f"found the mirror's rim (radius {outer.r:.0f} px) but no inner edge (the camera's "
            "reflection or the mirror's hole) about its centre: the best circle is seen by "
            f"only {100 * n / p.n_angles:.0f}% of the rays"
        )
    near = mask & (np.abs(cand.r - r0) <= p.inlier_tol_px + 0.5)
    dist = np.where(near, np.abs(cand.r - r0), np.inf)
    best = np.full(p.n_angles, np.inf)
    np.minimum.at(best, cand.ray, dist)
    sel = near & (dist == best[cand.ray])
    pts = cand.xy[sel]
    radius = _radius_about(pts, outer.cx, outer.cy)
    res = np.hypot(pts[:, 0] - outer.cx, pts[:, 1] - outer.cy) - radius
    return Circle(
        cx=outer.cx,
        cy=outer.cy,
        r=radius,
        residual_px=float(np.sqrt(np.mean(res**2))),
        support=n / p.n_angles,
        points=pts,
    )


def _fit_inner_static(motion: NDArray[np.float32], outer: Circle, p: FitParams) -> Circle:
    """Inner edge of a motion image: where the still middle (the camera's reflection)
    ends. Per ray the first radius whose motion reaches half the annulus' median; the
    radius is the 75th percentile over rays, so the usable annulus clears most of it."""
    h, w = motion.shape
    radii = np.arange(p.min_inner_px, 0.7 * outer.r, 0.5)
    a = np.arange(p.n_angles) * (2 * math.pi / p.n_angles)
    mx = (outer.cx + radii[None, :] * np.cos(a)[:, None]).astype(np.float32)
    my = (outer.cy - radii[None, :] * np.sin(a)[:, None]).astype(np.float32)
    polar = cv2.remap(motion, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    inside = (mx >= 0) & (mx <= w - 1) & (my >= 0) & (my <= h - 1)
    ring = polar[:, radii >= 0.4 * outer.r]
    level = 0.5 * float(np.median(ring)) if ring.size else 0.0
    moving = (polar >= level) & inside
    rays = np.flatnonzero(moving.any(axis=1) & (level > 0))
    if len(rays) < p.min_support * p.n_angles:
        raise MirrorNotFound("no mirror found: the middle of the mirror does not change either")
    first = radii[np.argmax(moving[rays], axis=1)]
    radius = float(np.percentile(first, 75.0))
    pts = np.stack([outer.cx + first * np.cos(a[rays]), outer.cy - first * np.sin(a[rays])], 1)
    return Circle(
        cx=outer.cx,
        cy=outer.cy,
        r=radius,
        residual_px=float(np.sqrt(np.mean((first - radius) ** 2))),
        support=len(rays) / p.n_angles,
        points=pts,
    )


def fit_frame(
    image: NDArray[np.generic],
    params: FitParams | None = None,
    *,
    inner: Literal["edge", "still"] = "edge",
) -> FrameFit:
    """Fit the mirror in one raw frame (grey or BGR) from its edges.

    `inner` ``"edge"`` takes the best-supported circle about the rim's centre as the inner
    edge; ``"still"`` (for a `motion_image`) the end of the still middle.

    Raises
    ------
    MirrorNotFound
        No circular edge has enough support.
    MirrorCropped
        The best rim lies mostly outside the frame.
    """
    p = params if params is not None else FitParams()
    grey = _grey(image)
    h, w = grey.shape
    if h < 32 or w < 32:
        raise MirrorFitError(f"the image is too small ({w} x {h} px) to fit a mirror")
    blurred = np.asarray(cv2.GaussianBlur(grey, (0, 0), p.blur_sigma_px), np.float32)
    outer = _fit_outer(blurred, grey, p)
    if inner not in ("edge", "still"):
        raise ValueError(f"inner must be 'edge' or 'still', got {inner!r}")
    find_inner = _fit_inner_static if inner == "still" else _fit_inner
    hole = find_inner(blurred, outer, p)
    visible = visible_fraction(outer.cx, outer.cy, outer.r, (h, w))
    return FrameFit(outer=outer, inner=hole, visible=visible)


def motion_image(images: Sequence[NDArray[np.generic]]) -> NDArray[np.uint8]:
    """Per-pixel standard deviation over frames, scaled to 0..255 (grey uint8).

    The mirror shows what moves; the housing around it and the camera's own reflection
    do not, so over frames from a moving robot (or a changing scene) the mirror stands out.
    """
    stack = np.stack([_grey(im) for im in images]).astype(np.float32)
    std = stack.std(axis=0)
    top = float(np.percentile(std, 99.0))
    scale = 255.0 / top if top > 0 else 0.0
    return np.asarray(np.clip(std * scale, 0, 255), np.uint8)


MOTION_BLUR_PX = 3.0  # the motion image is a textured disc: only its outline matters
Cue = Literal["auto", "edges", "motion"]
CUES: tuple[str, ...] = ("auto", "edges", "motion")


def fit_mirror(
    images: Sequence[NDArray[np.generic]],
    params: FitParams | None = None,
    *,
    cue: Cue = "auto",
) -> MirrorFit:
    """Fit the mirror over one or more raw frames of one camera (all the same size).

    Parameters
    ----------
    images : (H, W) grey or (H, W, 3) BGR frames.
    params : tunables.
    cue : ``"edges"`` fits each frame alone from its edges (a clean rim and hole, as on
        the simulator), then combines the agreeing frames; ``"motion"`` fits the
        `motion_image` of >= 3 frames (the mirror is what changes between them);
        ``"auto"`` uses edges, and motion when at least 3 frames are given and fewer than
        half of them give an edge fit that agrees with the others.

    Raises
    ------
    MirrorFitError
        No frames, frames of different sizes, or no mirror (the subclasses
        `MirrorNotFound`, `MirrorCropped` say which); the message names the frame.
    """
    p = params if params is not None else FitParams()
    if cue not in CUES:
        raise ValueError(f"cue must be one of {', '.join(CUES)}, got {cue!r}")
    if len(images) == 0:
        raise MirrorFitError("no frames to fit")
    shapes = [tuple(np.asarray(im).shape[:2]) for im in images]
    if len(set(shapes)) > 1:
        odd = next(i for i, s in enumerate(shapes) if s != shapes[0])
        raise MirrorFitError(
            f"the frames differ in size: frame 0 is {shapes[0][1]} x {shapes[0][0]} px, "
            f"frame {odd} is {shapes[odd][1]} x {shapes[odd][0]} px"
        )
    shape = (int(shapes[0][0]), int(shapes[0][1]))
    n = len(images)
    if cue == "motion":
        return _fit_motion(images, shape, p)
    fits: list[FrameFit | None] = []
    for image in images:
        try:
            fits.append(fit_frame(image, p))
        except MirrorFitError as error:
            if cue == "edges" or n < 3:
                prefix = f"frame {len(fits)}: " if n > 1 else ""
                raise type(error)(f"{prefix}{error}") from error
            fits.append(None)
    ok = [i for i, f in enumerate(fits) if f is not None]
    agree: list[int] = []
    if ok:
        table = np.array([[*fits[i].center_px, *fits[i].radius_px] for i in ok])  # type: ignore[union-attr]
        med = np.median(table, axis=0)
        dev = np.max(np.abs(table - med), axis=1)
        agree = [i for i, d in zip(ok, dev, strict=True) if d <= p.agree_tol_px]
    if cue == "auto" and n >= 3 and 2 * len(agree) < n:
        return _fit_motion(images, shape, p)
    if not agree:
        found = "; ".join(
            f"frame {i}: centre ({f.center_px[0]:.1f}, {f.center_px[1]:.1f}), radii "
            f"{f.radius_px[0]:.1f} .. {f.radius_px[1]:.1f} px"
            for i, f in enumerate(fits)
            if f is not None
        )
        raise MirrorFitError(
            f"the frames' fits disagree (by more than {p.agree_tol_px:g} px): {found}; "
            "are they all from one camera?"
        )
    outer_pts = np.concatenate([fits[i].outer.points for i in agree])  # type: ignore[union-attr]
    inner_pts = np.concatenate([fits[i].inner.points for i in agree])  # type: ignore[union-attr]
    return _combine(
        outer_pts,
        inner_pts,
        shape,
        frames_used=tuple(agree),
        disagreeing=tuple(i for i in range(n) if i not in agree),
        frames=tuple(fits),
        cue="edges",
    )


def _fit_motion(
    images: Sequence[NDArray[np.generic]], shape: tuple[int, int], p: FitParams
) -> MirrorFit:
    if len(images) < 3:
        raise MirrorFitError(f"the motion cue needs at least 3 frames, got {len(images)}")
    motion = motion_image(images)
    if int(motion.max()) == 0:
        raise MirrorNotFound("no mirror found: nothing changes between the frames")
    try:
        fit = fit_frame(motion, replace(p, blur_sigma_px=MOTION_BLUR_PX), inner="still")
    except MirrorFitError as error:
        raise type(error)(f"over {len(images)} frames (motion cue): {error}") from error
    return _combine(
        fit.outer.points,
        fit.inner.points,
        shape,
        inner_r=fit.inner.r,
        frames_used=tuple(range(len(images))),
        disagreeing=(),
        frames=(fit,),
        cue="motion",
    )


def _combine(
    outer_pts: F64,
    inner_pts: F64,
    shape: tuple[int, int],
    *,
    frames_used: tuple[int, ...],
    disagreeing: tuple[int, ...],
    frames: tuple[FrameFit | None, ...],
    cue: str,
    inner_r: float | None = None,
) -> MirrorFit:
    h, w = shape
    cx, cy, rim = fit_circle(outer_pts)
    r_in = _radius_about(inner_pts, cx, cy) if inner_r is None else inner_r
    res = np.hypot(outer_pts[:, 0] - cx, outer_pts[:, 1] - cy) - rim
    warnings: list[str] = []
    limit = min(cx, cy, w - 1 - cx, h - 1 - cy)
    r_out = rim
    if rim > limit:
        r_out = math.floor(limit * 10) / 10
        warnings.append(
            f"the mirror's rim (radius {rim:.1f} px) is cut by the frame; the outer radius is "
            f"limited to {r_out:.1f} px so the panorama has no black gaps"
        )
    if r_out <= r_in + 2.0:
        raise MirrorFitError(
            f"no usable annulus: the inner radius ({r_in:.1f} px) is not inside the outer "
            f"({r_out:.1f} px)"
        )
    return MirrorFit(
        center_px=(cx, cy),
        radius_px=(r_in, r_out),
        rim_radius_px=rim,
        residual_px=float(np.sqrt(np.mean(res**2))),
        frames_used=frames_used,
        disagreeing=disagreeing,
        frames=frames,
        cue=cue,
        warnings=tuple(warnings),
    )
