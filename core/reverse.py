"""A taught route followed in reverse: from where the robot is back towards its start,
driving forwards (the paper's future work, Section VII: "following a route in reverse ...
can be easily achieved").

A robot that stands where a reference was taken, facing the other way, sees that
reference's panorama rolled by half a turn (W / 2 columns). So the reverse route keeps the
same references (the same places, the same selection) with their templates taken 180 deg
around: its front template is the forward route's rear half, its rear template
(`core.parallax`) the forward route's front centre. Its geometry is the forward route's
read backwards: along-route distance s' = L - s, references and heading profile in reverse
order, every taught heading turned by pi. A left turn of the taught path is then a right
turn of the reverse route (d theta'/ds' = -d theta/ds), so the Kalman prediction (Eq. 10),
the turn feed-forward and the steering change sign by themselves; the navigator, both
methods and the services need no case of their own: a reverse run is a forward run of the
reverse route.

`reverse_strips` cuts the reverse templates from reference panoramas (the route database
keeps the teaching frames lossless, `server.store.reverse_references`); `reversed_route`
puts them on the reversed geometry. Pure.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from core.global_localisation import Direction
from core.parallax import rear_image_params, rear_offset
from core.params import ImageParams
from core.references import ArraySource, ReferenceSource
from core.route import Route, crop_strips

DIRECTIONS: tuple[Direction, ...] = ("forward", "reverse")


def reverse_offset(width: int) -> int:
    """Columns (px) that turn a panorama of `width` columns by half a turn: W // 2."""
    return width // 2


def reverse_strips(
    panoramas: NDArray[np.uint8], image: ImageParams, rear_fov_deg: float
) -> tuple[NDArray[np.uint8], NDArray[np.uint8] | None]:
    """Front and rear template regions of the reverse route from (N, H, W) panoramas taken
    facing along the route: (N, H, Wf) and (N, H, Wr) uint8 (None when `rear_fov_deg` is 0),
    in the panoramas' order, of the widths a forward route of the same parameters has."""
    width = panoramas.shape[2]
    turn = reverse_offset(width)
    front = crop_strips(panoramas, image, turn)
    if rear_fov_deg <= 0:
        return front, None
    rear_offset_px = (rear_offset(width) + turn) % width
    return front, crop_strips(panoramas, rear_image_params(image, rear_fov_deg), rear_offset_px)


def reverse_distance_m(route_length_m: float, distance_m: float) -> float:
    """Along-route distance (m) on the reverse route of `distance_m` on the forward one
    (and back: the map is its own inverse)."""
    return route_length_m - distance_m


def reversed_route(forward: Route, references: ReferenceSource) -> Route:
    """The reverse of `forward` (see the module docstring), its strips from `references`:
    reference i of the reverse route is reference N - 1 - i of `forward`, cut by
    `reverse_strips` (InvalidRoute when the shapes do not fit)."""
    length = forward.length_m
    poses = forward.poses[::-1].copy()
    poses[:, 2] += math.pi
    return Route(
        references=references,
        panorama_width=forward.panorama_width,
        patch_px=forward.patch_px,
        template_fov_deg=forward.template_fov_deg,
        distances_m=length - forward.distances_m[::-1],
        poses=poses,
        sharp_turn=forward.sharp_turn[::-1].copy(),
        profile_distance_m=length - forward.profile_distance_m[::-1],
        profile_theta_rad=forward.profile_theta_rad[::-1] + math.pi,
        rear_fov_deg=forward.rear_fov_deg if references.rear_shape is not None else 0.0,
    )


def reversed_from_panoramas(forward: Route, panoramas: NDArray[np.uint8]) -> Route:
    """The reverse of `forward` with its strips in memory, cut from the (N, H, W) reference
    panoramas `forward` was built from (forward order)."""
    if panoramas.ndim != 3 or panoramas.shape[0] != forward.n_references:
        raise ValueError(
            f"need one (H, W) panorama per reference ({forward.n_references}), got "
            f"{panoramas.shape}"
        )
    image = ImageParams(patch_px=forward.patch_px, template_fov_deg=forward.template_fov_deg)
    front, rear = reverse_strips(panoramas, image, forward.rear_fov_deg)
    source = ArraySource(
        np.ascontiguousarray(front[::-1]),
        None if rear is None else np.ascontiguousarray(rear[::-1]),
    )
    return reversed_route(forward, source)
