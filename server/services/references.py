"""Reference selection service: core selection on stored teaching frames -> stored reference set.

A reference set stores, per selected frame, the grey template strip the navigator needs
(`core.route.crop_strips`: the frontal `template_fov_deg` plus half a patch either side;
with `parallax.rear_fov_deg` > 0 the rear template region, `core.route.crop_rear_strips`,
follows on the right of the same image and the set's params record its width), encoded
with `codec` (default lossy WebP at quality 85: deviation from the paper, which stored raw
templates / Fourier coefficients at 36 MB/km; front and rear strips cost ~9.5 MB/km at the
paper's 35 cm spacing (12.5 MB/km at quality 90, over the 12 MB/km budget); the coding
error, 1.9 grey levels mean absolute (1.5 at 90), is below the camera noise).
The teaching frames themselves stay lossless, so selection can be re-run with other
parameters at any time.

`load_route` rebuilds a `core.route.Route` from a stored set exactly (live runs and replays
both navigate on the decoded strips, so their inputs are identical), its strips read from
the store by window (issue 19: memory flat with route length).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, replace
from typing import Any

import numpy as np

from core.adaptive_selection import SELECTION_MODES, AdaptiveParams, SelectionMode, select_adaptive
from core.global_localisation import Direction
from core.parallax import rear_image_params
from core.params import ImageParams, NavParams, SelectionParams
from core.references import ArraySource, ReferenceSource
from core.reverse import DIRECTIONS, reversed_route
from core.route import Route, crop_rear_strips, crop_strips, strip_width
from core.selection import ReferenceSelection, TeachingLog, select_references
from server.services.errors import InvalidRequest, NotFound
from server.services.models import ReferenceSummary
from server.store import RecordNotFound, ReferenceEntry, RouteStore
from server.store.db import ReferenceSetRecord
from server.store.references import StoreReferences
from server.store.reverse_references import ReverseReferences

DEFAULT_REFERENCE_CODEC = "webp:85"


def teaching_log(store: RouteStore, route_id: int) -> TeachingLog:
    """The stored teaching frames of a route as a core `TeachingLog`."""
    try:
        frames = store.teach_frames(route_id)
    except RecordNotFound as error:
        raise NotFound(str(error)) from error
    if len(frames) < 2 or frames.panoramas is None:
        raise InvalidRequest(f"route {route_id} has {len(frames)} frames; at least 2 needed")
    return TeachingLog(
        panoramas=frames.panoramas,
        poses=frames.poses,
        wheels=frames.wheels,
        stamps=frames.stamps_s,
    )


def selection_params(
    base: SelectionParams,
    max_separation_m: float | None = None,
    max_rotation_deg: float | None = None,
    sharp_turn_threshold: float | None = None,
) -> SelectionParams:
    """`base` with the given overrides (`sharp_turn_threshold` in deg of heading per m)."""
    update: dict[str, float] = {}
    for key, value in (
        ("max_separation_m", max_separation_m),
        ("max_rotation_deg", max_rotation_deg),
        ("sharp_turn_deg_per_m", sharp_turn_threshold),
    ):
        if value is not None:
            update[key] = float(value)
    try:
        return replace(base, **update)
    except ValueError as error:
        raise InvalidRequest(str(error)) from error


def select_and_store(
    store: RouteStore,
    route_id: int,
    params: NavParams,
    selection: SelectionParams | None = None,
    *,
    codec: str = DEFAULT_REFERENCE_CODEC,
    mode: SelectionMode = "fixed",
) -> ReferenceSummary:
    """Select references of a stored route and store them as a new reference set: every
    `max_separation_m` / `max_rotation_deg` (`mode` "fixed", the paper's) or where the view
    has changed (`mode` "adaptive", `core.adaptive_selection`, issue 18)."""
    if mode not in SELECTION_MODES:
        raise InvalidRequest(f"mode must be one of {', '.join(SELECTION_MODES)}, got {mode!r}")
    sel_params = selection if selection is not None else params.selection
    log = teaching_log(store, route_id)
    adaptive = AdaptiveParams()
    try:
        chosen: ReferenceSelection = (
            select_references(log, sel_params)
            if mode == "fixed"
            else select_adaptive(log, sel_params, adaptive, params)
        )
    except ValueError as error:  # includes core.errors.InvalidRoute
        raise InvalidRequest(f"reference selection failed: {error}") from error
    chosen_panoramas = log.panoramas[chosen.indices]
    strips = crop_strips(chosen_panoramas, params.image)
    rear, rear_fov = crop_rear_strips(chosen_panoramas, params)
    if rear is not None:  # one image per reference: front | rear
        strips = np.concatenate([strips, rear], axis=2)
    frames_seq = store.teach_frames(route_id, images=False).seq
    entries = [
        ReferenceEntry(int(frames_seq[i]), float(d), bool(s))
        for i, d, s in zip(chosen.indices, chosen.distances_m, chosen.sharp_turn, strict=True)
    ]
    length = float(chosen.distances_m[-1] - chosen.distances_m[0])
    meta: dict[str, Any] = {
        "mode": mode,
        "selection": asdict(sel_params),
        "patch_px": params.image.patch_px,
        "template_fov_deg": params.image.template_fov_deg,
        "rear_fov_deg": rear_fov,
        "panorama_width": int(log.panoramas.shape[2]),
        "panorama_height": int(log.panoramas.shape[1]),
        "codec": codec,
    }
    if mode == "adaptive":
        meta["adaptive"] = asdict(adaptive)
    record = store.add_reference_set(
        route_id, meta, entries, list(strips), length_m=length, codec=codec
    )
    return summary(record)


def count_turns(sharp: Sequence[bool]) -> int:
    """How many sharp turns the references' labels make: runs of consecutive sharp
    references (one 90 deg corner labels several references in a row)."""
    return sum(1 for i, flag in enumerate(sharp) if flag and (i == 0 or not sharp[i - 1]))


def summary(record: ReferenceSetRecord) -> ReferenceSummary:
    return ReferenceSummary(
        route_id=record.route_id,
        reference_set_id=record.id,
        count=record.count,
        bytes=record.bytes,
        bytes_per_km=record.bytes_per_km if record.length_m > 0 else math.inf,
        length_m=record.length_m,
        sharp_turns=count_turns([e.sharp_turn for e in record.entries]),
        sharp_references=sum(e.sharp_turn for e in record.entries),
        mode=record.params.get("mode", "fixed"),  # sets stored before modes: fixed
        params=record.params,
    )


def load_route(
    store: RouteStore, set_id: int, *, windowed: bool = True, direction: Direction = "forward"
) -> Route:
    """Rebuild the navigator's `Route` from a stored reference set.

    `windowed` (the console's way): the strips stay in the store and are read by window
    (`server.store.references.StoreReferences`: an LRU of blocks, read ahead on a thread),
    so memory does not grow with the route's length; otherwise every strip is loaded
    (`core.references.ArraySource`). Both give the same strips, hence the same navigation.
    `direction` "reverse" gives the route a reverse run follows (`core.reverse`), its strips
    cut from the set's teaching frames (`server.store.reverse_references`).
    """
    if direction not in DIRECTIONS:
        raise InvalidRequest(f"direction must be one of {', '.join(DIRECTIONS)}, got {direction!r}")
    try:
        record = store.reference_set(set_id, entries=False)
        seqs, ref_d, sharp = store.reference_table(set_id)
        frames = store.teach_frames(record.route_id, images=False)
    except RecordNotFound as error:
        raise NotFound(str(error)) from error
    meta = record.params
    n = seqs.shape[0]
    rows = np.searchsorted(frames.seq, seqs).clip(0, max(len(frames) - 1, 0))
    if len(frames) == 0 or np.any(frames.seq[rows] != seqs):
        raise NotFound(f"reference set {set_id} names teaching frames its route does not have")
    log = TeachingLog(
        panoramas=np.zeros((len(frames), 1, 1), dtype=np.uint8),
        poses=frames.poses,
        wheels=frames.wheels,
        stamps=frames.stamps_s,
    )
    d = log.distances_m()
    rear_fov = float(meta.get("rear_fov_deg", 0.0))  # sets stored before the rear: none
    width = int(meta["panorama_width"])
    image = ImageParams(
        patch_px=int(meta["patch_px"]), template_fov_deg=float(meta["template_fov_deg"])
    )
    front_width = strip_width(width, image.patch_px, image.template_fov_deg)
    rear_width = (
        strip_width(width, image.patch_px, rear_image_params(image, rear_fov).template_fov_deg)
        if rear_fov > 0
        else 0
    )
    block, ahead = (32, 2) if windowed else (max(n, 1), 0)  # not windowed: one read
    try:
        first = store.reference_images(set_id, 0, 1)  # the stored strips' shape
        source: StoreReferences
        if direction == "reverse":
            source = ReverseReferences(
                store, set_id, route_id=record.route_id, seqs=seqs, image=image,
                rear_fov_deg=rear_fov, height=int(first.shape[1]), front_width=front_width,
                rear_width=rear_width, block=block, ahead=ahead,
            )
        else:
            source = StoreReferences(
                store, set_id, n_references=n, height=int(first.shape[1]),
                front_width=front_width, rear_width=rear_width, block=block, ahead=ahead,
            )
        strips: ReferenceSource = source if windowed else _in_memory(source)
    except RecordNotFound as error:
        raise NotFound(str(error)) from error
    # the taught geometry; for a reverse run only its carrier (the strips have its shapes)
    forward = Route(
        references=strips,
        rear_fov_deg=rear_fov,
        panorama_width=width,
        patch_px=image.patch_px,
        template_fov_deg=image.template_fov_deg,
        distances_m=ref_d - ref_d[0],
        poses=frames.poses[rows].astype(np.float64),
        sharp_turn=sharp,
        profile_distance_m=(d - ref_d[0]).astype(np.float64),
        profile_theta_rad=frames.poses[:, 2].astype(np.float64),
    )
    return forward if direction == "forward" else reversed_route(forward, strips)


def _in_memory(source: StoreReferences) -> ArraySource:
    """Every strip of `source` in memory (one read; the source is closed)."""
    n = source.n_references
    try:
        return ArraySource(
            np.ascontiguousarray(source.front(0, n)),
            np.ascontiguousarray(source.rear(0, n)) if source.rear_shape is not None else None,
        )
    finally:
        source.close()
