"""The live viser view: what the navigator sees and believes, at >= 10 Hz, never in its way.

`LiveView` owns one `viser.ViserServer` bound to 127.0.0.1 on an ephemeral port (the console
proxies it on its own port, `server.api.routes.viser_proxy`). It creates every scene node and
GUI handle once and afterwards only assigns to them. One publisher thread reads the newest
value of each telemetry topic (`Subscription.latest()`: never waits on the control loop, so
frames the view had no time for are simply dropped) and pushes one atomic update per tick.
Any exception inside a tick is logged (rate-limited) and the next tick starts afresh
(conventions section 12).

Scene (top-down, +z up, metres), all in odometry, each trail drawn relative to its own first
pose so a run started at the route start overlays the taught route: the teaching trail
(blue), the current trail (orange), reference positions (green points), the robot (axes
frame + label). Panels: current unwarped
panorama, references A and B, the ICC curves of the references compared, the Markov belief,
theta_delta over time; with experiences (issue 18) each one's best peak as a bar, the one in
use at A and B in bold.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from server.polyline import simplify

log = logging.getLogger(__name__)

#: Trail points closer than this to the previous one are skipped (m).
TRAIL_STEP_M = 0.05
#: Finished trail chunks are frozen into static scene nodes of this many points.
TRAIL_CHUNK = 200
#: The taught trail is drawn simplified to within this (m) of the taught poses: a pixel
#: or less at any zoom that shows a route, and a few thousand points for a 10 km one.
TAUGHT_TRAIL_TOLERANCE_M = 0.01
#: theta_delta history kept for the plot (samples).
THETA_HISTORY = 300


@dataclass(frozen=True, slots=True)
class RouteGeometry:
    """What the view draws for a taught route.

    Attributes
    ----------
    trail_xy:
        `(N, 3)` float, the taught path x_m, y_m, theta_rad.
    references_xy:
        `(M, 2)` float, positions of the selected references (m); may be empty.
    world_frame:
        True when both are simulator ground truth in the world frame (drawn as-is, like the
        current trail on the simulator); False for odometry (drawn relative to the first
        pose of `trail_xy`).
    """

    trail_xy: NDArray[np.float64]
    references_xy: NDArray[np.float64]
    world_frame: bool = False


RouteGeometryFn = Callable[[Any], "RouteGeometry | None"]


class SceneLayer(Protocol):
    """A part of the scene fed from elsewhere than telemetry (`server.viz_network`): built
    once with the viser server, then ticked by the publisher thread inside its atomic
    update (exceptions are caught there)."""

    def build(self, server: Any) -> None: ...

    def tick(self, now_s: float | None = None) -> bool: ...


def _get(obj: Any, name: str, default: Any = None) -> Any:
    """`obj[name]` for mappings, `obj.name` otherwise, `default` when absent."""
    if obj is None:
        return default
    if isinstance(obj, Mapping):
        return obj.get(name, default)
    return getattr(obj, name, default)


def _as_float(value: Any) -> float | None:
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if math.isfinite(out) else None


def _display_image(image: Any) -> NDArray[np.uint8] | None:
    """A panorama as a contiguous RGB uint8 image, or None if unusable.

    Sent at native resolution (360 x 70 by default): the browser scales it to the panel
    width, which costs the publisher thread a quarter of the JPEG encoding of a 2x copy.
    """
    if image is None:
        return None
    arr = np.asarray(image)
    if arr.ndim not in (2, 3) or arr.size == 0:
        return None
    if arr.dtype != np.uint8:
        arr = np.clip(arr, 0, 255).astype(np.uint8)
    if arr.ndim == 2:
        import cv2

        return np.asarray(cv2.cvtColor(np.ascontiguousarray(arr), cv2.COLOR_GRAY2RGB), np.uint8)
    return np.ascontiguousarray(arr[:, :, :3])


def _segments(points_xy: NDArray[np.float64], z: float) -> NDArray[np.float32]:
    """A polyline `(N, 2)` as viser line segments `(N-1, 2, 3)`."""
    p = np.column_stack([points_xy, np.full(len(points_xy), z)]).astype(np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)


def _yaw_wxyz(theta_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(theta_rad / 2), 0.0, 0.0, math.sin(theta_rad / 2))


class _Trail:
    """A growing polyline drawn as frozen chunks plus one live tail node."""

    def __init__(self, scene: Any, name: str, color: tuple[int, int, int], z: float) -> None:
        self.scene, self.name, self.color, self.z = scene, name, color, z
        self.points: list[tuple[float, float]] = []
        self.chunks = 0
        self._tail: Any = None

    def clear(self) -> None:
        for i in range(self.chunks):
            self.scene.remove_by_name(f"{self.name}/chunk_{i:04d}")
        if self._tail is not None:
            self._tail.remove()
            self._tail = None
        self.points = []
        self.chunks = 0

    def add(self, x: float, y: float) -> bool:
        """Append a point if it is far enough from the last; True when the view changed."""
        if self.points:
            px, py = self.points[-1]
            if math.hypot(x - px, y - py) < TRAIL_STEP_M:
                return False
        self.points.append((x, y))
        if len(self.points) >= TRAIL_CHUNK:
            pts = np.asarray(self.points, dtype=np.float64)
            self.scene.add_line_segments(
                f"{self.name}/chunk_{self.chunks:04d}",
                _segments(pts, self.z),
                self.color,
                thickness=4.0,
                thickness_units="screen",
            )
            self.chunks += 1
            self.points = [self.points[-1]]
        if len(self.points) >= 2:
            segs = _segments(np.asarray(self.points, dtype=np.float64), self.z)
            if self._tail is None:
                self._tail = self.scene.add_line_segments(
                    f"{self.name}/tail", segs, self.color, thickness=4.0, thickness_units="screen"
                )
            else:
                self._tail.points = segs
        return True

    def set_static(self, points_xy: NDArray[np.float64]) -> None:
        """Replace the whole trail by a fixed polyline (e.g. a stored taught route)."""
        self.clear()
        if len(points_xy) >= 2:
            self._tail = self.scene.add_line_segments(
                f"{self.name}/tail",
                _segments(points_xy, self.z),
                self.color,
                thickness=4.0,
                thickness_units="screen",
            )


class LiveView:
    """The viser debugging view fed from a `Telemetry` (see the module docstring).

    Parameters
    ----------
    telemetry:
        A `server.services.telemetry.Telemetry` (anything with `subscribe()`).
    route_geometry:
        Optional callable `route_id -> RouteGeometry | None` used to draw the taught route and
        its references while repeating; it is called from the publisher thread and must be
        thread-safe; exceptions are caught.
    rate_hz:
        Publisher tick rate (Hz); the view updates at most this often.
    host:
        Bind address of the viser server; keep 127.0.0.1 (viser has no auth or Origin check).
    layers:
        More parts of the scene (`SceneLayer`), ticked after the telemetry of each tick.
    """

    def __init__(
        self,
        telemetry: Any,
        *,
        route_geometry: RouteGeometryFn | None = None,
        rate_hz: float = 15.0,
        host: str = "127.0.0.1",
        layers: tuple[SceneLayer, ...] = (),
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
        self.telemetry = telemetry
        self.route_geometry = route_geometry
        self.period_s = 1.0 / rate_hz
        self.host = host
        self.layers = layers
        self.server: Any = None
        self.ticks = 0
        self.updates = 0
        self.errors = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._last_error_log = 0.0
        self._theta: deque[tuple[float, float]] = deque(maxlen=THETA_HISTORY)
        self._mode = "idle"
        self._route_shown: Any = None
        self._icc_series_n = -1
        self._icc_labels: list[str] = []
        self._origin: tuple[float, float, float] | None = None
        self._world = False
        self._nav_line = ""
        self._status_line = "**mode** idle"
        self._last_follow = 0.0
        self._mode_started = False

    # -- lifecycle ---------------------------------------------------------------------------

    def start(self) -> None:
        """Start the viser server (ephemeral port) and the publisher thread."""
        import viser

        self.server = viser.ViserServer(host=self.host, port=0, verbose=False)
        self._build()
        self._sub = self.telemetry.subscribe()
        self._thread = threading.Thread(target=self._run, name="retrace-liveview", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        """The port viser actually bound (it auto-increments when busy: always ask)."""
        if self.server is None:
            raise RuntimeError("LiveView is not started")
        return int(self.server.get_port())

    def stop(self) -> None:
        """Stop the publisher thread and the viser server. Safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        sub = getattr(self, "_sub", None)
        if sub is not None:
            sub.close()
        if self.server is not None:
            self.server.stop()
            self.server = None

    # -- handles -----------------------------------------------------------------------------

    def _build(self) -> None:
        import viser.uplot as vu

        s = self.server
        s.gui.configure_theme(
            dark_mode=True, show_logo=False, show_share_button=False, control_width="medium"
        )
        s.gui.main_panel.dock_right()
        s.scene.set_up_direction("+z")
        s.initial_camera.position = (3.0, -6.0, 8.0)
        s.initial_camera.look_at = (3.0, 0.0, 0.0)
        s.scene.add_grid(
            "/grid",
            width=60.0,
            height=60.0,
            plane="xy",
            cell_size=1.0,
            section_size=5.0,
            cell_color=(90, 90, 90),
            section_color=(150, 150, 150),
            position=(0.0, 0.0, -0.01),
        )
        self._teach = _Trail(s.scene, "/trails/teach", (60, 130, 255), 0.03)
        self._current = _Trail(s.scene, "/trails/current", (255, 140, 0), 0.05)
        self._refs = s.scene.add_point_cloud(
            "/references",
            np.zeros((1, 3), np.float32),
            (40, 200, 80),
            point_size=0.07,
            point_shape="circle",
            precision="float32",
            visible=False,
        )
        self._robot = s.scene.add_frame(
            "/robot", axes_length=0.8, axes_radius=0.05, origin_radius=0.08
        )
        s.scene.add_box(  # P3-AT body, 0.63 x 0.50 x 0.28 m
            "/robot/body", color=(220, 220, 235), dimensions=(0.63, 0.50, 0.28),
            position=(0.0, 0.0, 0.14), cast_shadow=False, receive_shadow=False,
        )  # fmt: skip
        self._robot_label = s.scene.add_label("/robot/label", "robot", font_screen_scale=0.8)
        for layer in self.layers:
            layer.build(s)

        self._summary = s.gui.add_markdown("**mode** idle")
        self._experiences = s.gui.add_markdown("")  # empty without experiences
        self._follow = s.gui.add_checkbox("follow robot", initial_value=True)
        with s.gui.add_folder("Images"):
            blank = np.zeros((70, 360, 3), np.uint8)
            self._img_current = s.gui.add_image(
                blank, label="current panorama", format="jpeg", jpeg_quality=80
            )
            self._img_a = s.gui.add_image(
                blank, label="reference A", format="jpeg", jpeg_quality=80
            )
            self._img_b = s.gui.add_image(
                blank, label="reference B", format="jpeg", jpeg_quality=80
            )
        # x is not time (uPlot's default) and re-ranges with every new data set
        x_scale = {"x": vu.Scale(time=False, auto=True), "y": vu.Scale(auto=True)}
        icc_scale = {
            "x": vu.Scale(time=False, auto=True),
            "y": vu.Scale(auto=False, range=(-0.2, 1.0)),
        }
        with s.gui.add_folder("Matching"):
            zero = np.zeros(2)
            lags = np.arange(-38.0, 39.0)
            self._icc = s.gui.add_uplot(
                (lags, np.zeros_like(lags)),
                (vu.Series(label="shift (deg)"), vu.Series(label="ICC", stroke="#4aa3ff")),
                title="ICC of the references compared",
                scales=icc_scale,
                aspect=2.0,
            )
            self._belief = s.gui.add_uplot(
                (np.array([0.0, 1.0]), zero),
                (
                    vu.Series(label="distance (m)"),
                    vu.Series(label="p", stroke="#b060ff", fill="rgba(176,96,255,0.3)"),
                ),
                title="Markov belief",
                scales=x_scale,
                aspect=2.0,
            )
            self._theta_plot = s.gui.add_uplot(
                (np.array([0.0, 1.0]), zero),
                (vu.Series(label="t (s)"), vu.Series(label="theta_delta (deg)", stroke="#ff8c00")),
                title="theta_delta over time",
                scales=x_scale,
                aspect=2.0,
            )

    # -- publisher ---------------------------------------------------------------------------

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                changed = self._sub.latest()
                with self.server.atomic():
                    if changed:
                        self._apply(changed)
                    layered = [layer.tick(time.monotonic()) for layer in self.layers]
                if changed or any(layered):
                    self.updates += 1
            except Exception:
                self.errors += 1
                now = time.monotonic()
                if now - self._last_error_log > 5.0:
                    self._last_error_log = now
                    log.exception("live view tick failed (further errors muted for 5 s)")
            self.ticks += 1
            next_t += self.period_s
            delay = next_t - time.monotonic()
            if delay < 0:  # fell behind: drop the missed ticks instead of catching up
                next_t = time.monotonic()
                delay = 0.0
            self._stop.wait(delay)

    def _apply(self, changed: dict[str, Any]) -> None:
        if "status" in changed:
            self._apply_status(changed["status"])
        if "pose" in changed:
            self._apply_pose(changed["pose"])
        if "panorama" in changed:
            img = _display_image(changed["panorama"])
            if img is not None:
                self._img_current.image = img
        if "references" in changed:
            refs = changed["references"]
            for key, handle in (("a", self._img_a), ("b", self._img_b)):
                img = _display_image(_get(refs, key))
                if img is not None:
                    handle.image = img
        if "nav" in changed:
            self._apply_nav(changed["nav"])
        if "run" in changed or "teach" in changed:
            self._apply_route(changed.get("run"), changed.get("teach"))
        if "status" in changed or "nav" in changed:
            parts = [self._status_line]
            if self._mode == "repeating" and self._nav_line:
                parts.append(self._nav_line)
            self._summary.content = " · ".join(p for p in parts if p)

    def _apply_status(self, status: Any) -> None:
        mode = str(_get(status, "mode", "idle"))
        if mode != self._mode:
            if mode in ("teaching", "repeating"):
                self._current.clear()
                self._theta.clear()
                self._mode_started = True
            if mode == "teaching":
                self._teach.clear()
                self._refs.visible = False
                self._route_shown = None
            self._mode = mode
        self._status_line = status_summary(status)

    def _apply_pose(self, pose: Any) -> None:
        truth = _get(pose, "truth")
        self._world = truth is not None
        shown = truth if truth is not None else _get(pose, "odom")
        x = _as_float(_get(shown, "x_m"))
        y = _as_float(_get(shown, "y_m"))
        th = _as_float(_get(shown, "theta_rad"))
        if x is None or y is None or th is None:
            return
        if self._world:  # simulator: ground truth in the world frame, as-is
            rx, ry, rth = x, y, th
        else:  # real robot: odometry, relative to the start of the teach / run
            if self._origin is None or self._mode_started:
                self._origin = (x, y, th)
            rx, ry, rth = relative_pose(self._origin, x, y, th)
        self._mode_started = False
        self._robot.position = (rx, ry, 0.0)
        self._robot.wxyz = _yaw_wxyz(rth)
        self._follow_robot(rx, ry)
        if self._mode == "teaching":
            self._teach.add(rx, ry)
        elif self._mode == "repeating":
            self._current.add(rx, ry)

    def _follow_robot(self, x: float, y: float) -> None:
        """Translate every client's camera so it keeps looking at the robot (5 Hz)."""
        now = time.monotonic()
        if not self._follow.value or now - self._last_follow < 0.2:
            return
        self._last_follow = now
        target = np.array([x, y, 0.0])
        for client in list(self.server.get_clients().values()):
            try:
                camera = client.camera
                delta = target - np.asarray(camera.look_at, dtype=np.float64)
                if float(np.hypot(delta[0], delta[1])) > 0.05:
                    camera.position = np.asarray(camera.position, dtype=np.float64) + delta
            except (AssertionError, ValueError):  # camera state not received yet
                continue

    def _apply_nav(self, nav: Any) -> None:
        diag = _get(nav, "diagnostics") or {}
        t = _as_float(_get(nav, "t_s"))
        theta = _as_float(_get(diag, "theta_delta_rad"))
        if t is not None and theta is not None:
            self._theta.append((t, math.degrees(theta)))
            arr = np.asarray(self._theta, dtype=np.float64)
            if len(arr) >= 2:
                self._theta_plot.data = (arr[:, 0] - arr[-1, 0], arr[:, 1])
        curves = icc_curves(diag)
        if curves is not None:
            x, ys, labels = curves
            # The series (and legend) are reassigned only when the number of compared
            # references changes: the client rebuilds the plot on every series change, so
            # relabelling as A and B move would keep it blank. A/B are named in the summary.
            if len(ys) != self._icc_series_n:
                import viser.uplot as vu

                colors = ("#4aa3ff", "#ff6060", "#60d060", "#d0d040", "#d060d0", "#60d0d0")
                self._icc.series = (
                    vu.Series(label="shift (deg)"),
                    *tuple(
                        vu.Series(label=f"#{i + 1}", stroke=colors[i % len(colors)])
                        for i in range(len(ys))
                    ),
                )
                self._icc_series_n = len(ys)
            self._icc_labels = labels
            self._icc.data = (x, *ys)
        belief = belief_curve(diag)
        if belief is not None:
            self._belief.data = belief
        self._nav_line = nav_summary(nav)
        shown = experiences_summary(nav)
        if shown != self._experiences.content:
            self._experiences.content = shown

    def _apply_route(self, run: Any, teach: Any) -> None:
        route_id = _get(run, "route_id") if run is not None else None
        if route_id is None or route_id == self._route_shown or self.route_geometry is None:
            return
        try:
            geometry = self.route_geometry(route_id)
        except Exception:
            log.exception("route geometry for %r failed", route_id)
            geometry = None
        self._route_shown = route_id
        if geometry is None:
            return
        trail = np.asarray(geometry.trail_xy, dtype=np.float64).reshape(-1, 3)
        refs = np.asarray(geometry.references_xy, dtype=np.float64).reshape(-1, 2)
        if not geometry.world_frame:
            origin = (float(trail[0, 0]), float(trail[0, 1]), float(trail[0, 2]))
            trail = np.column_stack([relative_points(origin, trail[:, :2]), trail[:, 2]])
            refs = relative_points(origin, refs)
        self._teach.set_static(simplify(trail[:, :2], TAUGHT_TRAIL_TOLERANCE_M))
        if len(refs):
            pts = np.column_stack([refs, np.full(len(refs), 0.02)]).astype(np.float32)
            self._refs.points = pts
            self._refs.colors = np.tile(np.array([[40, 200, 80]], np.uint8), (len(pts), 1))
            self._refs.visible = True
        del teach


def relative_pose(
    origin: tuple[float, float, float], x: float, y: float, theta: float
) -> tuple[float, float, float]:
    """`(x, y, theta)` expressed in the frame of `origin` (x, y in m, angles in rad)."""
    ox, oy, oth = origin
    c, s = math.cos(oth), math.sin(oth)
    dx, dy = x - ox, y - oy
    return c * dx + s * dy, -s * dx + c * dy, theta - oth


def relative_points(
    origin: tuple[float, float, float], xy: NDArray[np.float64]
) -> NDArray[np.float64]:
    """`(N, 2)` points expressed in the frame of `origin` (see `relative_pose`)."""
    ox, oy, oth = origin
    c, s = math.cos(oth), math.sin(oth)
    d = np.asarray(xy, dtype=np.float64).reshape(-1, 2) - np.array([ox, oy])
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def icc_curves(
    diag: Any,
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]], list[str]] | None:
    """ICC curves from navigator diagnostics: (lag axis in deg, curves, labels) or None.

    Reads `icc_curves` `(R, L)` with `lags_deg` `(L,)` and `ref_indices` `(R,)` (the core's
    `StepDiagnostics`); labels are "ref <index>" with A and B marked.
    """
    raw = _get(diag, "icc_curves")
    if raw is None:
        return None
    try:
        curves = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if curves.ndim != 2 or curves.shape[0] == 0 or curves.shape[1] < 2:
        return None
    lags = _get(diag, "lags_deg")
    if lags is not None and len(lags) == curves.shape[1]:
        x = np.asarray(lags, dtype=np.float64)
    else:
        x = np.arange(curves.shape[1], dtype=np.float64) - (curves.shape[1] - 1) / 2.0
    idx = _get(diag, "ref_indices")
    ids = (
        [int(i) for i in idx]
        if idx is not None and len(idx) == len(curves)
        else list(range(len(curves)))
    )
    a, b = _get(diag, "ref_a"), _get(diag, "ref_b")
    labels = [f"ref {i}" + (" (A)" if i == a else " (B)" if i == b else "") for i in ids]
    ys = [np.nan_to_num(c, nan=0.0) for c in curves]
    return x, ys, labels


def status_summary(status: Any) -> str:
    """One markdown line: mode, localisation confidence, last stop reason."""
    parts = [f"**mode** {_get(status, 'mode', 'idle')}"]
    conf = _as_float(_get(status, "localisation_confidence"))
    if conf is not None:
        parts.append(f"**localisation** {conf:.2f}")
    reason = _get(status, "last_stop_reason")
    if reason:
        parts.append(f"**last stop** {reason}")
    return " · ".join(parts)


def nav_summary(nav: Any) -> str:
    """One markdown line: progress, theta_delta, parallax, steering bias, u, gates, A/B."""
    diag = _get(nav, "diagnostics")
    parts = []
    progress = _as_float(_get(nav, "progress"))
    if progress is not None:
        parts.append(f"**progress** {100 * progress:.0f} %")
    theta = _as_float(_get(diag, "theta_delta_rad"))
    if theta is not None:
        parts.append(f"**θδ** {math.degrees(theta):+.1f}°")
    parallax = _as_float(_get(diag, "parallax_rad"))
    if parallax:  # 0 / None: the rear-parallax term is off (or not yet measured)
        parts.append(f"**parallax** {math.degrees(parallax):+.1f}°")
    bias = _as_float(_get(diag, "steer_bias_radpm"))
    if bias:  # 0 / None: no integral action (off, baseline, or nothing learnt yet)
        parts.append(f"**bias** {math.degrees(bias):+.2f}°/m")
    a, b, u = _get(diag, "ref_a"), _get(diag, "ref_b"), _as_float(_get(diag, "u"))
    if a is not None and b is not None and u is not None:
        gate = "".join(("A" if _get(diag, "gate_a") else "a", "B" if _get(diag, "gate_b") else "b"))
        parts.append(f"**A/B** {a}/{b} u={u:.2f} gates {gate}")
    if _get(diag, "sharp_turn"):
        parts.append("**sharp turn**")
    return " · ".join(parts)


#: Width of an experience's peak bar (characters for a peak of 1).
BAR_CHARS = 10


def experiences_summary(nav: Any) -> str:
    """Markdown lines, one per experience of the run (the teaching first): its best peak
    among the compared references as a bar and a number, the one used at A / B in bold and
    marked. Empty without experiences."""
    diag = _get(nav, "diagnostics")
    best = _get(diag, "experience_best")
    if best is None:
        return ""
    try:
        peaks = np.asarray(best, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        return ""
    if peaks.size < 2:
        return ""
    ids = list(_get(nav, "experiences") or ())
    a, b = _get(diag, "experience_a"), _get(diag, "experience_b")
    lines = ["**experiences** (best peak)"]
    for k, peak in enumerate(peaks):
        name = "teaching" if k == 0 else (
            f"experience {ids[k - 1]}" if k - 1 < len(ids) else f"experience #{k}"
        )
        p = float(np.clip(np.nan_to_num(peak), 0.0, 1.0))
        filled = round(p * BAR_CHARS)
        bar = "█" * filled + "░" * (BAR_CHARS - filled)
        used = "".join(m for m, e in (("A", a), ("B", b)) if e == k)
        label = f"**{name}**" if used else name
        lines.append(f"- {label} `{bar}` {float(peak):.2f}" + (f" ← {used}" if used else ""))
    return "\n".join(lines)


def belief_curve(diag: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Markov belief from diagnostics: (state distances m, probabilities) or None."""
    p = _get(diag, "belief")
    if p is None:
        return None
    try:
        prob = np.asarray(p, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        return None
    if len(prob) < 2:
        return None
    d = _get(diag, "belief_distance_m")
    if d is None:
        d = _get(diag, "state_distances_m")
    dist = None if d is None else np.asarray(d, dtype=np.float64).ravel()
    if dist is None or len(dist) != len(prob):
        dist = np.arange(len(prob), dtype=np.float64)
    return dist, prob
