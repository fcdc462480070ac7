"""`P3atRobot`: the Pioneer P3-AT over ARCOS, implementing `server.drivers.base.Robot`.

Lifecycle (explicit): ``closed -> connecting -> ready -> (lost) -> closed``; `open()` runs the
SYNC0-2 handshake with retries, chooses the `p3at` / `p3at-sh` parameters from the subclass,
sends OPEN, ENABLE 1, SONAR, CONFIG and waits for a SIP with the motors enabled. A keep-alive
thread re-sends the current VEL + RVEL at least every `keepalive_s` (and every two SIPs), so
the robot's 2 s watchdog never trips while we command it, and watches the link: no SIP for
`link_timeout_s` -> the link is lost, the command is zeroed and `state()` /
`set_velocity()` raise `LinkLost` until `reconnect()`. The silence is judged on the wall
clock and, when the driver is given the run's `clock` (the simulator's), on that clock too:
it counts only once it has lasted on both. A real robot (no clock, or the wall clock) sees
no change; a simulator in lockstep, whose time stands still while the services loop
computes a step, is not declared lost because one step took seconds of wall time.
`close()` always stops, disables the motors and sends CLOSE; it runs on normal exit
(context manager), on exceptions, at interpreter exit (atexit) and, with
`install_signal_handlers`, on SIGINT/SIGTERM.

The robot's CONFIGpac, read at connect and logged, sets the limits commands are clamped to
(never above the robot's own TransVelMax / RotVelMax, see `limits`), shortens the keep-alive
to a quarter of its Watchdog when that is shorter, and gives the SIP cycle; a CONFIGpac that
cannot be parsed fails the connect.

Odometry: the robot's XPOS/YPOS (15 bits, wrapping) and THPOS (4096 per turn) are unwrapped
into SI deltas and accumulated in the frame the robot had at connect (x forward, y left).
Per-wheel distances integrate the SIP wheel velocities over the SIP cycle (trapezoid).

Beyond ARIA: RVEL has 1 deg/s resolution, so small turn rates are sigma-delta dithered over
successive `set_velocity` calls (the mean commanded rate equals the requested one; a caller
holds a command by repeating it, as teleop and the control loop do). A keep-alive re-send
repeats the bytes last sent and never moves the setpoint, so when re-sends happen (on the
wall clock) cannot change where the robot goes.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import math
import queue
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from types import FrameType
from typing import Literal

from server.drivers.base import OpenCloseContext, RobotInfo, RobotState, SonarPose
from server.drivers.clock import Clock
from server.drivers.errors import DriverError, DriverInitError, DriverIOError, LinkLost
from server.drivers.p3at import protocol as proto
from server.drivers.p3at.config_packet import describe_config
from server.drivers.p3at.limits import MotionLimits, motion_limits
from server.drivers.p3at.params import P3AT_SONAR, RobotParams, params_for_subclass
from server.drivers.p3at.transport import SerialTransport

log = logging.getLogger(__name__)

Phase = Literal["closed", "connecting", "ready", "lost"]

BAUD_CYCLE = (9600, 38400, 115200, 19200, 57600)
DEFAULT_SIP_CYCLE_S = 0.1
CONFIG_TIMEOUT_S = 1.0  # ARIA waits 1 s for the CONFIGpac, re-requesting it
CONFIG_RETRY_S = 0.3


@dataclass(frozen=True, slots=True)
class LinkStats:
    """Counters of the serial link (for status pages and tests)."""

    sips: int
    bytes_rx: int
    bytes_tx: int
    dropped_bytes: int
    bad_checksums: int
    malformed: int


def wrap_delta(delta: int, modulus: int) -> int:
    """A raw counter difference mapped to [-modulus/2, modulus/2)."""
    half = modulus // 2
    return (delta + half) % modulus - half


class P3atRobot(OpenCloseContext):
    """A Pioneer P3-AT (or anything speaking ARCOS, e.g. the simulated robot) over pyserial.

    Parameters
    ----------
    url:
        pyserial URL: ``/dev/ttyUSB0``, ``socket://127.0.0.1:8101``, a pty path, ...
    baudrate:
        Initial serial speed (P3-AT host port: 9600). Ignored by sockets.
    max_speed_mps, max_turn_rate_dps:
        Command limits (m/s, deg/s), further capped by the subclass limits and the robot's
        own (CONFIGpac TransVelMax, RotVelMax): see `limits`.
    accel_mps2, turn_accel_dps2:
        Accelerations to set at connect (SETA, SETRA; m/s^2, deg/s^2), capped by the
        robot's own; None keeps the robot's. Decelerations are never changed.
    link_timeout_s:
        Seconds without a SIP after which the link counts as lost (at least three of the
        robot's SIP cycles): on the wall clock, and on `clock` too when one is given.
    keepalive_s:
        Wall-clock period of the VEL/RVEL re-send (must be <= 0.5 s); shortened to a quarter
        of the robot's watchdog if that is shorter.
    sync_timeout_s, sync_attempts:
        Handshake: wait per reply (s) and total SYNC packets before giving up.
    sonar:
        Enable the sonar ring (readings appear in `RobotState.sonar_m`).
    close_delay_s:
        Pause between ENABLE 0 and CLOSE on shutdown (ARIA: 100 ms).
    clock:
        The run's clock (the simulator's `SimClock`), or None for the wall clock alone. The
        link watchdog needs the silence to last `link_timeout_s` on both the wall clock and
        this one (see the module docstring); stamps and handshake timeouts stay on the wall
        clock.
    """

    def __init__(
        self,
        url: str,
        *,
        baudrate: int = 9600,
        max_speed_mps: float = 0.75,
        max_turn_rate_dps: float = 100.0,
        accel_mps2: float | None = None,
        turn_accel_dps2: float | None = None,
        link_timeout_s: float = 0.5,
        keepalive_s: float = 0.2,
        sync_timeout_s: float = 1.0,
        sync_attempts: int = 12,
        sonar: bool = True,
        close_delay_s: float = 0.1,
        clock: Clock | None = None,
    ) -> None:
        if not url:
            raise ValueError("the robot URL is empty")
        if not (max_speed_mps > 0 and max_turn_rate_dps > 0):
            raise ValueError("speed limits must be positive")
        if any(a is not None and not a > 0 for a in (accel_mps2, turn_accel_dps2)):
            raise ValueError("accelerations must be positive (or None)")
        if not 0 < keepalive_s <= 0.5:
            raise ValueError(f"keepalive_s must be in (0, 0.5], got {keepalive_s}")
        if link_timeout_s <= 0 or sync_timeout_s <= 0 or sync_attempts < 3:
            raise ValueError("timeouts must be positive and sync_attempts >= 3")
        self.url = url
        self.baudrate = baudrate
        self.max_speed_mps = float(max_speed_mps)
        self.max_turn_rate_radps = math.radians(max_turn_rate_dps)
        self.accel_mps2 = accel_mps2
        self.turn_accel_radps2 = None if turn_accel_dps2 is None else math.radians(turn_accel_dps2)
        self.link_timeout_s = link_timeout_s
        self.keepalive_s = keepalive_s
        self.sync_timeout_s = sync_timeout_s
        self.sync_attempts = sync_attempts
        self.sonar_enabled = sonar
        self.close_delay_s = close_delay_s
        self.clock = clock

        self.info: RobotInfo | None = None
        self.params: RobotParams | None = None
        self.config: proto.ConfigPacket | None = None
        self._phase: Phase = "closed"
        self._transport: SerialTransport | None = None
        self._parser = proto.SipParser(strict=True)
        self._replies: queue.Queue[proto.RobotPacket] = queue.Queue()
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        # Re-entrant: a signal handler may call stop() while the main thread holds it.
        self._cmd_lock = threading.RLock()
        self._keepalive: threading.Thread | None = None
        self._stop_keepalive = threading.Event()
        self._reset_runtime()

    # ---------------------------------------------------------------------------- lifecycle

    @property
    def phase(self) -> Phase:
        return self._phase

    @property
    def is_open(self) -> bool:
        return self._phase in ("ready", "lost")

    def open(self) -> None:
        """Connect, handshake, OPEN and enable the motors. Raises `DriverInitError`."""
        if self._phase == "ready":
            return
        if self._phase != "closed":
            self.close()
        self._reset_runtime()
        self._phase = "connecting"
        transport = SerialTransport(
            self.url, on_data=self._on_data, on_error=self._on_error, baudrate=self.baudrate
        )
        try:
            transport.open()
        except DriverInitError:
            self._phase = "closed"
            raise
        self._transport = transport
        try:
            self.info = self._handshake()
            try:
                self.params = params_for_subclass(self.info.subclass)
            except KeyError as error:
                raise DriverInitError(str(error.args[0])) from error
            self._send(proto.encode_open())
            self._send(proto.encode_config())
            self._send(proto.encode_enable(True))
            self._send(proto.encode_sonar(self.sonar_enabled))
            self._send(proto.encode_vel(0) + proto.encode_rvel(0))
            self._await_motors()
            self._await_config(CONFIG_TIMEOUT_S)
            self._apply_config()
        except BaseException:
            self._abort_connect()
            raise
        self._phase = "ready"
        self._stop_keepalive.clear()
        self._keepalive = threading.Thread(
            target=self._keepalive_loop, name=f"p3at-keepalive {self.url}", daemon=True
        )
        self._keepalive.start()
        atexit.register(self.close)
        log.info("connected to %s (%s) on %s", self.info.name, self.info.subclass, self.url)

    def close(self) -> None:
        """Stop, disable the motors and CLOSE, then release the port. Never raises."""
        transport = self._transport
        if transport is None:
            self._phase = "closed"
            return
        self._stop_keepalive.set()
        thread, self._keepalive = self._keepalive, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)
        with self._cmd_lock:
            self._cmd = (0.0, 0.0)
        try:
            if self._phase in ("ready", "lost"):
                transport.write(proto.encode_vel(0) + proto.encode_rvel(0))
                transport.write(proto.encode_enable(False))
                if self.close_delay_s > 0:
                    time.sleep(self.close_delay_s)
            transport.write(proto.encode_close())
            transport.flush()
        except DriverError as error:
            log.warning("could not shut %s down cleanly: %s", self.url, error)
        finally:
            transport.close()
            self._transport = None
            self._phase = "closed"
            with self._cond:
                self._cond.notify_all()
            atexit.unregister(self.close)

    @property
    def sonar_poses(self) -> tuple[SonarPose, ...]:
        """The sonar layout of the connected subclass (the P3-AT's before connecting)."""
        return self.params.sonar if self.params is not None else P3AT_SONAR

    def reconnect(self) -> None:
        """Close (stopping the robot if it still listens) and open again."""
        self.close()
        self.open()

    # ------------------------------------------------------------------------------ motion

    def set_velocity(self, v_mps: float, omega_radps: float) -> None:
        """Command forward speed (m/s) and turn rate (rad/s, CCW +), clamped to the limits.

        Raises
        ------
        ValueError
            For a non-finite command.
        LinkLost, DriverError
            If the link is lost or the robot is not open.
        """
        if not (math.isfinite(v_mps) and math.isfinite(omega_radps)):
            raise ValueError(f"velocity command must be finite, got ({v_mps}, {omega_radps})")
        self._require_ready()
        assert self.limits is not None
        v_max = self.limits.max_speed_mps
        w_max = self.limits.max_turn_rate_radps
        v = max(-v_max, min(v_max, float(v_mps)))
        w = max(-w_max, min(w_max, float(omega_radps)))
        with self._cmd_lock:
            self._cmd = (v, w)
            self._send_motion_locked()

    def stop(self) -> None:
        """Command zero velocity (VEL 0 + RVEL 0). Best effort when the link is lost."""
        with self._cmd_lock:
            self._cmd = (0.0, 0.0)
            self._rvel_residual = 0.0
            if self._transport is not None and self._phase in ("ready", "lost"):
                try:
                    self._send_motion_locked()
                except DriverIOError:
                    if self._phase == "ready":
                        raise

    def estop(self) -> None:
        """E_STOP (halt ignoring deceleration), then VEL 0 + RVEL 0 so nothing resumes."""
        with self._cmd_lock:
            self._cmd = (0.0, 0.0)
            self._rvel_residual = 0.0
            if self._transport is None:
                return
            try:
                self._send(proto.encode_estop())
                self._send_motion_locked()
            except DriverIOError:
                if self._phase == "ready":
                    raise

    def request_encoder_packets(self, on: bool = True) -> None:
        """ENCODER 2 / 0: stream raw wheel-encoder ticks (ENCODERpac) into `last_encoder`."""
        self._require_ready()
        self._send(proto.encode_encoder(2 if on else 0))

    @property
    def command(self) -> tuple[float, float]:
        """The velocity command in force (m/s, rad/s) after clamping."""
        return self._cmd

    # ------------------------------------------------------------------------------ status

    def state(self) -> RobotState:
        """The latest status. Raises `LinkLost` if the link has gone silent or failed."""
        if self._phase not in ("ready", "lost"):
            raise DriverError(f"robot on {self.url!r} is not open (phase {self._phase})")
        self._check_link()
        with self._lock:
            current = self._state
        if current is None:
            raise DriverError(f"robot on {self.url!r} has sent no status yet")
        return current

    def wait_for_state(
        self, *, newer_than: float | None = None, timeout_s: float = 1.0
    ) -> RobotState:
        """Block until a status newer than `newer_than` (monotonic s) arrives.

        Raises `LinkLost` if none arrives within `timeout_s` (wall clock).
        """
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                self._check_link()
                current = self._state
                if current is not None and (newer_than is None or current.stamp_s > newer_than):
                    return current
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise LinkLost(f"no status from {self.url!r} within {timeout_s:.2f} s")
                self._cond.wait(remaining)

    @property
    def sip_cycle_s(self) -> float:
        """The robot's SIP period (s): its CONFIGpac SipCycle, else the 100 ms default."""
        cycle_ms = self.config.sip_cycle_ms if self.config is not None else None
        return cycle_ms / 1000.0 if cycle_ms else DEFAULT_SIP_CYCLE_S

    @property
    def keepalive_period_s(self) -> float:
        """Wall-clock period of the VEL/RVEL re-send in force (s, <= 0.5)."""
        return self._keepalive_period_s

    @property
    def link_ok(self) -> bool:
        return self._phase == "ready" and self._fault is None

    @property
    def estop_pressed(self) -> bool:
        sip = self._last_sip
        return bool(sip is not None and sip.estop_pressed)

    @property
    def last_sip(self) -> proto.StandardSip | None:
        return self._last_sip

    def stats(self) -> LinkStats:
        s = self._parser.stats
        t = self._transport
        return LinkStats(
            sips=self._sip_count,
            bytes_rx=t.bytes_rx if t else 0,
            bytes_tx=t.bytes_tx if t else 0,
            dropped_bytes=s.dropped_bytes,
            bad_checksums=s.bad_checksums,
            malformed=s.malformed,
        )

    # ---------------------------------------------------------------------------- internals

    def _reset_runtime(self) -> None:
        self._parser = proto.SipParser(strict=True)
        self._replies = queue.Queue()
        self._state: RobotState | None = None
        self._last_sip: proto.StandardSip | None = None
        self._last_raw: tuple[int, int, int] | None = None
        self._theta0 = 0.0
        self._pose = [0.0, 0.0, 0.0]
        self._wheels = [0.0, 0.0]
        self._sonar: list[float] = []
        self._sip_count = 0
        self._last_sip_s: float | None = None
        self._last_sip_clock_s = 0.0  # `clock` time of the last SIP (when a clock is given)
        self._fault: DriverError | None = None
        self._cmd = (0.0, 0.0)
        self._rvel_residual = 0.0
        self._motion = proto.encode_vel(0) + proto.encode_rvel(0)  # the bytes last sent
        self._last_tx_s = 0.0
        self._sips_at_tx = 0
        self.params = None
        self.config = None
        self.limits: MotionLimits | None = None
        self._config_error: proto.ConfigPacketError | None = None
        self._keepalive_period_s = self.keepalive_s
        self._link_timeout_s = self.link_timeout_s
        self.last_encoder: proto.EncoderPacket | None = None
        self.other_packets = 0

    def _require_ready(self) -> None:
        if self._phase == "lost" or self._fault is not None:
            self._check_link()
        if self._phase != "ready":
            raise DriverError(f"robot on {self.url!r} is not open (phase {self._phase})")

    def _check_link(self) -> None:
        fault = self._fault
        if fault is not None:
            raise LinkLost(str(fault)) from fault
        if self._phase == "ready" and self._last_sip_s is not None:
            silent = self.link_silence_s()
            if silent > self._link_timeout_s:
                self._mark_lost(LinkLost(f"no SIP from {self.url!r} for {silent:.2f} s"))
                raise LinkLost(str(self._fault))

    def link_silence_s(self) -> float:
        """Seconds since the last SIP (0 before the first one): on the wall clock, or with
        a `clock` the shorter of that and the same silence on `clock`."""
        last = self._last_sip_s
        if last is None:
            return 0.0
        silent = time.monotonic() - last
        if self.clock is not None:
            silent = min(silent, self.clock.now() - self._last_sip_clock_s)
        return silent

    def _mark_lost(self, fault: DriverError) -> None:
        if self._fault is None:
            self._fault = fault
            log.error("robot link lost: %s", fault)
        with self._cmd_lock:
            self._cmd = (0.0, 0.0)
        if self._phase == "ready":
            self._phase = "lost"
        with self._cond:
            self._cond.notify_all()

    def _abort_connect(self) -> None:
        transport, self._transport = self._transport, None
        if transport is not None:
            with contextlib.suppress(DriverError):
                transport.write(proto.encode_close())
            transport.close()
        self._phase = "closed"

    def _send(self, data: bytes) -> None:
        transport = self._transport
        if transport is None:
            raise DriverIOError(f"robot port {self.url!r} is not open")
        transport.write(data)
        self._last_tx_s = time.monotonic()
        self._sips_at_tx = self._sip_count

    def _send_motion_locked(self) -> None:
        """Send the current command: VEL, and RVEL with the next dithering step."""
        v, w = self._cmd
        vel = round(v * 1000.0)
        target = math.degrees(w) + self._rvel_residual
        rvel = round(target)
        self._rvel_residual = max(-1.0, min(1.0, target - rvel)) if w != 0.0 else 0.0
        self._motion = proto.encode_vel(vel) + proto.encode_rvel(rvel)
        self._send(self._motion)

    def _resend_motion_locked(self) -> None:
        """Keep-alive: the VEL + RVEL bytes last sent, again (zero after a lost link)."""
        if self._cmd == (0.0, 0.0):
            self._motion = proto.encode_vel(0) + proto.encode_rvel(0)
        self._send(self._motion)

    def _keepalive_loop(self) -> None:
        while not self._stop_keepalive.wait(0.02):
            with contextlib.suppress(LinkLost):
                self._check_link()
            now = time.monotonic()
            due = (
                now - self._last_tx_s >= self._keepalive_period_s
                or self._sip_count - self._sips_at_tx >= 2
            )
            if not due:
                continue
            try:
                with self._cmd_lock:
                    self._resend_motion_locked()
            except DriverIOError as error:
                self._mark_lost(error)

    def _on_error(self, error: BaseException) -> None:
        self._mark_lost(DriverIOError(f"robot port {self.url!r} failed: {error}"))

    def _on_data(self, data: bytes) -> None:
        self._parser.feed(data)
        while True:
            try:
                packet = self._parser.next_packet()
            except proto.ConfigPacketError as error:  # counted in stats.malformed
                self._config_error = error
                log.error("robot on %s sent a CONFIGpac that cannot be parsed: %s", self.url, error)
                continue
            except proto.P3atRemoteProtocolError:  # dropped, counted in stats.malformed
                continue
            if isinstance(packet, proto.NeedData):
                return
            self._dispatch(packet)

    def _dispatch(self, packet: proto.RobotPacket) -> None:
        if self.params is None:
            self._replies.put(packet)  # handshake in progress
        elif isinstance(packet, proto.StandardSip):
            self._handle_sip(packet)
        elif isinstance(packet, proto.ConfigPacket):
            self.config = packet
        elif isinstance(packet, proto.EncoderPacket):
            self.last_encoder = packet
        else:
            self.other_packets += 1  # e.g. SIM_STAT or IO packets: not used

    def _handle_sip(self, sip: proto.StandardSip) -> None:
        params = self.params
        assert params is not None
        now = time.monotonic()
        clock_now = self.clock.now() if self.clock is not None else 0.0  # before our lock
        raw = (sip.xpos & 0x7FFF, sip.ypos & 0x7FFF, sip.thpos)
        cycle_s = self.sip_cycle_s
        with self._cond:
            if self._last_raw is None:
                self._theta0 = wrap_delta(raw[2], 4096) * params.angle_conv_rad
                self._sonar = [math.nan] * len(params.sonar)
            else:
                dx = wrap_delta(raw[0] - self._last_raw[0], 0x8000) * params.dist_conv_mm / 1000
                dy = wrap_delta(raw[1] - self._last_raw[1], 0x8000) * params.dist_conv_mm / 1000
                dth = wrap_delta(raw[2] - self._last_raw[2], 4096) * params.angle_conv_rad
                c, s = math.cos(self._theta0), math.sin(self._theta0)
                self._pose[0] += c * dx + s * dy
                self._pose[1] += -s * dx + c * dy
                self._pose[2] += dth
                last = self._last_sip
                assert last is not None
                k = 0.5 * cycle_s * params.vel_conv / 1000.0
                self._wheels[0] += k * (last.left_vel + sip.left_vel)
                self._wheels[1] += k * (last.right_vel + sip.right_vel)
            self._last_raw = raw
            for reading in sip.sonar:
                if reading.number < len(self._sonar):
                    self._sonar[reading.number] = reading.range_raw * params.range_conv / 1000.0
            v = 0.5 * (sip.left_vel + sip.right_vel) * params.vel_conv / 1000.0
            if sip.rotvel is not None:
                omega = math.radians(sip.rotvel / 10.0)
            else:
                omega = 0.5 * (sip.right_vel - sip.left_vel) * params.vel_conv * params.diff_conv
            self._state = RobotState(
                stamp_s=now,
                x_m=self._pose[0],
                y_m=self._pose[1],
                theta_rad=self._pose[2],
                left_m=self._wheels[0],
                right_m=self._wheels[1],
                v_mps=v,
                omega_radps=omega,
                battery_v=sip.battery_decivolts / 10.0,
                motors_enabled=sip.motors_enabled,
                stalled=sip.left_stall or sip.right_stall,
                bumpers=sip.bumpers,
                sonar_m=tuple(self._sonar),
            )
            self._last_sip = sip
            self._sip_count += 1
            self._last_sip_clock_s = clock_now
            self._last_sip_s = now
            self._cond.notify_all()

    # ---------------------------------------------------------------------------- handshake

    def _next_reply(self, timeout_s: float) -> proto.RobotPacket | None:
        try:
            return self._replies.get(timeout=timeout_s)
        except queue.Empty:
            return None

    def _drain_replies(self) -> None:
        while True:
            try:
                self._replies.get_nowait()
            except queue.Empty:
                return

    def _handshake(self) -> RobotInfo:
        """SYNC0, SYNC1, SYNC2 with the ARIA recovery rules (notes section 4.1)."""
        step = 0
        missing = 0
        baud_index = 0
        transport = self._transport
        assert transport is not None
        for _ in range(self.sync_attempts):
            self._drain_replies()
            self._send(proto.encode_sync(step))
            deadline = time.monotonic() + self.sync_timeout_s
            reply: proto.RobotPacket | None = None
            while (remaining := deadline - time.monotonic()) > 0:
                reply = self._next_reply(remaining)
                if isinstance(reply, (proto.SyncReply, proto.StandardSip)):
                    break
            if reply is None or not isinstance(reply, (proto.SyncReply, proto.StandardSip)):
                missing += 1
                step = 0
                if missing >= 2 and not transport.is_socket:
                    # Maybe the robot is still at another speed from a previous session.
                    baud_index = (baud_index + 1) % len(BAUD_CYCLE)
                    transport.set_baudrate(BAUD_CYCLE[baud_index])
                    self._send(proto.encode_close())
                    transport.set_baudrate(self.baudrate)
                if missing > 3:
                    self._send(proto.encode_open())  # ARIA: "to dislodge"
                continue
            if isinstance(reply, proto.StandardSip):
                # Already open and streaming from an earlier session: close and restart.
                self._send(proto.encode_close())
                time.sleep(0.2)
                step = 0
                continue
            if reply.sync != step:
                step = 0
                continue
            if step < 2:
                step += 1
                continue
            if not reply.subclass:
                raise DriverInitError(
                    f"{self.url!r} answered SYNC2 without name/class/subclass "
                    "(a loopback or not an ARCOS robot?)"
                )
            return RobotInfo(reply.name, reply.robot_class, reply.subclass.lower())
        raise DriverInitError(
            f"no ARCOS handshake on {self.url!r} after {self.sync_attempts} SYNC packets "
            f"({missing} without reply): is the robot on and the cable in?"
        )

    def _await_motors(self) -> None:
        deadline = time.monotonic() + max(1.0, 2 * self.sync_timeout_s)
        with self._cond:
            while True:
                if self._fault is not None:
                    raise DriverInitError(f"link failed during connect: {self._fault}")
                if self._state is not None and self._state.motors_enabled:
                    return
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._cond.wait(min(remaining, 0.05))
        if self._state is None:
            raise DriverInitError(f"robot on {self.url!r} sent no SIP after OPEN")
        if self.estop_pressed:
            raise DriverInitError("motors did not enable: the e-stop button is pressed")
        raise DriverInitError("motors did not enable after ENABLE 1 (motor power switch off?)")

    def _await_config(self, timeout_s: float) -> None:
        """Wait for the CONFIGpac (re-requested every 0.3 s, as ARIA does).

        Raises `DriverInitError` if it cannot be parsed; a robot that sends none within
        `timeout_s` is driven on the subclass limits (logged).
        """
        deadline = time.monotonic() + timeout_s
        retry = time.monotonic() + CONFIG_RETRY_S
        while True:
            error = self._config_error
            if error is not None:
                raise DriverInitError(
                    f"robot on {self.url!r} sent a CONFIGpac that cannot be parsed: {error}"
                ) from error
            now = time.monotonic()
            if self.config is not None or now >= deadline:
                return
            if now >= retry:
                self._send(proto.encode_config())
                retry = now + CONFIG_RETRY_S
            time.sleep(0.01)

    def _apply_config(self) -> None:
        """Limits, keep-alive and link timeout from the CONFIGpac; SETA/SETRA if asked; log."""
        params = self.params
        assert params is not None
        config = self.config
        self.limits = motion_limits(
            params,
            config,
            max_speed_mps=self.max_speed_mps,
            max_turn_rate_radps=self.max_turn_rate_radps,
            accel_mps2=self.accel_mps2,
            turn_accel_radps2=self.turn_accel_radps2,
        )
        if config is None:
            log.warning(
                "robot on %s sent no CONFIGpac within %.1f s: using the %s limits",
                self.url,
                CONFIG_TIMEOUT_S,
                params.subclass,
            )
        else:
            log.info("robot on %s reports %s", self.url, describe_config(config))
            if config.trans_vel_max == 0 or config.rot_vel_max == 0:
                log.warning("robot on %s reports a maximum of 0: ignored (unknown)", self.url)
        watchdog_ms = config.watchdog_ms if config is not None else None
        if watchdog_ms:
            self._keepalive_period_s = min(self.keepalive_s, watchdog_ms / 4000.0)
        self._link_timeout_s = max(self.link_timeout_s, 3.0 * self.sip_cycle_s)
        lim = self.limits
        if self.accel_mps2 is not None and lim.accel_mps2 is not None:
            self._send(proto.encode_seta(round(lim.accel_mps2 * 1000.0)))
        if self.turn_accel_radps2 is not None and lim.turn_accel_radps2 is not None:
            self._send(proto.encode_setra(round(math.degrees(lim.turn_accel_radps2))))
        log.info(
            "command limits %.3f m/s, %.1f deg/s; keep-alive every %.2f s; SIP cycle %.3f s",
            lim.max_speed_mps,
            math.degrees(lim.max_turn_rate_radps),
            self._keepalive_period_s,
            self.sip_cycle_s,
        )


# -------------------------------------------------------------------------------- signals


@contextlib.contextmanager
def signal_handlers(
    robots: Iterable[P3atRobot] = (),
    signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM),
) -> Iterator[None]:
    """Context manager form of `install_signal_handlers` (restores the old handlers)."""
    restore = install_signal_handlers(robots, signals)
    try:
        yield
    finally:
        restore()


def install_signal_handlers(
    robots: Iterable[P3atRobot] = (),
    signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM),
) -> Callable[[], None]:
    """Make SIGINT/SIGTERM stop the robots at once and unwind (so `close()` runs).

    The handler sends VEL 0 + RVEL 0 to each robot immediately, then raises
    `KeyboardInterrupt` (SIGINT) or `SystemExit(128 + signum)` so that context managers and
    `finally` blocks disable the motors and CLOSE. Call from the main thread (CLI use).

    Returns
    -------
    Callable[[], None]
        Restores the previous handlers.
    """
    targets = list(robots)
    previous: dict[int, object] = {}

    def handler(signum: int, frame: FrameType | None) -> None:
        for robot in targets:
            with contextlib.suppress(Exception):
                robot.stop()
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise SystemExit(128 + signum)

    for signum in signals:
        previous[signum] = signal.signal(signum, handler)

    def restore() -> None:
        for signum, old in previous.items():
            signal.signal(signum, old)  # type: ignore[arg-type]

    return restore
