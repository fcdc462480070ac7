"""Contract suite: the real `P3atRobot` against the simulated P3-AT on a pty and on TCP.

The simulated robot runs 5x faster than real time (SIP every 20 ms wall); the driver's own
link timeouts stay on the wall clock, exactly as against a real robot.
"""

from __future__ import annotations

import itertools
import logging
import math
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import astuple, dataclass

import pytest
import serial

from core.types import Pose2D
from server.drivers.base import Robot, RobotState
from server.drivers.errors import DriverError, DriverInitError, LinkLost
from server.drivers.p3at import protocol as proto
from server.drivers.p3at.driver import P3atRobot
from server.drivers.p3at.limits import MotionLimits
from server.drivers.p3at.protocol import encode_open, encode_sync
from server.sim.arcos_server import ArcosServer
from server.sim.robot_model import ModelLimits, SimRobotModel

#: Latencies and rates on the wall clock: `make test` runs these alone.
pytestmark = pytest.mark.serial

TIME_SCALE = 5.0


@dataclass
class Sim:
    server: ArcosServer
    model: SimRobotModel
    url: str

    def robot(self, **kwargs: object) -> P3atRobot:
        return P3atRobot(self.url, close_delay_s=0.02, **kwargs)  # type: ignore[arg-type]

    def command_names(self) -> list[str]:
        return [r.command.name for r in self.server.received()]


def make_sim(
    link: str,
    *,
    limits: ModelLimits | None = None,
    server_cls: type[ArcosServer] = ArcosServer,
    **server_kwargs: object,
) -> Sim:
    model = SimRobotModel(seed=3, limits=limits)
    server_kwargs.setdefault("time_scale", TIME_SCALE)
    server = server_cls(model, **server_kwargs)  # type: ignore[arg-type]
    url = server.open_pty() if link == "pty" else f"socket://127.0.0.1:{server.serve_tcp()}"
    server.start()
    return Sim(server, model, url)


@pytest.fixture(params=["pty", "tcp"])
def sim(request: pytest.FixtureRequest) -> Iterator[Sim]:
    s = make_sim(request.param)
    try:
        yield s
    finally:
        s.server.stop()


def wait_until(cond: Callable[[], bool], timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.005)


def settle(robot: P3atRobot, sim: Sim) -> RobotState:
    """Wait until the robot is at rest and a SIP reports it."""
    wait_until(lambda: not sim.model.moving)
    deadline = time.monotonic() + 5.0
    state = robot.state()
    still = 0
    while still < 2:  # SIPs already in the pipe may predate the stop (heavy load)
        assert time.monotonic() < deadline, "robot never reported rest"
        state = robot.wait_for_state(newer_than=state.stamp_s)
        still = still + 1 if state.v_mps == 0.0 and state.omega_radps == 0.0 else 0
    return state


def test_handshake_identifies_and_enables(sim: Sim, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="server.drivers.p3at.driver")
    with sim.robot() as robot:
        assert isinstance(robot, Robot)
        assert robot.info is not None
        assert (robot.info.name, robot.info.robot_class, robot.info.subclass) == (
            "RetraceSim",
            "Pioneer",
            "p3at",
        )
        assert robot.params is not None and robot.params.dist_conv_mm == 0.465
        # The whole CONFIGpac, and the limits taken from it.
        config = robot.config
        assert config is not None and config.field_count == 67
        assert (config.watchdog_ms, config.sip_cycle_ms) == (2000, 100)
        assert (config.trans_vel_max, config.rot_vel_max) == (750, 100)
        assert (config.trans_accel, config.trans_decel) == (300, 600)
        assert robot.limits is not None
        assert astuple(robot.limits) == pytest.approx(
            (0.75, math.radians(100), 0.3, 0.6, math.radians(100), math.radians(100))
        )
        assert robot.sip_cycle_s == 0.1 and robot.keepalive_period_s == 0.2
        reported = [r.getMessage() for r in caplog.records if "reports" in r.getMessage()]
        assert len(reported) == 1
        assert "TransVelMax 750 mm/s (top 1200), RotVelMax 100 deg/s (top 300)" in reported[0]
        assert "SipCycle 100 ms, Watchdog 2000 ms" in reported[0]
        state = robot.wait_for_state()
        assert state.motors_enabled and state.battery_v == pytest.approx(13.0)
        for _ in range(4):  # four new readings per SIP
            state = robot.wait_for_state(newer_than=state.stamp_s)
        assert len(state.sonar_m) == 16 and all(r == pytest.approx(5.0) for r in state.sonar_m)
        assert sim.command_names()[:3] == ["PULSE", "OPEN", "CLOSE"]  # = SYNC0, SYNC1, SYNC2
        assert sim.server.motors_enabled and sim.server.conn_state == "open"


def test_drive_forward_one_metre_odometry_within_2_percent(sim: Sim) -> None:
    with sim.robot() as robot:
        start = robot.wait_for_state()
        truth0 = sim.model.truth
        robot.set_velocity(0.5, 0.0)
        wait_until(lambda: robot.state().x_m - start.x_m >= 1.0)
        robot.stop()
        end = settle(robot, sim)
    truth1 = sim.model.truth
    travelled = math.hypot(truth1.x_m - truth0.x_m, truth1.y_m - truth0.y_m)
    odom = math.hypot(end.x_m - start.x_m, end.y_m - start.y_m)
    assert travelled >= 1.0
    assert odom == pytest.approx(travelled, rel=0.02)
    for wheel in (end.left_m - start.left_m, end.right_m - start.right_m):
        assert wheel == pytest.approx(travelled, rel=0.02)
    assert abs(end.theta_rad - start.theta_rad) < math.radians(1.0)


def test_turn_ninety_degrees_odometry_within_2_percent(sim: Sim) -> None:
    with sim.robot() as robot:
        start = robot.wait_for_state()
        truth0 = sim.model.truth
        robot.set_velocity(0.0, 0.8)
        wait_until(lambda: robot.state().theta_rad - start.theta_rad >= math.pi / 2)
        robot.stop()
        end = settle(robot, sim)
    truth1 = sim.model.truth
    turned = math.remainder(truth1.theta_rad - truth0.theta_rad, 2 * math.pi)
    assert turned >= math.radians(89.0)
    assert end.theta_rad - start.theta_rad == pytest.approx(turned, rel=0.02)
    assert robot.params is not None
    wheel_turn = (end.right_m - start.right_m - end.left_m + start.left_m) / (
        robot.params.effective_track_m
    )
    assert wheel_turn == pytest.approx(turned, rel=0.02)
    assert math.hypot(end.x_m - start.x_m, end.y_m - start.y_m) < 0.01


def test_keepalive_holds_the_watchdog_off_without_new_commands(sim: Sim) -> None:
    with sim.robot() as robot:
        robot.set_velocity(0.3, 0.0)
        t0 = sim.server.sim_time_s
        wait_until(lambda: sim.server.sim_time_s - t0 > 4.0)  # twice the watchdog time
        assert sim.server.watchdog_trips == 0
        assert sim.model.velocity[0] == pytest.approx(0.3)
        # The driver re-sends at least every 500 ms of wall time (the robot's watchdog is
        # 2 s; under heavy machine load the simulated gap can stretch, the wall one not).
        stamps = [r.wall_s for r in sim.server.received() if r.t_s >= t0]
        assert max(b - a for a, b in itertools.pairwise(stamps)) < 0.5


def test_killed_link_mid_drive_leaves_the_robot_stopped(sim: Sim) -> None:
    robot = sim.robot()
    robot.open()
    try:
        robot.set_velocity(0.4, 0.0)
        wait_until(lambda: sim.model.velocity[0] > 0.35)
        sim.server.sever()
        cut = time.monotonic()
        with pytest.raises(LinkLost) as lost:
            wait_until_raises(robot.state, LinkLost, timeout_s=2.0)
        detected = time.monotonic() - cut
        # The driver waits out its whole 0.5 s timeout after the last SIP, then notices
        # within a few polls (the message rounds to 10 ms). Seen from the cut that is off by
        # when the last SIP came: up to one 100 ms SIP period after the cut (one was on its
        # way), or earlier when a loaded machine delayed the simulated robot's sending; so
        # the cut bounds it from above only.
        said = re.fullmatch(r"no SIP from .* for ([0-9.]+) s", str(lost.value))
        assert said is not None, lost.value
        silence = float(said.group(1))
        assert 0.5 <= silence < 0.6 and detected <= silence + 0.15
        assert robot.phase == "lost"
        with pytest.raises(LinkLost):
            robot.set_velocity(0.4, 0.0)
        # Nobody stops the robot but its own watchdog (2 s simulated).
        wait_until(lambda: sim.server.watchdog_trips == 1, timeout_s=3.0)
        wait_until(lambda: not sim.model.moving, timeout_s=3.0)
        assert robot.command == (0.0, 0.0)
    finally:
        robot.close()
    assert robot.phase == "closed"


def wait_until_raises(fn: Callable[[], object], exc: type[BaseException], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        fn()  # raises when the condition is reached
        time.sleep(0.005)


def test_reconnect_after_a_lost_link_and_robot_stays_stopped(sim: Sim) -> None:
    robot = sim.robot()
    robot.open()
    try:
        robot.set_velocity(0.3, 0.0)
        wait_until(lambda: sim.model.moving)
        sim.server.sever()
        wait_until(lambda: robot.phase == "lost", timeout_s=2.0)
        sim.server.restore()
        robot.reconnect()
        assert robot.phase == "ready"
        state = robot.wait_for_state(newer_than=robot.state().stamp_s)
        assert state.motors_enabled
        wait_until(lambda: not sim.model.moving)  # the resumed command was replaced by 0
        robot.set_velocity(0.2, 0.0)
        wait_until(lambda: sim.model.velocity[0] > 0.15)
    finally:
        robot.close()


def test_shutdown_sends_stop_disable_close(sim: Sim) -> None:
    with sim.robot() as robot:
        robot.set_velocity(0.3, 0.2)
        wait_until(lambda: sim.model.moving)
    # the driver has written CLOSE; the server reads it on its own thread
    wait_until(lambda: sim.command_names()[-1:] == ["CLOSE"])
    tail = [(r.command.name, r.command.arg) for r in sim.server.received()[-4:]]
    assert tail == [("VEL", 0), ("RVEL", 0), ("ENABLE", 0), ("CLOSE", None)]
    assert sim.server.conn_state == "idle" and not sim.server.motors_enabled
    wait_until(lambda: not sim.model.moving)


def test_shutdown_on_exception_still_stops(sim: Sim) -> None:
    with pytest.raises(RuntimeError, match="boom"), sim.robot() as robot:
        robot.set_velocity(0.3, 0.0)
        wait_until(lambda: sim.model.moving)
        raise RuntimeError("boom")
    wait_until(lambda: sim.command_names()[-1:] == ["CLOSE"])
    names = sim.command_names()
    assert names[-4:] == ["VEL", "RVEL", "ENABLE", "CLOSE"]
    assert sim.server.conn_state == "idle"


def test_estop_halts_at_once(sim: Sim) -> None:
    with sim.robot() as robot:
        robot.set_velocity(0.5, 0.0)
        wait_until(lambda: sim.model.velocity[0] > 0.45)
        robot.estop()
        wait_until(lambda: not sim.model.moving)
        # The robot stopped on its emergency deceleration (the VEL 0 / RVEL 0 that follow
        # E_STOP, so that nothing resumes, do not cancel it).
        assert sim.model.state.estopped
        names = sim.command_names()
        i = names.index("E_STOP")
        assert names[i + 1 : i + 3] == ["VEL", "RVEL"]
        assert robot.command == (0.0, 0.0)


def test_commands_are_clamped_to_the_limits(sim: Sim) -> None:
    with sim.robot(max_speed_mps=0.3, max_turn_rate_dps=20.0) as robot:
        robot.set_velocity(5.0, -3.0)
        assert robot.command == pytest.approx((0.3, -math.radians(20.0)))
        with pytest.raises(ValueError):
            robot.set_velocity(math.nan, 0.0)

        def pairs() -> list[tuple[int, int]]:
            got = [r.command for r in sim.server.received()]
            return [(a.int_arg, b.int_arg) for a, b in itertools.pairwise(got) if a.name == "VEL"]

        wait_until(lambda: (300, -20) in pairs())
        assert all(abs(v) <= 300 and abs(w) <= 20 for v, w in pairs())


def test_odometry_unwraps_xpos_and_thpos() -> None:
    s = make_sim("tcp")
    try:
        # The robot drove before we connected: XPOS is 100 mm below its 15-bit wrap, THPOS
        # just below 4096 (heading -0.1 rad).
        s.server.reset_pose(
            Pose2D(0.0, 0.0, 0.0), odometry=Pose2D(0x7FFF * 0.000465 - 0.1, 0.0, -0.1)
        )
        with s.robot() as robot:
            start = robot.wait_for_state()
            truth0 = s.model.truth
            robot.set_velocity(0.5, 0.0)
            wait_until(lambda: robot.state().x_m - start.x_m >= 0.3)
            robot.set_velocity(0.0, 0.5)
            wait_until(lambda: robot.state().theta_rad - start.theta_rad >= 0.3)
            robot.stop()
            end = settle(robot, s)
        truth1 = s.model.truth
        moved = math.hypot(truth1.x_m - truth0.x_m, truth1.y_m - truth0.y_m)
        assert math.hypot(end.x_m - start.x_m, end.y_m - start.y_m) == pytest.approx(
            moved, rel=0.02
        )
        turned = math.remainder(truth1.theta_rad - truth0.theta_rad, 2 * math.pi)
        assert end.theta_rad - start.theta_rad == pytest.approx(turned, rel=0.02)
        assert end.x_m > 0.3  # connect frame: x forward at connect, whatever THPOS said
    finally:
        s.server.stop()


def test_p3at_sh_uses_millimetre_positions() -> None:
    s = make_sim("tcp", subclass="p3at-sh")
    try:
        with s.robot() as robot:
            assert robot.params is not None and robot.params.dist_conv_mm == 1.0
            start = robot.wait_for_state()
            x0 = s.model.truth.x_m
            robot.set_velocity(0.5, 0.0)
            wait_until(lambda: robot.state().x_m - start.x_m >= 0.5)
            robot.stop()
            end = settle(robot, s)
        assert end.x_m - start.x_m == pytest.approx(s.model.truth.x_m - x0, rel=0.02)
    finally:
        s.server.stop()


def test_unknown_subclass_fails_loudly() -> None:
    s = make_sim("tcp")
    s.server.subclass = "p3dx-sh"
    try:
        with pytest.raises(DriverInitError, match="unknown robot subclass 'p3dx-sh'"):
            s.robot().open()
        assert not s.model.moving
    finally:
        s.server.stop()


def test_loopback_port_is_not_a_robot() -> None:
    with pytest.raises(DriverInitError, match="without name/class/subclass"):
        P3atRobot("loop://", sync_timeout_s=0.2).open()


def test_nothing_listening_is_an_init_error() -> None:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(DriverInitError, match="cannot open robot port"):
        P3atRobot(f"socket://127.0.0.1:{port}").open()


def test_silent_peer_times_out_with_a_clear_error() -> None:
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    accepted: list[socket.socket] = []
    thread = threading.Thread(target=lambda: accepted.append(listener.accept()[0]), daemon=True)
    thread.start()
    try:
        robot = P3atRobot(
            f"socket://127.0.0.1:{listener.getsockname()[1]}", sync_timeout_s=0.05, sync_attempts=4
        )
        with pytest.raises(DriverInitError, match=r"no ARCOS handshake .* after 4 SYNC packets"):
            robot.open()
        assert robot.phase == "closed"
    finally:
        for conn in accepted:
            conn.close()
        listener.close()


def test_robot_already_open_from_an_earlier_session_is_recovered() -> None:
    s = make_sim("tcp")
    try:
        # An earlier host opened the robot and died without CLOSE; SIPs are still flowing.
        stale = serial.serial_for_url(s.url, timeout=1.0)
        for packet in (encode_sync(0), encode_sync(1), encode_sync(2), encode_open()):
            stale.write(packet)
        wait_until(lambda: s.server.conn_state == "open")
        stale.close()
        n_before = len(s.server.received())
        with s.robot() as robot:
            assert robot.phase == "ready"
            names = [r.command.name for r in s.server.received()[n_before:]]
            assert names[0] == "PULSE" and "CLOSE" in names  # SYNC0 met SIPs -> CLOSE, resync
            robot.set_velocity(0.2, 0.0)
            wait_until(lambda: s.model.velocity[0] > 0.15)
    finally:
        s.server.stop()


def test_a_vanished_port_is_reported_at_once(sim: Sim) -> None:
    robot = sim.robot()
    robot.open()
    try:
        robot.set_velocity(0.2, 0.0)
        sim.server.stop()  # the far end closes: TCP reset / pty hang-up
        cut = time.monotonic()
        with pytest.raises(LinkLost, match=r"port .* failed"):
            wait_until_raises(robot.state, LinkLost, timeout_s=2.0)
        assert time.monotonic() - cut < 1.0
        with pytest.raises(LinkLost):
            robot.set_velocity(0.2, 0.0)
    finally:
        robot.close()  # must not raise on a dead port
    with pytest.raises(DriverError, match="not open"):
        robot.state()


def test_small_turn_rates_are_dithered_to_the_right_mean() -> None:
    # RVEL has 1 deg/s resolution; 0.3 deg/s must not round to 0 (the steering law's small
    # corrections would vanish). The command is held by repeating it, as callers do.
    s = make_sim("tcp")
    try:
        with s.robot() as robot:
            robot.set_velocity(0.2, math.radians(0.3))
            n0 = len(s.server.received())
            th0, t0 = s.model.truth.theta_rad, s.server.sim_time_s
            while s.server.sim_time_s - t0 < 6.0:
                robot.set_velocity(0.2, math.radians(0.3))
                time.sleep(0.05)
            th1, t1 = s.model.truth.theta_rad, s.server.sim_time_s
            sent = [r.command.int_arg for r in s.server.received()[n0:] if r.command.name == "RVEL"]
        assert set(sent) <= {0, 1} and len(sent) >= 10
        assert sum(sent) / len(sent) == pytest.approx(0.3, abs=0.1)
        assert math.degrees(th1 - th0) / (t1 - t0) == pytest.approx(0.3, abs=0.1)
    finally:
        s.server.stop()


def test_a_keepalive_resend_repeats_the_last_bytes_and_never_moves_the_setpoint() -> None:
    s = make_sim("tcp")
    try:
        with s.robot() as robot:
            robot.set_velocity(0.2, math.radians(0.3))  # rounds to RVEL 0, residual 0.3
            n0 = len(s.server.received())
            t0 = s.server.sim_time_s
            wait_until(lambda: s.server.sim_time_s - t0 > 3.0)  # keep-alive re-sends only
            sent = [r.command for r in s.server.received()[n0:]]
        rvel = [c.int_arg for c in sent if c.name == "RVEL"]
        vel = [c.int_arg for c in sent if c.name == "VEL"]
        assert len(rvel) >= 5
        assert set(rvel) == {0} and set(vel) == {200}  # the same bytes, never the dither
    finally:
        s.server.stop()


def test_encoder_packets_on_request() -> None:
    s = make_sim("tcp")
    try:
        with s.robot() as robot:
            assert robot.last_encoder is None
            robot.request_encoder_packets()
            robot.set_velocity(0.3, 0.0)
            wait_until(lambda: s.model.wheel_distances[0] > 0.2)
            robot.stop()
            wait_until(lambda: not s.model.moving)
            left, right = s.model.wheel_distances  # at rest: no longer changing
            ticks_per_m = 1000 * s.server.ticks_mm

            def matches() -> bool:
                enc = robot.last_encoder
                return (
                    enc is not None
                    and abs(enc.left_ticks - left * ticks_per_m) <= 1
                    and abs(enc.right_ticks - right * ticks_per_m) <= 1
                )

            wait_until(matches, timeout_s=3.0)
    finally:
        s.server.stop()


def test_commands_are_clamped_to_a_robots_lower_maxima() -> None:
    # A robot whose own TransVelMax / RotVelMax (250 mm/s, 30 deg/s) are below the driver's
    # limits (0.75 m/s, 100 deg/s): the CONFIGpac wins.
    s = make_sim(
        "pty", limits=ModelLimits(max_speed_mps=0.25, max_turn_rate_radps=math.radians(30))
    )
    try:
        with s.robot() as robot:
            assert robot.config is not None
            assert (robot.config.trans_vel_max, robot.config.rot_vel_max) == (250, 30)
            robot.set_velocity(0.6, -1.0)
            assert robot.command == pytest.approx((0.25, -math.radians(30)))
            wait_until(lambda: s.model.velocity[0] > 0.24)
            t0 = s.server.sim_time_s
            wait_until(lambda: s.server.sim_time_s - t0 > 1.0)
            robot.stop()
        sent = [r.command for r in s.server.received()]
        vel = [c.int_arg for c in sent if c.name == "VEL"]
        rvel = [c.int_arg for c in sent if c.name == "RVEL"]
        assert max(vel) == 250 and min(rvel) == -30
    finally:
        s.server.stop()


def test_keepalive_and_link_timeout_follow_the_robots_watchdog_and_sip_cycle() -> None:
    # A robot with a 0.4 s watchdog and a SIP every 0.25 s, in real time: the driver re-sends
    # every 0.1 s (a quarter of the watchdog, below its own 0.2 s), waits three SIP cycles
    # (0.75 s, not the 0.2 s asked for: shorter than one cycle) before it calls the link
    # lost, and integrates the wheels over 0.25 s cycles.
    s = make_sim("tcp", time_scale=1.0, sip_period_s=0.25, watchdog_s=0.4)
    try:
        with s.robot(link_timeout_s=0.2) as robot:
            assert robot.sip_cycle_s == 0.25
            assert robot.keepalive_period_s == pytest.approx(0.1)
            start = robot.wait_for_state()
            truth0 = s.model.truth
            robot.set_velocity(0.3, 0.0)
            time.sleep(2.0)
            assert robot.link_ok
            robot.stop()
            wait_until(lambda: not s.model.moving)
            end = robot.wait_for_state(newer_than=robot.state().stamp_s)
            assert s.server.watchdog_trips == 0
        travelled = s.model.truth.x_m - truth0.x_m
        assert travelled > 0.4
        assert end.left_m - start.left_m == pytest.approx(travelled, rel=0.05)
    finally:
        s.server.stop()


class _BrokenConfigServer(ArcosServer):
    """Answers CONFIG with a packet that ends inside its last field."""

    def _config_packet(self) -> bytes:
        return proto.frame(proto.encode_config_packet(self.build_config())[3:-3])


class _SilentConfigServer(ArcosServer):
    """Never answers CONFIG (a robot whose firmware sends no CONFIGpac)."""

    def _config_packet(self) -> bytes:
        return b""


def test_an_unparseable_config_packet_fails_the_connect() -> None:
    s = make_sim("tcp", server_cls=_BrokenConfigServer)
    try:
        robot = s.robot()
        with pytest.raises(
            DriverInitError, match=r"CONFIGpac that cannot be parsed.*field 67 \(gyro_fw_version\)"
        ):
            robot.open()
        assert robot.phase == "closed" and robot.limits is None
        assert s.command_names()[-1] == "CLOSE"
    finally:
        s.server.stop()


def test_a_robot_without_config_packet_is_driven_on_the_subclass_limits(
    caplog: pytest.LogCaptureFixture,
) -> None:
    s = make_sim("tcp", server_cls=_SilentConfigServer)
    try:
        with s.robot(max_speed_mps=2.0, max_turn_rate_dps=400.0) as robot:
            assert robot.config is None
            assert robot.limits == MotionLimits(1.2, math.radians(300.0))  # p3at absolutes
            assert robot.sip_cycle_s == 0.1
        assert s.command_names().count("CONFIG") >= 3  # re-requested, as ARIA does
        assert any("sent no CONFIGpac" in r.getMessage() for r in caplog.records)
    finally:
        s.server.stop()


def test_requested_accelerations_are_capped_by_the_robots_own() -> None:
    s = make_sim("tcp")
    try:
        with s.robot(accel_mps2=1.0, turn_accel_dps2=50.0) as robot:
            assert robot.limits is not None
            assert robot.limits.accel_mps2 == pytest.approx(0.3)  # the robot's TransAccel
            assert robot.limits.turn_accel_radps2 == pytest.approx(math.radians(50))
            assert robot.limits.decel_mps2 == pytest.approx(0.6)  # never changed

            def sent() -> list[tuple[str, object]]:
                return [(r.command.name, r.command.arg) for r in s.server.received()]

            wait_until(lambda: ("SETA", 300) in sent() and ("SETRA", 50) in sent())
            assert [arg for name, arg in sent() if name in ("SETA", "SETRA")] == [300, 50]
            assert s.model.limits.rot_accel_radps2 == pytest.approx(math.radians(50))
    finally:
        s.server.stop()
