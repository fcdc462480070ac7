"""Camera motion in the simulated panorama: tilt on the terrain, vibration, motion blur and
rolling shutter, all as one resampling of the render-geometry panorama before the donut warp.

Geometry (small angles). A camera pitched by `p` (nose down +, REP-103) and rolled by `r`
(left up +) sees the world direction of bearing b (clockwise from ahead) and elevation e at
camera elevation ``e + p cos b + r sin b``: the horizon waves once around the panorama, up
ahead and down behind when the nose dips. Roll's small shift in azimuth is neglected.

While the camera moves at (v, omega), a point at bearing b, elevation e and horizontal
distance D moves in the panorama at

    db/dt = omega + v sin(b) / D,        de/dt = v cos(b) sin(e) cos(e) / D

with D = h / tan(-e) below the horizon (the ground) and `FAR_M` above it (walls). Motion
blur averages the panorama over the exposure (`exposure_s`); the rolling shutter reads the
raw frame's rows over `rolling_shutter_s`, so each panorama pixel is seen at a time offset set
by the raw row its donut pixel falls on. The speed comes from the poses of consecutive
frames (a jump faster than `TELEPORT_MPS` is a teleport, not motion).

Vibration: the mast shakes at the speed's frequencies (wheel turn, tyre lugs, body bounce:
``f_k = v / lambda_k``), an amplitude of `vibration_deg` at `NOMINAL_SPEED_MPS`, growing
with speed and by (1 + 2 roughness) on rough grass. Jolts over kerbs and bumps come from the
terrain's attitude itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from core.camera import CameraModel
from core.types import Pose2D
from server.sim.terrain import Attitude
from server.sim.validation import require_non_negative

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]

FAR_M = 12.0
TELEPORT_MPS = 3.0
NOMINAL_SPEED_MPS = 0.6
#: vibration wavelengths (m) and relative amplitudes: wheel circumference (0.22 m tyre),
#: body bounce, tyre lugs.
VIBRATION_MODES: tuple[tuple[float, float], ...] = ((0.69, 0.5), (0.23, 0.35), (0.055, 0.25))
PAD_COLS = 24
PAD_ROWS = 32


@dataclass(frozen=True, slots=True)
class MotionEffects:
    """Camera motion parameters (0 = off: the panorama is not touched).

    Attributes
    ----------
    vibration_deg : mast vibration amplitude (deg) at 0.6 m/s on smooth ground.
    exposure_s : exposure time for motion blur (s).
    rolling_shutter_s : readout time of the raw frame, top row to bottom row (s).
    """

    vibration_deg: float = 0.0
    exposure_s: float = 0.0
    rolling_shutter_s: float = 0.0

    def __post_init__(self) -> None:
        require_non_negative(self)


@dataclass(frozen=True, slots=True)
class Motion:
    """The camera's motion at a frame: speed (m/s, forward +), turn rate (rad/s, CCW +),
    distance travelled so far (m)."""

    v_mps: float = 0.0
    omega_radps: float = 0.0
    travelled_m: float = 0.0


class MotionWarp:
    """Resamples render-geometry panoramas for tilt, vibration, blur and rolling shutter.

    Parameters
    ----------
    effects : the parameters.
    camera_model : the mirror model (which raw row each panorama pixel falls on).
    width, height : panorama size (px).
    el_top_deg, el_bot_deg : elevation of the panorama's top and bottom edges (deg).
    raw_height_px : raw frame height (px).
    camera_height_m : camera height above the ground (m).
    seed : vibration phases.

    Stateful: the previous frame's pose and time (for the speed) and the distance travelled
    (the vibration's phase); `reset` forgets them.
    """

    def __init__(
        self,
        effects: MotionEffects,
        camera_model: CameraModel,
        *,
        width: int,
        height: int,
        el_top_deg: float,
        el_bot_deg: float,
        raw_height_px: int,
        camera_height_m: float,
        seed: int = 0,
    ) -> None:
        self.effects = effects
        b = np.radians((np.arange(width) + 0.5) * 360.0 / width - 180.0)
        span = el_top_deg - el_bot_deg
        el = np.radians(el_top_deg - (np.arange(height) + 0.5) * span / height)
        self.cols_per_rad = width / (2 * math.pi)
        self.rows_per_rad = height / math.radians(span)
        self.cos_b, self.sin_b = np.cos(b).astype(np.float32), np.sin(b).astype(np.float32)
        with np.errstate(divide="ignore"):
            dist = np.where(el < -1e-3, camera_height_m / np.tan(-np.minimum(el, -1e-3)), FAR_M)
        self.inv_d = (1.0 / np.minimum(dist, FAR_M)).astype(np.float32)[:, None]  # (H, 1)
        self.sc_el = (np.sin(el) * np.cos(el)).astype(np.float32)[:, None]
        # time fraction of the readout (-0.5 top .. 0.5 bottom) at each panorama pixel
        sign = 1.0 if camera_model.bearing_clockwise else -1.0
        lo, hi = camera_model.elevation_deg
        r0, r1 = camera_model.radius_px
        rho = r0 + (np.degrees(el) - lo) * (r1 - r0) / (hi - lo)
        a = np.radians(camera_model.forward_deg - sign * np.degrees(b))
        y = camera_model.center_px[1] - rho[:, None] * np.sin(a)[None, :]
        self.readout = (y / raw_height_px - 0.5).astype(np.float32)
        gy, gx = np.mgrid[0:height, 0:width].astype(np.float32)
        self.grid_c, self.grid_r = gx + PAD_COLS, gy + PAD_ROWS
        rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x51B])
        self.phases = rng.uniform(0, 2 * math.pi, (2, len(VIBRATION_MODES)))
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame (the next one is taken at rest)."""
        self._prev: tuple[Pose2D, float] | None = None
        self._travelled = 0.0
        self._last = Motion()

    @property
    def active(self) -> bool:
        e = self.effects
        return bool(e.vibration_deg or e.exposure_s or e.rolling_shutter_s)

    def motion(self, pose: Pose2D, t_s: float) -> Motion:
        """The motion since the previous frame (at rest for the first, after a jump or a step
        back in time; the previous frame's again at the same time); advances the state."""
        v = w = 0.0
        if self._prev is not None:
            p0, t0 = self._prev
            dt = t_s - t0
            if dt == 0 and p0 == pose:
                return self._last  # the same moment again: the same motion
            if 0 < dt <= 1.0:
                dx, dy = pose.x_m - p0.x_m, pose.y_m - p0.y_m
                dth = (pose.theta_rad - p0.theta_rad + math.pi) % (2 * math.pi) - math.pi
                if math.hypot(dx, dy) / dt <= TELEPORT_MPS:
                    mid = p0.theta_rad + 0.5 * dth
                    v = (dx * math.cos(mid) + dy * math.sin(mid)) / dt
                    w = dth / dt
                    self._travelled += abs(v) * dt
        self._prev = (pose, t_s)
        self._last = Motion(v, w, self._travelled)
        return self._last

    def vibration(self, motion: Motion, roughness: float) -> tuple[float, float]:
        """(pitch, roll) of the mast's vibration (rad) at this frame."""
        amp = self.effects.vibration_deg
        if not amp:
            return 0.0, 0.0
        scale = math.radians(amp) * min(abs(motion.v_mps) / NOMINAL_SPEED_MPS, 2.0)
        scale *= 1.0 + 2.0 * roughness
        s = motion.travelled_m
        out = []
        for axis in range(2):
            out.append(
                scale
                * sum(
                    a * math.sin(2 * math.pi * s / lam + self.phases[axis, k])
                    for k, (lam, a) in enumerate(VIBRATION_MODES)
                )
            )
        return out[0], out[1]

    def apply(
        self, pano: U8, pose: Pose2D, t_s: float, attitude: Attitude, roughness: float = 0.0
    ) -> U8:
        """The panorama as the moving, tilted camera sees it (`pano` itself when nothing
        moves it: flat ground and every effect off)."""
        e = self.effects
        motion = self.motion(pose, t_s)
        vp, vr = self.vibration(motion, roughness)
        pitch, roll = attitude.pitch_rad + vp, attitude.roll_rad + vr
        moving = (e.exposure_s or e.rolling_shutter_s) and (motion.v_mps or motion.omega_radps)
        if not (pitch or roll or moving):
            return pano
        tilt = (self.rows_per_rad * (pitch * self.cos_b + roll * self.sin_b))[None, :]
        fc = fr = None
        taus: list[float] = [0.0]
        if moving:
            v, w = np.float32(motion.v_mps), np.float32(motion.omega_radps)
            fc = self.cols_per_rad * (w + v * self.sin_b[None, :] * self.inv_d)  # cols/s
            fr = -self.rows_per_rad * v * self.cos_b[None, :] * self.sc_el * self.inv_d
            blur_px = float(max(np.abs(fc).max(), np.abs(fr).max())) * e.exposure_s
            n = 1 if blur_px < 0.25 else min(6, math.ceil(blur_px) + 1)
            if n > 1:
                taus = [e.exposure_s * (k / (n - 1) - 0.5) for k in range(n)]
        padded = cv2.copyMakeBorder(pano, 0, 0, PAD_COLS, PAD_COLS, cv2.BORDER_WRAP)
        padded = cv2.copyMakeBorder(padded, PAD_ROWS, PAD_ROWS, 0, 0, cv2.BORDER_REPLICATE)
        mc0, mr0 = self.grid_c, self.grid_r + tilt.astype(np.float32)
        if fc is not None and fr is not None and e.rolling_shutter_s:
            when = self.readout * np.float32(e.rolling_shutter_s)  # read late: seen later
            mc0, mr0 = mc0 - fc * when, mr0 - fr * when
        # beyond the padding (an implausible 24 columns or 32 rows) the border repeats
        acc: F32 | None = None
        for tau in taus:
            mc, mr = mc0, mr0
            if tau and fc is not None and fr is not None:
                mc, mr = mc0 - fc * np.float32(tau), mr0 - fr * np.float32(tau)
            out = cv2.remap(padded, mc, mr, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            if len(taus) == 1:
                return np.asarray(out, np.uint8)
            frame = np.asarray(out, np.float32)
            acc = frame if acc is None else np.asarray(cv2.add(acc, frame), np.float32)
        assert acc is not None
        return np.asarray(cv2.convertScaleAbs(acc, alpha=1.0 / len(taus)), np.uint8)
