"""Camera setup: fit the mirror, write camera files, check the bearing by turning.

* `format_camera_file` / `write_camera_file`: the camera file of DESIGN section 2, with
  the keys still to be set flagged in a comment.
* `turn_check`: the target-free bearing self-check of `core.camera_check` on a `TurnRig`
  (a robot that can turn on the spot and a camera): turn by a known angle (odometry),
  compare with the panorama shift.
* `CameraSetup`: the same on the console's running `Runtime` (the page's Camera panel):
  live frame, preview panorama, fit, check, save (the runtime unwarps with the saved
  model from the next frame on).
"""

from __future__ import annotations

import math
import os
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from core.camera import CameraModel, build_unwarp_map
from core.camera_check import (
    TurnCheck,
    centre_error_px,
    corrected_model,
    judge_turn,
    rotation_shift_deg,
    sector_shifts_deg,
    suggested_center_px,
)
from core.image import unwarp
from core.mirror_fit import FitParams, MirrorFit, MirrorFitError, MirrorNotFound, fit_mirror
from server.drivers.errors import DriverError
from server.services.errors import Conflict, HardwareUnavailable, InvalidRequest

if TYPE_CHECKING:
    from server.services.runtime import Runtime

__all__ = [
    "CameraModel",
    "CameraSetup",
    "TurnResult",
    "TurnRig",
    "fit_record",
    "format_camera_file",
    "model_from_fit",
    "turn_check",
    "write_camera_file",
]

U8 = NDArray[np.uint8]
PENDING_NOTE = "STILL TO BE SET (retrace camera check, or the page's Camera panel)"
CHECK_CLIENT = "camera-check"

_COMMENTS = {
    "center_px": "mirror centre in the raw image, x then y (pixels)",
    "radius_px": "radii that image elevation_deg[0] and elevation_deg[1]",
    "elevation_deg": "linear radius <-> elevation in between",
    "forward_deg": "raw-image angle (deg, CCW from +x as displayed) that looks straight ahead",
    "bearing_clockwise": "bearing grows clockwise in the raw image as displayed",
}


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float):
        return repr(round(value, 2))
    return str(value)


def format_camera_file(
    model: CameraModel, *, header: Sequence[str] = (), pending: Sequence[str] = ()
) -> str:
    """The camera-file text (TOML, DESIGN section 2) of `model`.

    `header` lines become leading comments; keys named in `pending` (e.g. ``forward_deg``,
    ``bearing_clockwise``) carry a comment saying they are still to be set.
    """
    data = model.to_dict()
    lines = [f"# {line}" if line else "#" for line in header]
    lines.append("[mirror]")
    for key, value in data["mirror"].items():
        note = _COMMENTS.get(key, "")
        if key in pending:
            note = PENDING_NOTE
        lines.append(f"{key} = {_toml_value(value)}".ljust(32) + (f"  # {note}" if note else ""))
    lines += ["", "[unwarp]"]
    lines += [f"{key} = {_toml_value(value)}" for key, value in data["unwarp"].items()]
    return "\n".join(lines) + "\n"


def write_camera_file(path: str | Path, text: str) -> Path:
    """Write `text` to `path` atomically (a temporary file in the same folder, then rename);
    the text must parse as a camera file."""
    import tomllib

    CameraModel.from_dict(tomllib.loads(text))  # never write a file nothing can read
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", dir=target.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def model_from_fit(
    fit: MirrorFit, *, base: CameraModel | None = None, forward_deg: float | None = None
) -> CameraModel:
    """`base` (default: the defaults) with the fitted centre and radii (and `forward_deg`)."""
    model = base if base is not None else CameraModel()
    model = replace(
        model,
        center_px=(round(fit.center_px[0], 2), round(fit.center_px[1], 2)),
        radius_px=(round(fit.radius_px[0], 2), round(fit.radius_px[1], 2)),
    )
    if forward_deg is not None:
        if not math.isfinite(forward_deg):
            raise ValueError(f"forward_deg must be finite, got {forward_deg}")
        model = replace(model, forward_deg=float(forward_deg) % 360.0)
    return model


def fit_record(fit: MirrorFit, names: Sequence[str] | None = None) -> dict[str, Any]:
    """The JSON document of a fit: DESIGN's four keys first, then the details."""

    def name(i: int) -> Any:
        return names[i] if names is not None else i

    return {
        "center_px": [round(fit.center_px[0], 3), round(fit.center_px[1], 3)],
        "radius_px": [round(fit.radius_px[0], 3), round(fit.radius_px[1], 3)],
        "residual_px": round(fit.residual_px, 3),
        "frames_used": len(fit.frames_used),
        "rim_radius_px": round(fit.rim_radius_px, 3),
        "cue": fit.cue,
        "used": [name(i) for i in fit.frames_used],
        "disagreeing": [name(i) for i in fit.disagreeing],
        "warnings": list(fit.warnings),
    }


# ---------------------------------------------------------------------- turn check
@dataclass(frozen=True)
class TurnRig:
    """What the turn check drives.

    Attributes
    ----------
    read_frame : the newest raw camera frame (uint8, grey or BGR).
    heading_rad : the robot's odometry heading (rad, CCW, unwrapped).
    turn : command a turn rate on the spot (rad/s, CCW); 0 stops the robot.
    sleep : wait (s of the robot's clock).
    """

    read_frame: Callable[[], U8]
    heading_rad: Callable[[], float]
    turn: Callable[[float], None]
    sleep: Callable[[float], None] = time.sleep


@dataclass(frozen=True)
class TurnResult:
    """A turn check: the verdict, the model it judged and the corrected model."""

    check: TurnCheck
    model: CameraModel
    corrected: CameraModel
    before: U8
    after: U8

    @property
    def suggested_center_px(self) -> list[float] | None:
        """Where the check suggests the centre is, when it found it off (a hint)."""
        hint = suggested_center_px(self.model, self.check)
        return None if hint is None else list(hint)

    def record(self) -> dict[str, Any]:
        c = self.check
        return {
            "commanded_deg": round(c.commanded_deg, 3),
            "measured_deg": round(c.measured_deg, 3),
            "peak": round(c.peak, 3),
            "bearing_ok": c.bearing_ok,
            "scale": round(c.scale, 4),
            "scale_ok": c.scale_ok,
            "centre_error_px": None
            if c.centre_error_px is None
            else [round(v, 2) for v in c.centre_error_px],
            "centre_ok": c.centre_ok,
            "suggested_center_px": self.suggested_center_px,
            "bearing_clockwise": self.model.bearing_clockwise,
            "corrected_bearing_clockwise": self.corrected.bearing_clockwise,
            "summary": c.summary(),
        }


def _wait_still(rig: TurnRig, settle_s: float, timeout_s: float) -> float:
    """Wait `settle_s`, then until two headings 0.1 s apart agree to 0.05 deg; the heading."""
    rig.sleep(settle_s)
    last = rig.heading_rad()
    waited = 0.0
    while waited < timeout_s:
        rig.sleep(0.1)
        waited += 0.1
        now = rig.heading_rad()
        if abs(now - last) < math.radians(0.05):
            return now
        last = now
    return last


def turn_check(
    rig: TurnRig,
    model: CameraModel,
    *,
    turn_deg: float = 30.0,
    rate_dps: float = 15.0,
    settle_s: float = 0.6,
    timeout_s: float = 30.0,
) -> TurnResult:
    """Turn on the spot by about `turn_deg` (CCW positive) and judge `model`'s bearing.

    The robot is always stopped at the end. Raises `ValueError` for a turn outside
    5..80 deg (the panorama shift is ambiguous beyond), `TimeoutError` if the odometry
    does not reach the turn within `timeout_s`.
    """
    if not (math.isfinite(turn_deg) and 5.0 <= abs(turn_deg) <= 80.0):
        raise ValueError(f"turn_deg must be 5..80 deg either way, got {turn_deg}")
    if not (math.isfinite(rate_dps) and 1.0 <= rate_dps <= 60.0):
        raise ValueError(f"rate_dps must be 1..60 deg/s, got {rate_dps}")
    omega = math.copysign(math.radians(rate_dps), turn_deg)
    try:
        rig.turn(0.0)
        theta0 = _wait_still(rig, settle_s, timeout_s)
        frame0 = rig.read_frame()
        goal = math.radians(abs(turn_deg)) - abs(omega) * 0.15  # ~0.15 s of braking
        waited = 0.0
        while abs(rig.heading_rad() - theta0) < goal:
            if waited > timeout_s:
                raise TimeoutError(
                    f"the robot did not turn {turn_deg:+.0f} deg within {timeout_s:.0f} s "
                    f"(odometry says {math.degrees(rig.heading_rad() - theta0):+.1f})"
                )
            rig.turn(omega)
            rig.sleep(0.05)
            waited += 0.05
        rig.turn(0.0)
        theta1 = _wait_still(rig, settle_s, timeout_s)
        frame1 = rig.read_frame()
    finally:
        rig.turn(0.0)
    umap = build_unwarp_map(model, frame0.shape)
    before, after = unwarp(frame0, umap), unwarp(frame1, umap)
    measured, peak = rotation_shift_deg(before, after)
    commanded = math.degrees(theta1 - theta0)
    sectors = sector_shifts_deg(before, after, measured)
    error = centre_error_px(sectors, measured, model)
    check = judge_turn(commanded, measured, peak, centre_error=error)
    return TurnResult(check, model, corrected_model(model, check), before, after)


# ---------------------------------------------------------------------- the console
class CameraSetup:
    """The page's Camera panel over a running `Runtime` (one per app, thread-safe).

    Parameters
    ----------
    runtime : the started runtime (its hardware camera and robot are used directly).
    camera_file : the file `save` writes (the settings' ``camera.camera_file``); None
        makes `save` refuse.
    """

    def __init__(self, runtime: Runtime, camera_file: Path | None) -> None:
        self.runtime = runtime
        self.camera_file = camera_file
        self._lock = threading.Lock()

    def model(self) -> CameraModel:
        """The camera model the console unwarps with now."""
        return self.runtime.camera_model()

    def raw_frame(self) -> U8:
        """The newest raw frame. `HardwareUnavailable` if the camera has none."""
        try:
            frame = self.runtime.hardware.camera.read()
        except DriverError as error:
            raise HardwareUnavailable(f"no camera frame: {error}") from error
        return np.asarray(frame.image, np.uint8)

    def panorama(self, model: CameraModel, frame: U8 | None = None) -> U8:
        """The newest frame (or `frame`) unwarped with `model` (H, W) uint8."""
        raw = self.raw_frame() if frame is None else frame
        return unwarp(raw, build_unwarp_map(model, raw.shape))

    def fit(self, frames: int = 1, interval_s: float = 0.25) -> MirrorFit:
        """Fit the mirror on `frames` frames taken `interval_s` apart (wall s)."""
        if not 1 <= frames <= 30:
            raise InvalidRequest(f"frames must be 1..30, got {frames}")
        if not 0.0 <= interval_s <= 5.0:
            raise InvalidRequest(f"interval_s must be 0..5 s, got {interval_s}")
        images = []
        for i in range(frames):
            if i:
                time.sleep(interval_s)
            images.append(self.raw_frame())
        try:
            return fit_mirror(images, FitParams())
        except MirrorFitError as error:
            hint = ""
            if frames < 3 and isinstance(error, MirrorNotFound):
                hint = " (a faint rim needs >= 3 frames in which the scene changes)"
            raise InvalidRequest(f"{error}{hint}") from error

    def _turn(self, omega_radps: float) -> None:
        """Turn on the spot at `omega_radps` as the check's teleop client; 0 releases."""
        if omega_radps:
            self.runtime.teleop_command(CHECK_CLIENT, 0.0, omega_radps)
        else:
            self.runtime.teleop_release(CHECK_CLIENT)

    def check(self, model: CameraModel, turn_deg: float = 30.0) -> TurnResult:
        """Turn the robot on the spot and judge `model` (idle console only)."""
        rt = self.runtime
        if not self._lock.acquire(blocking=False):
            raise Conflict("a camera check is already running")
        try:
            if rt.mode() != "idle":
                raise Conflict(f"cannot turn the robot for a camera check while {rt.mode()}")
            hw = rt.hardware
            rig = TurnRig(
                read_frame=lambda: np.asarray(hw.camera.read().image, np.uint8),
                heading_rad=lambda: float(hw.robot.state().theta_rad),
                turn=lambda w: self._turn(w),
                sleep=lambda s: time.sleep(s / hw.clock.time_scale),
            )
            try:
                return turn_check(rig, model, turn_deg=turn_deg)
            except (ValueError, TimeoutError) as error:
                raise InvalidRequest(str(error)) from error
            except DriverError as error:
                raise HardwareUnavailable(f"camera check failed: {error}") from error
        finally:
            self._lock.release()

    def save(self, model: CameraModel) -> Path:
        """Write `model` to the settings' camera file; the console unwarps with it from the
        next frame on. `Conflict` without a camera file or while teaching/repeating."""
        if self.camera_file is None:
            raise Conflict(
                "no camera file is named in the settings (camera.camera_file, or "
                "RETRACE_CAMERA__CAMERA_FILE)"
            )
        if self.runtime.mode() != "idle":
            raise Conflict(f"cannot change the camera file while {self.runtime.mode()}")
        header = ["Camera file written by the console's Camera panel."]
        text = format_camera_file(model, header=header)
        path = write_camera_file(self.camera_file, text)
        self.runtime.set_camera_model(model)
        return path
