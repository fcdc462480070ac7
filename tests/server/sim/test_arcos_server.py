"""The simulated robot's ARCOS server answers like a robot: byte vectors, watchdog, commands.

The server runs on an injected manual clock (simulated seconds) and is reached over a real
pseudo-terminal or a real TCP socket through pyserial.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import pytest
import serial

from server.drivers.p3at import protocol as p
from server.sim.arcos_server import ArcosServer
from server.sim.robot_model import SimRobotModel
from tests.server.drivers.vectors import (
    CONFIG_ATTRIBUTES,
    CONFIG_TABLE,
    SIP_IDLE,
    SYNC2_REPLY,
    read_config_by_table,
)


class ManualClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


Rig = tuple[ArcosServer, ManualClock, serial.Serial]


@pytest.fixture(params=["pty", "tcp"])
def rig(request: pytest.FixtureRequest) -> Iterator[Rig]:
    clock = ManualClock()
    model = SimRobotModel(seed=0, encoder_noise_m=0.0)
    server = ArcosServer(model, clock_fn=clock, name="AMRISim")
    if request.param == "pty":
        url = server.open_pty()
    else:
        url = f"socket://127.0.0.1:{server.serve_tcp()}"
    client = serial.serial_for_url(url, timeout=1.0)
    try:
        yield server, clock, client
    finally:
        client.close()
        server.stop()


def read_packet(client: serial.Serial) -> bytes:
    head = client.read(3)
    assert len(head) == 3 and head[:2] == p.HEADER, head
    rest = client.read(head[2])
    assert len(rest) == head[2]
    return head + rest


def wait_received(server: ArcosServer, n: int) -> None:
    deadline = time.monotonic() + 2.0
    while len(server.received()) < n:
        assert time.monotonic() < deadline, "server did not receive the commands"
        time.sleep(0.002)


def connect(server: ArcosServer, client: serial.Serial) -> None:
    for n in range(3):
        client.write(p.encode_sync(n))
        read_packet(client)
    client.write(p.encode_open() + p.encode_enable(True) + p.encode_sonar(False))
    wait_received(server, 6)


def test_handshake_answers_the_notes_vectors(
    rig: Rig,
) -> None:
    server, _, client = rig
    client.write(p.encode_sync(0))
    assert read_packet(client) == bytes.fromhex("FA FB 03 00 00 00")
    client.write(p.encode_sync(1))
    assert read_packet(client) == bytes.fromhex("FA FB 03 01 00 01")
    client.write(p.encode_sync(2))
    assert read_packet(client) == SYNC2_REPLY
    assert server.conn_state == "ready"


def test_first_sip_at_rest_is_the_captured_idle_vector(
    rig: Rig,
) -> None:
    server, clock, client = rig
    connect(server, client)
    clock.t = 0.1
    server.advance_to(clock.t)
    assert read_packet(client) == SIP_IDLE
    clock.t = 0.35
    server.advance_to(clock.t)
    assert read_packet(client) == SIP_IDLE and read_packet(client) == SIP_IDLE
    assert server.sips_sent == 3  # one SIP per 100 ms of simulated time


def test_vel_moves_and_sip_reports_it(rig: Rig) -> None:
    server, clock, client = rig
    connect(server, client)
    client.write(p.encode_vel(300) + p.encode_rvel(-20))
    wait_received(server, 8)
    clock.t = 1.5
    server.advance_to(clock.t)
    client.reset_input_buffer()
    clock.t = 1.6
    server.advance_to(clock.t)
    sip = p.decode_standard_sip(read_packet(client)[3:-2])
    assert sip.type == p.SIP_MOVING
    # VEL 300 + RVEL -20: the notes measured L ~ 402, R ~ 197 on AMRISim (588 mm track).
    half_track_mm = 0.5 * server.params.effective_track_m * 1000
    assert sip.left_vel == pytest.approx(300 + math.radians(20) * half_track_mm, abs=1)
    assert sip.right_vel == pytest.approx(300 - math.radians(20) * half_track_mm, abs=1)
    assert sip.rotvel == -200
    assert sip.thpos > 2048  # clockwise: heading wraps below 0 -> 4095 side


def test_drain_handles_what_was_sent_before_the_step(rig: Rig) -> None:
    """Lockstep calls `drain` before a step: a command already written acts from that step,
    even while the reader thread is held up (here: it waits on the server's lock)."""
    server, clock, client = rig
    connect(server, client)
    before = len(server.received())
    with server._lock:  # the reader thread cannot hand the bytes over meanwhile
        client.write(p.encode_vel(300))
        client.flush()
        time.sleep(0.05)  # the bytes cross the pty / socket
        assert len(server.received()) == before
        server.drain()
        assert [r.command.command for r in server.received()[before:]] == [p.Command.VEL]
    clock.t = 1.0
    server.advance_to(clock.t)
    assert server.model.velocity[0] > 0.25


def test_motion_needs_the_motors_enabled(
    rig: Rig,
) -> None:
    server, clock, client = rig
    for n in range(3):
        client.write(p.encode_sync(n))
        read_packet(client)
    client.write(p.encode_open() + p.encode_vel(300))
    wait_received(server, 5)
    clock.t = 1.0
    server.advance_to(clock.t)
    assert server.model.velocity == (0.0, 0.0)
    assert not server.motors_enabled


def test_vel2_sets_independent_wheels(rig: Rig) -> None:
    server, clock, client = rig
    connect(server, client)
    client.write(p.encode_vel2(100, 300))
    wait_received(server, 7)
    clock.t = 1.5
    server.advance_to(clock.t)
    s = server.model.state
    assert s.left_mps == pytest.approx(0.1, abs=1e-6)
    assert s.right_mps == pytest.approx(0.3, abs=1e-6)
    assert s.odometry.theta_rad > 0  # CCW


def test_watchdog_stops_after_two_seconds_of_silence_and_resumes(
    rig: Rig,
) -> None:
    server, clock, client = rig
    connect(server, client)
    client.write(p.encode_vel(300))
    wait_received(server, 7)
    for t in (0.5, 1.0, 1.5, 1.95):
        clock.t = t
        server.advance_to(t)
    assert server.model.velocity[0] == pytest.approx(0.3)
    assert not server.watchdog_tripped
    clock.t = 2.05
    server.advance_to(clock.t)
    assert server.watchdog_tripped and server.watchdog_trips == 1
    clock.t = 2.7  # decelerating at 0.6 m/s^2 from 0.3 m/s takes 0.5 s
    server.advance_to(clock.t)
    assert server.model.velocity == (0.0, 0.0)
    x_stopped = server.model.truth.x_m
    clock.t = 6.0
    server.advance_to(clock.t)
    assert server.model.truth.x_m == x_stopped
    # Like the real robot: the last motion command resumes when communication returns.
    client.write(p.encode_pulse())
    wait_received(server, 8)
    clock.t = 7.5
    server.advance_to(clock.t)
    assert not server.watchdog_tripped
    assert server.model.velocity[0] == pytest.approx(0.3)


def test_close_stops_the_robot_and_the_sips(
    rig: Rig,
) -> None:
    server, clock, client = rig
    connect(server, client)
    client.write(p.encode_vel(300))
    wait_received(server, 7)
    clock.t = 1.0
    server.advance_to(clock.t)
    client.write(p.encode_close())
    wait_received(server, 8)
    sent = server.sips_sent
    clock.t = 3.0
    server.advance_to(clock.t)
    assert server.conn_state == "idle" and not server.motors_enabled
    assert server.model.velocity == (0.0, 0.0)
    assert server.sips_sent == sent


def test_estop_and_limits(rig: Rig) -> None:
    server, clock, client = rig
    connect(server, client)
    client.write(p.encode_setv(200) + p.encode_vel(600))
    wait_received(server, 8)
    clock.t = 2.0
    server.advance_to(clock.t)
    assert server.model.velocity[0] == pytest.approx(0.2)  # capped by SETV
    client.write(p.encode_estop())
    wait_received(server, 9)
    clock.t = 2.1  # emergency deceleration (3 m/s^2) stops 0.2 m/s within 0.1 s
    server.advance_to(clock.t)
    assert server.model.velocity == (0.0, 0.0)


def test_config_reply_and_sonar(rig: Rig) -> None:
    server, clock, client = rig
    server.range_fn = lambda x, y, bearing, max_range: 1.5 if abs(bearing) < 0.2 else max_range
    connect(server, client)
    client.write(p.encode_config() + p.encode_sonar(True))
    wait_received(server, 8)
    parser = p.SipParser()
    parser.feed(read_packet(client))
    config = parser.next_packet()
    assert isinstance(config, p.ConfigPacket)
    assert config.watchdog_ms == 2000 and config.sip_cycle_ms == 100 and config.subtype == "p3at"
    clock.t = 0.4
    server.advance_to(clock.t)
    ranges: dict[int, int] = {}
    for _ in range(4):  # like the real ring: a few new readings per SIP
        sip = p.decode_standard_sip(read_packet(client)[3:-2])
        assert len(sip.sonar) == 4
        ranges.update({r.number: r.range_raw for r in sip.sonar})
    assert sorted(ranges) == list(range(16))
    assert ranges[3] == ranges[4] == 1500  # the two forward-looking transducers (+-10 deg)
    assert ranges[0] == 5000 and ranges[12] == 5000
    assert sip.flags & p.FLAG_SONAR_ARRAYS


def request_config(server: ArcosServer, client: serial.Serial, n_received: int) -> bytes:
    client.write(p.encode_config())
    wait_received(server, n_received)
    return read_packet(client)


def test_config_reply_is_the_whole_packet_with_the_models_values(rig: Rig) -> None:
    server, _, client = rig
    connect(server, client)
    packet = request_config(server, client, 7)
    # Read by the notes' table, independently of the project's decoder.
    fields = read_config_by_table(packet[3:-2])
    assert list(fields) == [name for name, _, _ in CONFIG_TABLE]  # all 67, nothing left over
    expected = {
        "Type": "Pioneer", "Subtype": "p3at", "SerialNumber": "RSIM", "Name": "AMRISim",
        "FirmwareVersion": "RetraceSim 1", "FirmwareBootloaderVersion": "",
        "4Mots": 1, "TransVelTop": 1200, "RotVelTop": 300, "TransAccTop": 3000,
        "RotAccTop": 400, "TransVelMax": 750, "RotVelMax": 100, "TransAccel": 300,
        "TransDecel": 600, "RotAccel": 100, "RotDecel": 100, "SipCycle": 100,
        "Watchdog": 2000, "HostBaud": 0, "AutoBaud": 0, "HasGripper": 0, "FrontSonar": 1,
        "RearSonar": 1, "SonarCycle": 25, "TicksMM": 128, "LowBattery": 110,
        "RevCount": 16570, "LatVelTop": 0, "LatVelMax": 0, "KinematicsDelay": 0,
        "HighTemperatureShutdown": -128, "ConfigFlags": 0, "GyroFWVersion": 0,
    }  # fmt: skip
    assert {name: fields[name] for name in expected} == expected
    # The project's decoder agrees field by field, and re-encodes the packet byte-exact.
    config = p.decode_config(packet[3:-2])
    assert [getattr(config, a) for a in CONFIG_ATTRIBUTES] == list(fields.values())
    assert config.extra == b"" and config.field_count == 67
    assert p.encode_config_packet(config) == packet
    assert config == server.build_config()


def test_config_reply_reports_the_current_limits(rig: Rig) -> None:
    server, _, client = rig
    connect(server, client)
    client.write(p.encode_setv(400) + p.encode_seta(-800) + p.encode_setrv(50))
    config = p.decode_config(request_config(server, client, 10)[3:-2])
    assert (config.trans_vel_max, config.trans_decel, config.rot_vel_max) == (400, 800, 50)
    assert (config.trans_accel, config.trans_vel_top) == (300, 1200)  # unchanged


def test_a_sip_period_the_config_packet_cannot_carry_is_refused() -> None:
    with pytest.raises(ValueError, match="SipCycle <= 255 ms"):
        ArcosServer(SimRobotModel(), sip_period_s=0.3)
