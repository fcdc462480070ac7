"""A recorded run or a taught route as an MCAP file for Foxglove (written with foxglove-sdk).

Well-known Foxglove schemas (protobuf) wherever one fits, JSON-schema messages for the rest;
every message's log time and header stamp is the recording's time as Unix time (the run's
or route's start, `started_unix_s` / `created_unix_s`, plus the runtime-clock time since).
Frames follow REP-103/105: ``odom`` → ``base_link`` from the robot's odometry; the taught
route in ``route`` (the teaching odometry) or, on the simulator, ``world`` (ground truth).

Run (`export_run`), topic → schema:

| topic | schema | per |
|---|---|---|
| `/retrace/panorama` | foxglove.CompressedImage (png) | step |
| `/retrace/reference_a`, `/retrace/reference_b` | foxglove.CompressedImage (png) | step |
| `/tf` | foxglove.FrameTransform: odom→base_link; world|route→odom at the start | step |
| `/retrace/odometry` | foxglove.PoseInFrame (odom) | step |
| `/retrace/estimate` | foxglove.PoseInFrame (world|route): the taught pose at the estimate | step |
| `/retrace/taught_path` | foxglove.PosesInFrame (world|route) | once |
| `/retrace/trail` | foxglove.PosesInFrame (odom): the run so far, thinned | every `TRAIL_EVERY` |
| `/retrace/command` | retrace.Command (JSON) | step |
| `/retrace/diagnostics` | retrace.Diagnostics (JSON): peaks, θδ, gates, parallax, lateral | step |
| `/retrace/icc` | retrace.Icc (JSON): ICC curves per compared reference | step |
| `/retrace/belief` | retrace.Belief (JSON): the Markov belief over its window | step |
| `/retrace/stop` | retrace.Stop (JSON) and `/retrace/log` foxglove.Log | once, at the end |
| `/sim/truth` | foxglove.PoseInFrame (world) | step, simulator only |

The ICC curves and the belief are not stored with a run (only their peaks are); they are
recomputed by replaying the recorded steps through the navigator with the recorded
parameters (`server.services.replay`'s exact reproduction); the file's ``retrace`` metadata
says whether the replay reproduced every recorded estimate (``replay_identical``).

Route (`export_route`): `/retrace/route/panorama` (CompressedImage per teaching frame),
`/tf` and `/retrace/route/odometry` (teaching odometry), `/retrace/route/path`
(PosesInFrame, once), `/retrace/route/references` (PosesInFrame of the newest reference set,
once), `/retrace/route/reference` (CompressedImage of each reference strip at its frame's
time) with `/retrace/route/reference_info` (retrace.Reference JSON), `/sim/truth` where the
frames have ground truth.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any, BinaryIO

import foxglove
import numpy as np
from foxglove import channels as fc
from foxglove import messages as fm
from numpy.typing import NDArray

from server.services.errors import InvalidRequest, NotFound
from server.services.exchange.trajectory import RunTrajectory, run_trajectory
from server.services.replay import recorded_navigator, recorded_start
from server.store import RecordNotFound, RouteStore, RunRecord, RunSample
from server.store.images import encode_image

#: The MCAP profile written in the header (Foxglove's default for its SDK).
PROFILE = ""
#: The trail (`/retrace/trail`) is re-sent every this many steps (and at the last step).
TRAIL_EVERY = 10
#: ... with at most this many poses (evenly thinned, the newest kept), so a long run's file
#: grows linearly with its length, not with its square.
TRAIL_MAX_POSES = 1000

_NUMBER = {"type": ["number", "null"]}
_NUMBERS = {"type": "array", "items": _NUMBER}

SCHEMAS: dict[str, dict[str, Any]] = {
    "retrace.Command": {
        "type": "object",
        "title": "retrace.Command",
        "description": "The navigator's command and what was sent after the speed schedule",
        "properties": {
            "cmd_v_mps": _NUMBER,
            "cmd_omega_radps": _NUMBER,
            "sent_v_mps": _NUMBER,
            "sent_omega_radps": _NUMBER,
            "speed_limit_mps": _NUMBER,
        },
    },
    "retrace.Diagnostics": {
        "type": "object",
        "title": "retrace.Diagnostics",
        "description": "One navigator step: localisation, orientation filter, peaks, parallax",
        "properties": {
            "seq": {"type": "integer"},
            "distance_m": _NUMBER,
            "progress": _NUMBER,
            "localisation_ok": {"type": "boolean"},
            "at_end": {"type": "boolean"},
            "theta_delta_rad": _NUMBER,
            "theta_var_rad2": _NUMBER,
            "best_score": _NUMBER,
            "peak_scores": _NUMBERS,
            "ref_indices": {"type": "array", "items": {"type": "integer"}},
            "parallax_rad": _NUMBER,
            "lateral_cm": _NUMBER,
        },
        "additionalProperties": True,
    },
    "retrace.Icc": {
        "type": "object",
        "title": "retrace.Icc",
        "description": "ICC score (1 = identical) per lag, for each compared reference",
        "properties": {
            "lags_deg": _NUMBERS,
            "ref_indices": {"type": "array", "items": {"type": "integer"}},
            "curves": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {"ref_index": {"type": "integer"}, "scores": _NUMBERS},
                },
            },
            "peak_scores": _NUMBERS,
            "peak_shifts_deg": _NUMBERS,
        },
    },
    "retrace.Belief": {
        "type": "object",
        "title": "retrace.Belief",
        "description": "The Markov filter's belief over the states of its window",
        "properties": {
            "distances_m": _NUMBERS,
            "probability": _NUMBERS,
            "distance_m": _NUMBER,
            "concentration": _NUMBER,
        },
    },
    "retrace.Stop": {
        "type": "object",
        "title": "retrace.Stop",
        "description": "How the run ended",
        "properties": {
            "state": {"type": "string"},
            "code": {"type": ["string", "null"]},
            "reason": {"type": ["string", "null"]},
            "distance_m": _NUMBER,
            "progress": _NUMBER,
        },
    },
    "retrace.Reference": {
        "type": "object",
        "title": "retrace.Reference",
        "description": "One selected reference of the route",
        "properties": {
            "index": {"type": "integer"},
            "frame_seq": {"type": "integer"},
            "distance_m": _NUMBER,
            "sharp_turn": {"type": "boolean"},
        },
    },
}


def json_safe(value: Any) -> Any:
    """`value` with numpy types as Python ones and non-finite floats as None (JSON has no
    NaN)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [json_safe(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


class _UnixClock:
    """Runtime-clock seconds → Unix nanoseconds: `unix0_s` is the Unix time of `clock0_s`."""

    def __init__(self, unix0_s: float, clock0_s: float) -> None:
        self.unix0_s, self.clock0_s = unix0_s, clock0_s

    def ns(self, t_s: float) -> int:
        return round((self.unix0_s + (t_s - self.clock0_s)) * 1e9)


def _stamp(ns: int) -> fm.Timestamp:
    return fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _pose(x: float, y: float, theta: float) -> fm.Pose:
    """A planar pose (z = 0, yaw `theta` about +z) as a Foxglove `Pose`."""
    return fm.Pose(
        position=fm.Vector3(x=float(x), y=float(y), z=0.0),
        orientation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0)),
    )


def _transform(ns: int, parent: str, child: str, x: float, y: float, theta: float) -> Any:
    """`child`'s planar pose in `parent` as a Foxglove `FrameTransform`."""
    return fm.FrameTransform(
        timestamp=_stamp(ns),
        parent_frame_id=parent,
        child_frame_id=child,
        translation=fm.Vector3(x=float(x), y=float(y), z=0.0),
        rotation=fm.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0)),
    )


def _relative(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float]:
    """The planar transform T = A · B⁻¹ (the frame of B's parent, seen in A's parent, when
    A and B are the same body's poses in two frames)."""
    ax, ay, at = a
    bx, by, bt = b
    t = at - bt
    c, s = math.cos(t), math.sin(t)
    return ax - (c * bx - s * by), ay - (s * bx + c * by), t


def _png(image: NDArray[np.uint8], ns: int, frame_id: str) -> Any:
    return fm.CompressedImage(
        timestamp=_stamp(ns), frame_id=frame_id, data=encode_image(image, "png"), format="png"
    )


class _Writer:
    """An MCAP writer with its own foxglove `Context` (concurrent exports never share
    channels) and lazily created channels."""

    def __init__(self, out: BinaryIO) -> None:
        self.context = foxglove.Context()
        self.mcap = foxglove.open_mcap(out, context=self.context)
        self._channels: dict[str, Any] = {}
        self.counts: dict[str, int] = {}  # messages written per topic

    def channel(self, topic: str, kind: Any) -> Any:
        ch = self._channels.get(topic)
        if ch is None:
            if isinstance(kind, str):  # a JSON schema name
                ch = foxglove.Channel(
                    topic,
                    schema=foxglove.Schema(
                        name=kind,
                        encoding="jsonschema",
                        data=json.dumps(SCHEMAS[kind]).encode(),
                    ),
                    message_encoding="json",
                    context=self.context,
                )
            else:
                ch = kind(topic, context=self.context)
            self._channels[topic] = ch
        return ch

    def log(self, topic: str, kind: Any, message: Any, ns: int) -> None:
        if isinstance(kind, str):
            message = json.dumps(json_safe(message)).encode()
        self.channel(topic, kind).log(message, log_time=ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def close(self) -> None:
        self.mcap.close()
        registry = getattr(foxglove.channel, "_channels_by_id", None)
        for ch in self._channels.values():
            ch.close()
            if isinstance(registry, dict):  # the SDK keeps JSON channels in a global dict
                registry.pop(ch.id(), None)


@contextmanager
def _writer(out: BinaryIO) -> Iterator[_Writer]:
    w = _Writer(out)
    try:
        yield w
    finally:
        w.close()


def _thinned(poses: list[Any], limit: int = TRAIL_MAX_POSES) -> list[Any]:
    """At most `limit` of `poses`, evenly spaced, the last one always kept."""
    if len(poses) <= limit:
        return list(poses)
    step = len(poses) / (limit - 1)
    return [poses[int(i * step)] for i in range(limit - 1)] + [poses[-1]]


def _replayed(
    store: RouteStore, rec: RunRecord, samples: Sequence[RunSample]
) -> tuple[list[Any], bool]:
    """The navigator's diagnostics of each recorded step, replayed as run `rec` ran (its
    direction, experiences and parameters: `recorded_navigator`), and whether the replay
    reproduced every recorded route distance."""
    from core.types import OdometryIncrement

    nav = recorded_navigator(store, rec)
    state = recorded_start(nav, rec.info)
    out: list[Any] = []
    identical = True
    for s in samples:
        state, step = nav.step(
            state, s.panorama, OdometryIncrement(s.odo_left_m, s.odo_right_m, s.odo_dtheta_rad)
        )
        identical &= float(step.diagnostics.distance_m) == s.distance_m
        out.append(step.diagnostics)
    return out, identical


def export_run(store: RouteStore, run_id: int, out: BinaryIO) -> dict[str, int]:
    """Write recorded run `run_id` to `out` as MCAP (see the module docstring).

    `out` must be writable and seekable. Returns the number of messages per topic.
    `NotFound` for an unknown run, `InvalidRequest` for one without recorded steps.
    """
    traj: RunTrajectory = run_trajectory(store, run_id)
    rec = traj.run
    try:
        samples = store.run_samples(run_id)
        n_refs = store.reference_set(rec.reference_set_id, entries=False).count
    except RecordNotFound as error:
        raise NotFound(str(error)) from error
    # a running run records on: export the steps the trajectory was built from
    samples = samples[: len(traj)]
    if not samples:
        raise InvalidRequest(f"run {run_id} recorded no steps: nothing to export")
    clock0 = float(rec.info.get("started_clock_s", samples[0].t_s))
    clock = _UnixClock(rec.started_unix_s, clock0)
    diags, identical = _replayed(store, rec, samples)
    frame = traj.frame
    ref_png: dict[int, bytes] = {}

    def ref_image(k: int, ns: int) -> Any:
        if k not in ref_png:
            # read by index: never the whole route's references at once
            strip = store.reference_images(rec.reference_set_id, k, k + 1)[0]
            ref_png[k] = encode_image(strip, "png")
        return fm.CompressedImage(
            timestamp=_stamp(ns), frame_id=f"reference_{k}", data=ref_png[k], format="png"
        )

    with _writer(out) as w:

        log = w.log

        w.mcap.write_metadata(
            "retrace",
            {
                "kind": "run",
                "run_id": str(rec.id),
                "route_id": str(rec.route_id),
                "method": rec.method,
                "state": rec.state,
                "stop_code": rec.stop_code or "",
                "frame": frame,
                "replay_identical": str(identical).lower(),
                "clock0_s": repr(clock0),
                "unix0_s": repr(rec.started_unix_s),
            },
        )
        ns0 = clock.ns(samples[0].t_s)
        log(
            "/retrace/taught_path",
            fc.PosesInFrameChannel,
            fm.PosesInFrame(
                timestamp=_stamp(ns0),
                frame_id=frame,
                poses=[_pose(x, y, 0.0) for x, y in traj.taught_xy],
            ),
            ns0,
        )
        first = samples[0]
        px, py, pt = _relative(traj.estimate[0], (first.x_m, first.y_m, first.theta_rad))
        log("/tf", fc.FrameTransformChannel, _transform(ns0, frame, "odom", px, py, pt), ns0)
        trail: list[Any] = []
        for k, s in enumerate(samples):
            ns = clock.ns(s.t_s)
            d = s.diagnostics
            log(
                "/retrace/panorama",
                fc.CompressedImageChannel,
                _png(s.panorama, ns, "base_link"),
                ns,
            )
            for topic, key in (
                ("/retrace/reference_a", "ref_a"),
                ("/retrace/reference_b", "ref_b"),
            ):
                idx = d.get(key)
                if isinstance(idx, int) and 0 <= idx < n_refs:
                    log(topic, fc.CompressedImageChannel, ref_image(idx, ns), ns)
            odo = (s.x_m, s.y_m, s.theta_rad)
            log("/tf", fc.FrameTransformChannel, _transform(ns, "odom", "base_link", *odo), ns)
            log(
                "/retrace/odometry",
                fc.PoseInFrameChannel,
                fm.PoseInFrame(timestamp=_stamp(ns), frame_id="odom", pose=_pose(*odo)),
                ns,
            )
            log(
                "/retrace/estimate",
                fc.PoseInFrameChannel,
                fm.PoseInFrame(timestamp=_stamp(ns), frame_id=frame, pose=_pose(*traj.estimate[k])),
                ns,
            )
            trail.append(_pose(*odo))
            if k % TRAIL_EVERY == 0 or k == len(samples) - 1:
                log(
                    "/retrace/trail",
                    fc.PosesInFrameChannel,
                    fm.PosesInFrame(timestamp=_stamp(ns), frame_id="odom", poses=_thinned(trail)),
                    ns,
                )
            log(
                "/retrace/command",
                "retrace.Command",
                {
                    "cmd_v_mps": s.cmd_v_mps,
                    "cmd_omega_radps": s.cmd_omega_radps,
                    "sent_v_mps": s.sent_v_mps,
                    "sent_omega_radps": s.sent_omega_radps,
                    "speed_limit_mps": d.get("speed_limit_mps"),
                },
                ns,
            )
            lateral = traj.lateral_m[k]
            log(
                "/retrace/diagnostics",
                "retrace.Diagnostics",
                {
                    **d,
                    "seq": s.seq,
                    "distance_m": s.distance_m,
                    "progress": s.progress,
                    "localisation_ok": s.localisation_ok,
                    "at_end": s.at_end,
                    "lateral_cm": lateral * 100.0 if math.isfinite(lateral) else None,
                },
                ns,
            )
            g = diags[k]
            log(
                "/retrace/icc",
                "retrace.Icc",
                {
                    "lags_deg": g.lags_deg,
                    "ref_indices": g.ref_indices,
                    "curves": [
                        {"ref_index": int(i), "scores": c}
                        for i, c in zip(g.ref_indices, g.icc_curves, strict=True)
                    ],
                    "peak_scores": g.peak_scores,
                    "peak_shifts_deg": g.peak_shifts_deg,
                },
                ns,
            )
            log(
                "/retrace/belief",
                "retrace.Belief",
                {
                    "distances_m": g.state_distances_m,
                    "probability": g.belief,
                    "distance_m": g.distance_m,
                    "concentration": g.concentration,
                },
                ns,
            )
            if s.truth is not None:
                truth = (s.truth.x_m, s.truth.y_m, s.truth.theta_rad)
                log(
                    "/sim/truth",
                    fc.PoseInFrameChannel,
                    fm.PoseInFrame(timestamp=_stamp(ns), frame_id="world", pose=_pose(*truth)),
                    ns,
                )
        if rec.state != "running":
            last = samples[-1]
            ns = clock.ns(last.t_s)
            log(
                "/retrace/stop",
                "retrace.Stop",
                {
                    "state": rec.state,
                    "code": rec.stop_code,
                    "reason": rec.stop_reason,
                    "distance_m": last.distance_m,
                    "progress": last.progress,
                },
                ns,
            )
            level = fm.LogLevel.Info if rec.state == "completed" else fm.LogLevel.Warning
            text = f"run {rec.id} {rec.state}" + (f": {rec.stop_reason}" if rec.stop_reason else "")
            log(
                "/retrace/log",
                fc.LogChannel,
                fm.Log(timestamp=_stamp(ns), level=level, message=text, name="retrace"),
                ns,
            )
    return w.counts


def export_route(store: RouteStore, route_id: int, out: BinaryIO) -> dict[str, int]:
    """Write taught route `route_id` to `out` as MCAP (see the module docstring).

    Returns the number of messages per topic. `NotFound` for an unknown route,
    `InvalidRequest` for one without frames.
    """
    try:
        route = store.route(route_id)
        frames = store.teach_frames(route_id, images=False)  # panoramas: streamed below
    except RecordNotFound as error:
        raise NotFound(str(error)) from error
    if len(frames) == 0:
        raise InvalidRequest(f"route {route_id} has no frames: nothing to export")
    clock = _UnixClock(route.created_unix_s, float(frames.stamps_s[0]))
    ref_set = store.latest_reference_set(route_id)
    with _writer(out) as w:

        log = w.log

        w.mcap.write_metadata(
            "retrace",
            {
                "kind": "route",
                "route_id": str(route.id),
                "name": route.name,
                "complete": str(route.complete).lower(),
                "length_m": repr(route.length_m),
                "reference_set_id": "" if ref_set is None else str(ref_set.id),
            },
        )
        ns0 = clock.ns(float(frames.stamps_s[0]))
        log(
            "/retrace/route/path",
            fc.PosesInFrameChannel,
            fm.PosesInFrame(
                timestamp=_stamp(ns0),
                frame_id="odom",
                poses=[_pose(*p) for p in frames.poses],
            ),
            ns0,
        )
        row_of = {int(seq): i for i, seq in enumerate(frames.seq)}
        refs_at: dict[int, list[int]] = {}
        if ref_set is not None and ref_set.entries:
            rows = [row_of[e.frame_seq] for e in ref_set.entries if e.frame_seq in row_of]
            log(
                "/retrace/route/references",
                fc.PosesInFrameChannel,
                fm.PosesInFrame(
                    timestamp=_stamp(ns0),
                    frame_id="odom",
                    poses=[_pose(*frames.poses[r]) for r in rows],
                ),
                ns0,
            )
            for k, e in enumerate(ref_set.entries):
                if e.frame_seq in row_of:
                    refs_at.setdefault(row_of[e.frame_seq], []).append(k)
        images = store.iter_teach_images(route_id)
        for i in range(len(frames)):
            ns = clock.ns(float(frames.stamps_s[i]))
            pose = frames.poses[i]
            seq, panorama = next(images)
            assert seq == int(frames.seq[i])
            log(
                "/retrace/route/panorama",
                fc.CompressedImageChannel,
                _png(panorama, ns, "base_link"),
                ns,
            )
            log("/tf", fc.FrameTransformChannel, _transform(ns, "odom", "base_link", *pose), ns)
            log(
                "/retrace/route/odometry",
                fc.PoseInFrameChannel,
                fm.PoseInFrame(timestamp=_stamp(ns), frame_id="odom", pose=_pose(*pose)),
                ns,
            )
            if np.all(np.isfinite(frames.truth[i])):
                log(
                    "/sim/truth",
                    fc.PoseInFrameChannel,
                    fm.PoseInFrame(
                        timestamp=_stamp(ns), frame_id="world", pose=_pose(*frames.truth[i])
                    ),
                    ns,
                )
            for k in refs_at.get(i, []):
                assert ref_set is not None
                e = ref_set.entries[k]
                strip = store.reference_images(ref_set.id, k, k + 1)[0]  # one at a time
                log(
                    "/retrace/route/reference",
                    fc.CompressedImageChannel,
                    _png(strip, ns, f"reference_{k}"),
                    ns,
                )
                log(
                    "/retrace/route/reference_info",
                    "retrace.Reference",
                    {
                        "index": k,
                        "frame_seq": e.frame_seq,
                        "distance_m": e.distance_m,
                        "sharp_turn": e.sharp_turn,
                    },
                    ns,
                )
    return w.counts
