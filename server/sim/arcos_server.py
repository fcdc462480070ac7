"""`ArcosServer`: the robot side of ARCOS for a `SimRobotModel`, over a pty and over TCP.

The real driver connects to it exactly as to a P3-AT: open the pty slave path (a serial
device for pyserial) or ``socket://127.0.0.1:PORT``. Behaviour follows the real robot (and
differs from the vendor simulator where that one is lax, see the protocol notes section 10):

* SYNC0/SYNC1 are echoed, SYNC2 answers name, class and subclass; out-of-sequence SYNCs are
  accepted; OPEN starts a Standard SIP every `sip_period_s` of *simulated* time;
* ENABLE, VEL, RVEL/ROTATE, VEL2, STOP, E_STOP, SETV, SETRV, SETA, SETRA, SETO, SONAR,
  CONFIG, ENCODER, BATTEST, PULSE and CLOSE are served; motion needs the motors enabled;
* a watchdog stops the robot after `watchdog_s` of simulated silence and, like the real
  robot, resumes the last motion command when communication comes back;
* SIP type 0x33 while moving, 0x32 at rest; XPOS/YPOS 15 bits wrapping, THPOS 0..4095.

Time: `clock_fn()` gives simulated seconds (default: wall time x `time_scale`); a physics
thread steps the model in fixed `physics_dt_s` steps up to the clock (deterministic dt) and
polls `time_scale` times faster than real time.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import math
import os
import select
import socket
import threading
import time
import tty
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Self, TypeVar

from core.types import Pose2D
from server.drivers.p3at import protocol as proto
from server.drivers.p3at.params import RobotParams, params_for_subclass
from server.sim.arcos_config import sim_config_packet
from server.sim.robot_model import ModelState, SimRobotModel

log = logging.getLogger(__name__)

RangeFn = Callable[[float, float, float, float], float]
_L = TypeVar("_L", bound="_Link")


@dataclass(frozen=True, slots=True)
class Received:
    """One command the simulated robot received: simulated and wall (monotonic) arrival time."""

    t_s: float
    command: proto.ClientCommand
    link: str
    wall_s: float = 0.0


class _Link:
    """One byte pipe to a client (pty master or TCP connection)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.severed = False
        self.closed = False
        self.dropped_writes = 0
        self.rx_bytes = 0  # read from the client so far
        self.parser = proto.CommandParser()

    def send(self, data: bytes) -> None:
        if self.severed or self.closed:
            return
        try:
            self._write(data)
        except (BlockingIOError, InterruptedError, TimeoutError):
            self.dropped_writes += 1
        except OSError:
            self.dropped_writes += 1
            self.closed = True

    def _write(self, data: bytes) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self.closed = True


class _PtyLink(_Link):
    def __init__(self, master: int, slave: int, path: str) -> None:
        super().__init__(f"pty:{path}")
        self.master = master
        self.slave = slave
        self.path = path

    def _write(self, data: bytes) -> None:
        n = os.write(self.master, data)
        if n < len(data):
            self.dropped_writes += 1

    def close(self) -> None:
        super().close()
        for fd in (self.master, self.slave):
            with contextlib.suppress(OSError):
                os.close(fd)


class _TcpLink(_Link):
    def __init__(self, conn: socket.socket, peer: str) -> None:
        super().__init__(f"tcp:{peer}")
        self.conn = conn

    def _write(self, data: bytes) -> None:
        self.conn.sendall(data)

    def close(self) -> None:
        super().close()
        with contextlib.suppress(OSError):
            self.conn.close()


class ArcosServer:
    """The simulated P3-AT's controller: ARCOS over a pseudo-terminal and/or TCP.

    Parameters
    ----------
    model:
        The kinematic model the server drives (owned by the server's lock once started).
    clock_fn:
        Simulated seconds, monotonic (e.g. `SimClock.now`); default wall time x `time_scale`.
    time_scale:
        Simulated seconds per wall second (the physics thread polls accordingly).
    range_fn:
        ``(x_m, y_m, bearing_rad, max_range_m) -> range_m`` for sonar, bearing CCW in the
        world frame; default the model's ``world.range_at`` if it has one, else max range.
    name, robot_class, subclass:
        The SYNC2 identification (subclass must be a known P3-AT subclass).
    sip_period_s, watchdog_s, physics_dt_s:
        Simulated seconds between SIPs (<= 0.255: the CONFIGpac's SipCycle is one byte of
        ms), of silence before the watchdog stops the robot, and per physics step.
    battery_v:
        Reported battery voltage (V).
    sonar_max_range_m:
        Range reported when nothing is hit (P3-AT: 5 m).
    sonar_per_sip:
        New sonar readings per SIP, cycling through the ring like the real robot (AMRISim
        sends all 16 every time).
    """

    def __init__(
        self,
        model: SimRobotModel,
        *,
        clock_fn: Callable[[], float] | None = None,
        time_scale: float = 1.0,
        range_fn: RangeFn | None = None,
        name: str = "RetraceSim",
        robot_class: str = "Pioneer",
        subclass: str = "p3at",
        sip_period_s: float = 0.1,
        watchdog_s: float = 2.0,
        physics_dt_s: float = 0.01,
        battery_v: float = 13.0,
        sonar_max_range_m: float = 5.0,
        sonar_per_sip: int = 4,
    ) -> None:
        if not (time_scale > 0 and math.isfinite(time_scale)):
            raise ValueError(f"time_scale must be positive, got {time_scale}")
        if not (0 < physics_dt_s <= sip_period_s):
            raise ValueError("need 0 < physics_dt_s <= sip_period_s")
        if not (sip_period_s <= 0.255 and 0 <= watchdog_s <= 65.535):
            raise ValueError("the CONFIGpac carries SipCycle <= 255 ms and Watchdog <= 65535 ms")
        self.model = model
        self.time_scale = float(time_scale)
        if clock_fn is None:
            origin = time.monotonic()
            scale = self.time_scale

            def clock_fn() -> float:
                return (time.monotonic() - origin) * scale

        self.clock_fn: Callable[[], float] = clock_fn
        world = getattr(model, "world", None)
        if range_fn is None and world is not None and hasattr(world, "range_at"):
            range_fn = world.range_at
        self.range_fn = range_fn
        self.name = name
        self.robot_class = robot_class
        self.subclass = subclass
        self.params: RobotParams = params_for_subclass(subclass)
        self.sip_period_s = sip_period_s
        self.watchdog_s = watchdog_s
        self.physics_dt_s = physics_dt_s
        self.battery_v = battery_v
        self.sonar_max_range_m = sonar_max_range_m

        self._lock = threading.RLock()
        self._links: list[_Link] = []
        self._active: _Link | None = None
        self._threads: list[threading.Thread] = []
        self._stopping = threading.Event()
        self._listener: socket.socket | None = None
        self._received: deque[Received] = deque(maxlen=50_000)
        self._t = float(self.clock_fn())
        self._next_sip = self._t
        self._bumps = 0  # STALL+BUMPERS bits seen since the last SIP
        self._last_rx = self._t
        self.conn_state = "idle"  # idle | sync0 | sync1 | ready | open
        self.motors_enabled = False
        self.sonar_on = True
        self.encoder_mode = 0
        self.battery_override_dv = 0
        self.watchdog_tripped = False
        self.watchdog_trips = 0
        self.sips_sent = 0
        self._setpoint: tuple[str, float, float] = ("vw", 0.0, 0.0)
        self.ticks_mm = 128.0
        self.sonar_per_sip = sonar_per_sip
        self._next_sonar = 0

    # ---------------------------------------------------------------------------- lifecycle

    def __enter__(self) -> Self:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def start(self) -> None:
        """Start the physics thread (idempotent)."""
        if any(t.name == "arcos-physics" for t in self._threads):
            return
        self._stopping.clear()
        with self._lock:
            self._t = float(self.clock_fn())
            self._next_sip = self._t
            self._last_rx = self._t
        self._spawn("arcos-physics", self._physics_loop)

    def stop(self) -> None:
        """Stop every thread and close every link (idempotent)."""
        self._stopping.set()
        if self._listener is not None:
            with contextlib.suppress(OSError):
                self._listener.close()
            self._listener = None
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=2.0)
        self._threads.clear()
        with self._lock:
            for link in self._links:
                link.close()
            self._links.clear()
            self._active = None

    def open_pty(self) -> str:
        """Create a pseudo-terminal; returns the slave device path for pyserial."""
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        path = os.ttyname(slave)
        link = _PtyLink(master, slave, path)
        with self._lock:
            self._links.append(link)
        self._spawn(f"arcos-pty {path}", _bind(self._pty_loop, link))
        return path

    def serve_tcp(self, host: str = "127.0.0.1", port: int = 0) -> int:
        """Listen on TCP (port 0 -> ephemeral); returns the port. One client at a time."""
        if self._listener is not None:
            return int(self._listener.getsockname()[1])
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((host, port))
        listener.listen(2)
        listener.settimeout(0.1)
        self._listener = listener
        self._spawn("arcos-tcp-accept", lambda: self._accept_loop(listener))
        return int(listener.getsockname()[1])

    @property
    def tcp_url(self) -> str:
        if self._listener is None:
            raise RuntimeError("serve_tcp() has not been called")
        host, port = self._listener.getsockname()[:2]
        return f"socket://{host}:{port}"

    def sever(self) -> None:
        """Pull the cable: every current link goes silent both ways (robot keeps running)."""
        with self._lock:
            for link in self._links:
                link.severed = True

    def restore(self) -> None:
        """Plug the cable back in (links severed by `sever()` carry data again)."""
        with self._lock:
            for link in self._links:
                link.severed = False

    # ------------------------------------------------------------------------- read-outs

    @property
    def sim_time_s(self) -> float:
        return self._t

    def received(self) -> list[Received]:
        """Every command received so far (oldest first)."""
        with self._lock:
            return list(self._received)

    def truth(self) -> Pose2D:
        """Ground-truth pose of the simulated robot."""
        return self.model.truth

    def reset_pose(
        self, pose: Pose2D, *, reset_odometry: bool = False, odometry: Pose2D | None = None
    ) -> None:
        """Move the robot, at rest (thread-safe): see `SimRobotModel.reset`."""
        with self._lock:
            self.model.reset(pose, reset_odometry=reset_odometry, odometry=odometry)
            self._setpoint = ("vw", 0.0, 0.0)

    def drain(self, *, sent_bytes: int | None = None, timeout_s: float = 0.05) -> None:
        """Handle every byte the clients have sent so far, now (thread-safe).

        Lockstep calls this before advancing time, so a command sent before a step acts
        from that step on, however late the reader thread would have picked it up: sped-up
        simulated time must not turn a few milliseconds of thread scheduling into a second
        of driving on a stale command. `sent_bytes` is what the client says it has written
        on its connection (the newest link): the bytes still on their way (a TCP stack
        holding a small write back) are waited for, up to `timeout_s` of wall time.
        """
        with self._lock:
            for link in list(self._links):
                if link.closed:
                    continue
                try:
                    data = _read_nonblocking(link)
                except OSError:
                    continue  # the reader thread sees the same error and closes the link
                if data:
                    self._take_bytes(link, data)
            open_links = [link for link in self._links if not link.closed]
            if sent_bytes is None or not open_links:
                return
            link = open_links[-1]
            deadline = time.monotonic() + timeout_s
            while link.rx_bytes < sent_bytes and time.monotonic() < deadline:
                try:
                    data = _read_nonblocking(link, wait_s=deadline - time.monotonic())
                except OSError:
                    return
                if data:
                    self._take_bytes(link, data)
                elif data == b"":
                    return  # the client went away

    def _take_bytes(self, link: _Link, data: bytes) -> None:
        link.rx_bytes += len(data)
        self._on_bytes(link, data)

    def skip_to(self, t_s: float) -> None:
        """Move the server's time to `t_s` without stepping the physics (the robot must be
        at rest): the next status packet is due one cycle later, and the watchdog counts
        from there. For a script that restarts simulated time on a round number
        (`SimHardware.scripted`)."""
        with self._lock:
            self._t = float(t_s)
            self._last_rx = self._t
            self._next_sip = self._t + self.sip_period_s

    def advance_to(self, t_s: float) -> None:
        """Step the physics up to simulated time `t_s` (used by the thread; or manually)."""
        with self._lock:
            dt = self.physics_dt_s
            while self._t + dt <= t_s + 1e-12:
                self._bumps |= stall_bumper_bits(self.model.step(dt))
                self._t += dt
                if self.conn_state == "open":
                    if not self.watchdog_tripped and self._t - self._last_rx > self.watchdog_s:
                        self._trip_watchdog()
                    if self._t + 1e-9 >= self._next_sip:
                        self._emit_sip()
                        self._next_sip += self.sip_period_s
                        if self._next_sip < self._t:
                            self._next_sip = self._t + self.sip_period_s
                else:
                    self._next_sip = self._t + self.sip_period_s

    # ---------------------------------------------------------------------------- threads

    def _spawn(self, name: str, target: Callable[[], None]) -> None:
        thread = threading.Thread(target=target, name=name, daemon=True)
        self._threads.append(thread)
        thread.start()

    def _physics_loop(self) -> None:
        wall_dt = max(0.001, self.physics_dt_s / self.time_scale)
        while not self._stopping.wait(wall_dt):
            try:
                self.advance_to(float(self.clock_fn()))
            except Exception:
                log.exception("simulated robot physics failed")

    def _pump(self, link: _Link, fd: int | socket.socket) -> bytes | None:
        """Wait up to 50 ms for bytes on `link`, then read and handle them as one step under
        the lock (see `drain`). Returns what was read: None if nothing, b"" if the TCP peer
        closed."""
        if not select.select([fd], [], [], 0.05)[0]:
            return None
        with self._lock:
            data = _read_nonblocking(link)
            if data:
                self._take_bytes(link, data)
        return data

    def _pty_loop(self, link: _PtyLink) -> None:
        while not self._stopping.is_set() and not link.closed:
            try:
                self._pump(link, link.master)
            except OSError as error:
                if error.errno == errno.EIO:  # no slave open right now
                    time.sleep(0.02)
                    continue
                return

    def _accept_loop(self, listener: socket.socket) -> None:
        while not self._stopping.is_set():
            try:
                conn, peer = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            conn.settimeout(0.5)
            link = _TcpLink(conn, f"{peer[0]}:{peer[1]}")
            with self._lock:
                for old in [lk for lk in self._links if isinstance(lk, _TcpLink)]:
                    old.close()
                    self._links.remove(old)
                self._links.append(link)
            self._spawn(f"arcos-tcp {link.name}", _bind(self._tcp_loop, link))

    def _tcp_loop(self, link: _TcpLink) -> None:
        while not self._stopping.is_set() and not link.closed:
            try:
                data = self._pump(link, link.conn)
            except OSError:
                break
            if data == b"":
                break  # the client went away: like a pulled cable, the watchdog acts
        with self._lock:
            link.close()
            if link in self._links:
                self._links.remove(link)
            if self._active is link:
                self._active = None

    # --------------------------------------------------------------------------- protocol

    def _on_bytes(self, link: _Link, data: bytes) -> None:
        if link.severed:
            return
        link.parser.feed(data)
        with self._lock:
            now = float(self.clock_fn())
            if now > self._t:
                self.advance_to(now)
            for command in link.parser.commands():
                self._received.append(Received(self._t, command, link.name, time.monotonic()))
                self._last_rx = self._t
                self._active = link
                if self.watchdog_tripped:
                    self._resume_after_watchdog()
                try:
                    self._handle(link, command)
                except proto.P3atRemoteProtocolError as error:
                    log.warning("simulated robot ignored %s: %s", command, error)

    def _handle(self, link: _Link, cmd: proto.ClientCommand) -> None:
        c = cmd.command
        if self.conn_state != "open":
            if c == proto.SYNC0:
                self.conn_state = "sync0"
                link.send(proto.encode_sync_reply(proto.SyncReply(0)))
            elif c == proto.SYNC1 and self.conn_state == "ready":
                self.conn_state = "open"  # OPEN
                self._next_sip = self._t + self.sip_period_s
            elif c == proto.SYNC1:
                self.conn_state = "sync1"
                link.send(proto.encode_sync_reply(proto.SyncReply(1)))
            elif c == proto.SYNC2 and self.conn_state in ("sync0", "sync1"):
                self.conn_state = "ready"
                reply = proto.SyncReply(2, self.name, self.robot_class, self.subclass)
                link.send(proto.encode_sync_reply(reply))
            return
        m = self.model
        if c == proto.Command.CLOSE:
            m.stop()
            self._setpoint = ("vw", 0.0, 0.0)
            self.motors_enabled = False
            self.conn_state = "idle"
            self.encoder_mode = 0
            m.reset_limits()
        elif c == proto.Command.ENABLE:
            self.motors_enabled = cmd.int_arg != 0
            if not self.motors_enabled:
                m.stop()
                self._setpoint = ("vw", 0.0, 0.0)
        elif c == proto.Command.VEL:
            w = self._setpoint[2] if self._setpoint[0] == "vw" else 0.0
            self._set_motion(("vw", cmd.int_arg / 1000.0, w))
        elif c in (proto.Command.RVEL, proto.Command.ROTATE):
            v = self._setpoint[1] if self._setpoint[0] == "vw" else 0.0
            self._set_motion(("vw", v, math.radians(cmd.int_arg)))
        elif c == proto.Command.VEL2:
            left, right = proto.decode_vel2_word(cmd.int_arg)
            div = self.params.vel2_divisor / 1000.0
            self._set_motion(("wheels", left * div, right * div))
        elif c == proto.Command.STOP:
            self._set_motion(("vw", 0.0, 0.0))
        elif c == proto.Command.E_STOP:
            m.estop()
            self._setpoint = ("vw", 0.0, 0.0)
        elif c == proto.Command.SETV:
            m.set_max_speed(cmd.int_arg / 1000.0)
        elif c == proto.Command.SETRV:
            m.set_max_turn_rate(math.radians(cmd.int_arg))
        elif c == proto.Command.SETA:
            m.set_accel(cmd.int_arg / 1000.0)
        elif c == proto.Command.SETRA:
            m.set_rot_accel(math.radians(cmd.int_arg))
        elif c == proto.Command.SETO:
            m.reset_odometry()
        elif c == proto.Command.SONAR:
            self.sonar_on = cmd.int_arg != 0
        elif c == proto.Command.CONFIG:
            link.send(self._config_packet())
        elif c == proto.Command.ENCODER:
            self.encoder_mode = cmd.int_arg
        elif c == proto.Command.BATTEST:
            self.battery_override_dv = max(0, cmd.int_arg)
        # PULSE, OPEN while open and everything else: no action (watchdog already reset).

    def _set_motion(self, setpoint: tuple[str, float, float]) -> None:
        if not self.motors_enabled:
            return
        self._setpoint = setpoint
        self._apply_setpoint()

    def _apply_setpoint(self) -> None:
        kind, a, b = self._setpoint
        if kind == "wheels":
            self.model.command_wheels(a, b)
        else:
            self.model.command(a, b)

    def _trip_watchdog(self) -> None:
        self.watchdog_tripped = True
        self.watchdog_trips += 1
        self.model.stop()
        log.info("simulated robot watchdog: no command for %.1f s, stopping", self.watchdog_s)

    def _resume_after_watchdog(self) -> None:
        # Like the real robot: motion resumes when communication is restored.
        self.watchdog_tripped = False
        if self.motors_enabled:
            self._apply_setpoint()

    # ------------------------------------------------------------------------------ SIPs

    def build_sip(self) -> proto.StandardSip:
        """The Standard SIP for the current model state (robot units)."""
        p = self.params
        s = self.model.state
        x_units = round(s.odometry.x_m * 1000.0 / p.dist_conv_mm)
        y_units = round(s.odometry.y_m * 1000.0 / p.dist_conv_mm)
        th_units = round(s.odometry.theta_rad / p.angle_conv_rad) % 4096
        moving = abs(s.v_mps) > 1e-4 or abs(s.omega_radps) > 1e-4
        battery_dv = self.battery_override_dv or round(self.battery_v * 10.0)
        flags = (proto.FLAG_MOTORS_ENABLED if self.motors_enabled else 0) | (
            proto.FLAG_SONAR_ARRAYS if self.sonar_on else 0
        )
        return proto.StandardSip(
            type=proto.SIP_MOVING if moving else proto.SIP_STOPPED,
            xpos=x_units & 0x7FFF,
            ypos=y_units & 0x7FFF,
            thpos=th_units,
            left_vel=_clamp16(s.left_mps * 1000.0 / p.vel_conv),
            right_vel=_clamp16(s.right_mps * 1000.0 / p.vel_conv),
            battery_dv=min(255, battery_dv),
            stall_bumpers=self._bumps | stall_bumper_bits(s),
            control=0,
            flags=flags,
            compass=0,
            sonar=self._sonar_readings() if self.sonar_on else (),
            grip_state=0,
            anport=0,
            analog=0,
            digin=0xFF,
            digout=0xFF,
            battery_x10=battery_dv,
            charge_state=0,
            rotvel=_clamp16(math.degrees(s.omega_radps) * 10.0),
            fault_flags=0,
            latvel=0,
            temperature=-127,
            state_of_charge=0,
        )

    def _sonar_readings(self) -> tuple[proto.SonarReading, ...]:
        p = self.params
        pose = self.model.truth
        c, s = math.cos(pose.theta_rad), math.sin(pose.theta_rad)
        out = []
        n = len(p.sonar)
        for k in range(min(self.sonar_per_sip, n)):
            i = (self._next_sonar + k) % n
            sonar = p.sonar[i]
            x = pose.x_m + c * sonar.x_m - s * sonar.y_m
            y = pose.y_m + s * sonar.x_m + c * sonar.y_m
            r = self.sonar_max_range_m
            if self.range_fn is not None:
                r = float(self.range_fn(x, y, pose.theta_rad + sonar.angle_rad, r))
            r = min(max(r, 0.0), self.sonar_max_range_m) if math.isfinite(r) else r
            mm = round((r if math.isfinite(r) else self.sonar_max_range_m) * 1000 / p.range_conv)
            out.append(proto.SonarReading(i, min(mm, 0xFFFF)))
        self._next_sonar = (self._next_sonar + self.sonar_per_sip) % n
        return tuple(out)

    def _emit_sip(self) -> None:
        link = self._active
        if link is None:
            return
        data = proto.encode_standard_sip(self.build_sip())
        self._bumps = 0  # contacts and stalls since the last SIP were reported in this one
        if self.encoder_mode:
            left, right = self.model.wheel_distances
            ticks_per_m = 1000.0 * self.ticks_mm
            data += proto.encode_encoder_packet(
                proto.EncoderPacket(round(left * ticks_per_m), round(right * ticks_per_m))
            )
            if self.encoder_mode == 1:
                self.encoder_mode = 0
        link.send(data)
        self.sips_sent += 1

    def build_config(self) -> proto.ConfigPacket:
        """The CONFIGpac for the model's current limits (every field, see `arcos_config`)."""
        return sim_config_packet(
            self.model.limits,
            name=self.name,
            robot_class=self.robot_class,
            subclass=self.subclass,
            sip_period_s=self.sip_period_s,
            watchdog_s=self.watchdog_s,
            ticks_mm=self.ticks_mm,
            sonar_count=len(self.params.sonar),
            sonar_per_sip=self.sonar_per_sip,
        )

    def _config_packet(self) -> bytes:
        return proto.encode_config_packet(self.build_config())


def _read_nonblocking(link: _Link, wait_s: float = 0.0) -> bytes | None:
    """What `link` has buffered (waiting up to `wait_s` for something): None if nothing,
    b"" if the peer closed (TCP)."""
    # poll first: a socket with a timeout waits up to that long inside recv, whatever the
    # flags, before it tries to read
    if isinstance(link, _PtyLink):
        fd: int | socket.socket = link.master
    elif isinstance(link, _TcpLink):
        fd = link.conn
    else:
        return None
    try:
        if not select.select([fd], [], [], max(wait_s, 0.0))[0]:
            return None
        if isinstance(link, _PtyLink):
            return os.read(link.master, 4096) or None
        return link.conn.recv(4096)
    except (BlockingIOError, InterruptedError):
        return None


def _bind(fn: Callable[[_L], None], link: _L) -> Callable[[], None]:
    def run() -> None:
        fn(link)

    return run


def _clamp16(value: float) -> int:
    return max(-32767, min(32767, round(value)))


def stall_bumper_bits(state: ModelState) -> int:
    """The SIP's STALL+BUMPERS word for a model state: bits 0 / 8 the left / right wheel
    stall, bits 1-7 the rear and 9-15 the front bumper segments (ARIA's numbering)."""
    bits = 0x0101 if state.stalled else 0
    contact = state.contact
    if contact is not None:
        bits |= 1 << ((9 if contact.front else 1) + contact.segment)
    return bits
