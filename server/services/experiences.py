"""`ExperienceCatalog`: keep completed runs as experiences of their route; load them for runs.

Keeping run R of route X (`keep`): R must have followed X forward to its end (state
"completed") with its recorded steps still there, and not be kept already. Its localised
steps (along-route distance, theta_delta; steps with localisation lost are left out) pick one
frame per reference of the reference set R ran on (`core.experiences.pick_frames`: a place
no step came near refuses the whole run, 422, naming the places), and each pick is then
refined by image (`core.experience_placement`: of the frames localised within 15 cm of the
place, the one that matches the teaching reference best, and in a sharp turn its measured
shift as the heading offset; ~2.5 s for a 50 m route's 151 places); the frames' template
regions are cut as the set's were (`core.route.crop_strips`, with the rear strip on the right)
and stored with the set's codec in the experience's own rows, so the experience outlives
the run's recorded steps (`RouteStore.drop_run_samples`). It goes with its route or its
reference set.

A run uses the experiences aligned with its reference set (`load_experiences`, read by
window, `server.store.experience_references`); a reverse run uses none (the strips are of
the route's forward view).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from core.experience_placement import (
    FrameMatch,
    candidates,
    match_reference,
    measurement_spectra,
    refine_pick,
)
from core.experiences import Experience, ExperienceGap, FramePick, heading_offsets, pick_frames
from core.parallax import rear_image_params, rear_offset
from core.params import ImageParams, NavParams
from core.route import Route, crop_strips
from server.services.errors import Conflict, InvalidRequest, NotFound
from server.services.models import ExperienceInfo
from server.store import ExperienceEntry, ExperienceRecord, RecordNotFound, RouteStore
from server.store.experience_references import ExperienceReferences

#: Frames read, cut and encoded at a time when a run is kept (bounded memory).
_BATCH = 256


@contextlib.contextmanager
def _found() -> Iterator[None]:
    try:
        yield
    except RecordNotFound as error:
        raise NotFound(str(error)) from error


def info(record: ExperienceRecord) -> ExperienceInfo:
    return ExperienceInfo(
        id=record.id,
        route_id=record.route_id,
        run_id=record.run_id,
        reference_set_id=record.reference_set_id,
        count=record.count,
        bytes=record.bytes,
        created_unix_s=record.created_unix_s,
        condition=record.info.get("condition"),
    )


class ExperienceCatalog:
    """The experiences of the routes in the store (see the module docstring).

    Parameters
    ----------
    store : the route database.
    load_route : the navigator's route of a reference set (`RouteCatalog.load`).
    in_use : the experience ids the active run navigates with (deleting one is refused).
    require_idle : raises `Conflict` while teaching or repeating (`Activity.require_idle`):
        keeping a run takes seconds of one core (the placement by image), which a robot
        under way needs for its control loop.
    """

    def __init__(
        self,
        store: RouteStore,
        load_route: Callable[[int], Route],
        in_use: Callable[[], Sequence[int]],
        require_idle: Callable[[str], None] = lambda action: None,
    ) -> None:
        self.store = store
        self._load_route = load_route
        self._require_idle = require_idle
        self._keeping = threading.Lock()  # one keep at a time: "kept already" holds
        self._in_use = in_use

    def of_route(self, route_id: int) -> list[ExperienceInfo]:
        with _found():
            self.store.route(route_id)
        return [info(r) for r in self.store.experiences(route_id)]

    def get(self, route_id: int, experience_id: int) -> ExperienceInfo:
        return info(self._record(route_id, experience_id))

    def delete(self, route_id: int, experience_id: int) -> ExperienceInfo:
        """Drop an experience (`Conflict` while the active run uses it)."""
        record = self._record(route_id, experience_id)
        if experience_id in self._in_use():
            raise Conflict(
                f"experience {experience_id} is in use by the active run: stop it first"
            )
        with _found():
            self.store.delete_experience(experience_id)
        return info(record)

    def _record(self, route_id: int, experience_id: int) -> ExperienceRecord:
        with _found():
            self.store.route(route_id)
            record = self.store.experience(experience_id)
        if record.route_id != route_id:
            raise NotFound(f"route {route_id} has no experience {experience_id}")
        return record

    def keep(self, route_id: int, run_id: int) -> ExperienceInfo:
        """Keep completed run `run_id` of route `route_id` as an experience (see the module
        docstring): `NotFound` for an unknown route or run, `Conflict` while teaching or
        repeating, for a run of another route, not completed, in reverse, kept already,
        without its recorded steps or with frames of another size than the references,
        `InvalidRequest` when its frames do not cover every place of the route."""
        self._require_idle("keep a run as an experience")
        with self._keeping:
            return self._keep(route_id, run_id)

    def _keep(self, route_id: int, run_id: int) -> ExperienceInfo:
        store = self.store
        with _found():
            store.route(route_id)
            run = store.run(run_id)
        if run.route_id != route_id:
            raise Conflict(f"run {run_id} followed route {run.route_id}, not route {route_id}")
        if run.state != "completed":
            why = f" ({run.stop_reason})" if run.stop_reason else ""
            raise Conflict(
                f"run {run_id} did not complete: it is {run.state}{why}; only a run that "
                "reached the end of the route is kept"
            )
        if run.info.get("direction", "forward") != "forward":
            raise Conflict(f"run {run_id} followed the route in reverse: experiences are "
                           "kept from forward runs")
        set_id = run.reference_set_id
        if any(e.run_id == run_id for e in store.experiences(route_id, reference_set_id=set_id)):
            raise Conflict(f"run {run_id} is kept already as an experience of route {route_id}")
        if run.info.get("samples_dropped"):
            raise Conflict(f"run {run_id}'s recorded steps were dropped: nothing to keep")
        route = self._load_route(set_id)
        samples = [s for s in store.run_samples(run_id, images=False) if s.localisation_ok]
        theta = [s.diagnostics.get("theta_delta_rad") for s in samples]
        usable = [(s, t) for s, t in zip(samples, theta, strict=True) if t is not None]
        if len(usable) < 2:
            raise InvalidRequest(f"run {run_id} recorded no localised steps to keep")
        distances = np.array([s.distance_m for s, _t in usable])
        theta_delta = np.array([float(t) for _s, t in usable])
        try:
            pick = pick_frames(route, distances, theta_delta)
        except ExperienceGap as gap:
            raise InvalidRequest(
                f"run {run_id} covers too little of route {route_id}: {gap}"
            ) from gap
        meta = store.reference_set(set_id, entries=False).params
        image = ImageParams(
            patch_px=int(meta["patch_px"]), template_fov_deg=float(meta["template_fov_deg"])
        )
        width = int(meta["panorama_width"])
        recorded = NavParams.from_recorded(run.params) if run.params else NavParams()
        placing = replace(recorded, image=replace(
            recorded.image, patch_px=image.patch_px, template_fov_deg=image.template_fov_deg
        ))  # fmt: skip
        pick = self._placed_by_image(
            run_id, route, pick, distances, theta_delta, [s.seq for s, _t in usable], placing
        )
        seqs = [usable[int(i)][0].seq for i in pick.samples]
        entries = [
            ExperienceEntry(q, float(d), float(o))
            for q, d, o in zip(seqs, pick.distances_m, pick.offsets_rad, strict=True)
        ]
        rear_fov = float(meta.get("rear_fov_deg", 0.0))
        record = store.add_experience(
            route_id, set_id, run_id, entries,
            self._strips(run_id, seqs, image, rear_fov, (route.panorama_height, width)),
            codec=str(meta.get("codec", store.image_codec)),
            info={"condition": run.condition, "method": run.method,
                  "run_started_unix_s": run.started_unix_s},
        )  # fmt: skip
        return info(record)

    def _frames(
        self, run_id: int, seqs: list[int], shape: tuple[int, int]
    ) -> NDArray[np.uint8]:
        """(K, H, W) the panoramas of run samples `seqs`; `Conflict` unless they are of the
        references' `shape` (H, W), or when they were dropped meanwhile."""
        try:
            frames = self.store.run_sample_images(run_id, seqs)
        except RecordNotFound as e:  # dropped meanwhile
            raise Conflict(f"run {run_id}'s recorded steps are gone: {e}") from e
        if frames.shape[1:] != shape:
            raise Conflict(
                f"run {run_id}'s frames are {frames.shape[1]} x {frames.shape[2]} px, its "
                f"references' panoramas {shape[0]} x {shape[1]}"
            )
        return frames

    def _placed_by_image(
        self,
        run_id: int,
        route: Route,
        pick: FramePick,
        distances_m: NDArray[np.float64],
        theta_delta_rad: NDArray[np.float64],
        seqs: list[int],
        params: NavParams,
    ) -> FramePick:
        """`pick` refined by image (`core.experience_placement`): per reference the
        candidate frame that matches it best, the frames read and measured about `_BATCH`
        at a time (each once per batch)."""
        cands = candidates(route, distances_m)
        shape = (route.panorama_height, route.panorama_width)
        matches: list[FrameMatch] = []
        start = 0
        while start < len(cands):
            stop, total = start + 1, len(cands[start])
            while stop < len(cands) and total + len(cands[stop]) <= _BATCH:
                total += len(cands[stop])
                stop += 1
            wanted = np.unique(np.concatenate(cands[start:stop]))
            spectra = (
                measurement_spectra(
                    self._frames(run_id, [seqs[int(j)] for j in wanted], shape),
                    route.panorama_width, params.image,
                ) if wanted.size else np.empty((0,), np.complex64)
            )  # fmt: skip
            at = {int(j): k for k, j in enumerate(wanted)}
            for ref in range(start, stop):
                c = cands[ref]
                expected = heading_offsets(
                    route, distances_m[c], theta_delta_rad[c], np.full(c.shape, ref, np.intp)
                )
                matches.append(match_reference(
                    route, ref, [spectra[at[int(j)]] for j in c], expected, params
                ))  # fmt: skip
            start = stop
        return refine_pick(route, pick, distances_m, theta_delta_rad, cands, matches)

    def _strips(
        self,
        run_id: int,
        seqs: list[int],
        image: ImageParams,
        rear_fov_deg: float,
        shape: tuple[int, int],
    ) -> Iterator[NDArray[np.uint8]]:
        """The stored image of each experience reference: its frame's template region (and
        the rear one on its right), as `server.services.references` stores a set's."""
        for k in range(0, len(seqs), _BATCH):
            pano = self._frames(run_id, seqs[k : k + _BATCH], shape)
            strips = crop_strips(pano, image)
            if rear_fov_deg > 0:
                rear = crop_strips(
                    pano, rear_image_params(image, rear_fov_deg), rear_offset(shape[1])
                )
                strips = np.concatenate([strips, rear], axis=2)
            yield from strips


def load_experiences(
    store: RouteStore,
    route: Route,
    reference_set_id: int,
    ids: Sequence[int] | None = None,
    *,
    windowed: bool = True,
) -> tuple[tuple[Experience, ...], tuple[int, ...]]:
    """The experiences aligned with reference set `reference_set_id` (its `route`), in id
    order, and their ids: all of them, or exactly `ids` (`InvalidRequest` naming an id that
    is not one of them; a replay of a run whose experience was deleted cannot be made)."""
    with _found():
        route_id = store.reference_set(reference_set_id, entries=False).route_id
    records = {r.id: r for r in store.experiences(route_id, reference_set_id=reference_set_id)}
    if ids is None:
        chosen = sorted(records)
    else:
        chosen = [int(i) for i in ids]
        unknown = [i for i in chosen if i not in records]
        if unknown:
            raise InvalidRequest(
                f"experience(s) {unknown} are not experiences of route {route_id} on its "
                f"reference set {reference_set_id} (deleted, or kept for another set)"
            )
    height, front_width = route.references.front_shape
    rear = route.references.rear_shape
    out = []
    for exp_id in chosen:
        with _found():
            _seqs, _d, offsets = store.experience_table(exp_id)
        block, ahead = (32, 2) if windowed else (max(route.n_references, 1), 0)
        source = ExperienceReferences(
            store, exp_id, n_references=records[exp_id].count, height=height,
            front_width=front_width, rear_width=0 if rear is None else rear[1],
            block=block, ahead=ahead,
        )  # fmt: skip
        out.append(Experience(source, offsets, label=f"experience {exp_id}"))
    return tuple(out), tuple(chosen)


def close_experiences(experiences: Sequence[Experience]) -> None:
    """Stop the experiences' read-ahead threads (after the run that used them)."""
    for exp in experiences:
        close: Any = getattr(exp.references, "close", None)
        if callable(close):
            close()
