"""The pyserial transport: loop://, spy:// wire logs, loud open/write errors; the registry."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import pytest

from server.config import CameraSettings, RobotSettings, Settings
from server.drivers.errors import DriverInitError, DriverIOError
from server.drivers.p3at import protocol as p
from server.drivers.p3at.driver import P3atRobot
from server.drivers.p3at.transport import SerialTransport
from server.hardware import DRIVERS, make_robot, open_robot
from server.sim.arcos_server import ArcosServer
from server.sim.robot_model import SimRobotModel
from tests.server.drivers.vectors import SIP_IDLE


def test_loopback_echoes_through_the_reader_thread() -> None:
    received = bytearray()
    got = threading.Event()

    def on_data(data: bytes) -> None:
        received.extend(data)
        if len(received) >= 12:
            got.set()

    transport = SerialTransport("loop://", on_data=on_data)
    transport.open()
    try:
        transport.write(p.encode_vel(300))
        transport.write(p.encode_pulse())
        assert got.wait(2.0)
    finally:
        transport.close()
        transport.close()  # idempotent
    parser = p.CommandParser()
    parser.feed(bytes(received))
    assert parser.commands() == [p.ClientCommand(11, 300), p.ClientCommand(0)]
    assert transport.bytes_tx == 15 and transport.bytes_rx == 15
    assert transport.last_rx_s is not None and transport.last_rx_s <= time.monotonic()


def test_a_tcp_port_has_nagle_off() -> None:
    """pyserial's socket:// leaves Nagle on: a VEL sent soon after a keep-alive would wait
    for the peer's delayed ACK (40 ms on Linux) before leaving."""
    with socket.create_server(("127.0.0.1", 0)) as listener:
        port = listener.getsockname()[1]
        transport = SerialTransport(f"socket://127.0.0.1:{port}", on_data=lambda d: None)
        transport.open()
        try:
            raw = transport._port._socket  # pyserial's own socket
            assert raw.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) != 0
            assert transport.tcp_nodelay is True
        finally:
            transport.close()
    loop = SerialTransport("loop://", on_data=lambda d: None)
    loop.open()
    try:
        assert loop.tcp_nodelay is None  # not a TCP socket: nothing to set
    finally:
        loop.close()


def test_a_tcp_port_hands_over_a_packet_in_one_chunk_and_reports_a_closed_peer() -> None:
    """pyserial's socket:// says 0 or 1 byte waiting: reading `in_waiting` woke the reader
    (and took the GIL) once per byte."""
    chunks: list[bytes] = []
    got, failed = threading.Event(), threading.Event()
    sip = SIP_IDLE

    def on_data(data: bytes) -> None:
        chunks.append(data)
        if sum(map(len, chunks)) >= len(sip):
            got.set()

    with socket.create_server(("127.0.0.1", 0)) as listener:
        port = listener.getsockname()[1]
        transport = SerialTransport(
            f"socket://127.0.0.1:{port}", on_data=on_data, on_error=lambda e: failed.set()
        )
        transport.open()
        try:
            peer, _ = listener.accept()
            peer.sendall(sip)
            assert got.wait(2.0)
            assert b"".join(chunks) == sip
            assert max(map(len, chunks)) > 1
            peer.close()
            assert failed.wait(2.0)  # the robot went away: reported, not hidden
            assert transport.error is not None
        finally:
            transport.close()


def test_the_driver_talks_to_the_simulated_robot_with_nagle_off() -> None:
    server = ArcosServer(SimRobotModel(seed=0), time_scale=5.0)
    url = f"socket://127.0.0.1:{server.serve_tcp()}"
    server.start()
    try:
        with P3atRobot(url, close_delay_s=0.0) as robot:
            assert robot._transport is not None and robot._transport.tcp_nodelay is True
    finally:
        server.stop()


def test_open_and_write_errors_are_driver_errors() -> None:
    with pytest.raises(DriverInitError, match="cannot open robot port"):
        SerialTransport("nosuchscheme://x", on_data=lambda d: None).open()
    transport = SerialTransport("loop://", on_data=lambda d: None)
    with pytest.raises(DriverIOError, match="not open"):
        transport.write(b"\x00")
    with pytest.raises(ValueError):
        SerialTransport("", on_data=lambda d: None)


def test_spy_url_logs_the_wire_on_a_device_port(tmp_path: Path) -> None:
    server = ArcosServer(SimRobotModel(seed=0), time_scale=5.0)
    path = server.open_pty()
    server.start()
    log = tmp_path / "wire.log"
    try:
        with P3atRobot(f"spy://{path}?file={log}", close_delay_s=0.0) as robot:
            assert robot.info is not None and robot.info.subclass == "p3at"
    finally:
        server.stop()
    text = log.read_text()
    assert "TX" in text and "RX" in text
    assert "FA FB 03 00 00 00".lower() in text.lower()  # SYNC0 on the wire


def settings_for(url: str) -> Settings:
    return Settings(
        hardware="p3at",
        robot=RobotSettings(url=url, max_speed_mps=0.4),
        camera=CameraSettings(camera_file=Path("cam.toml")),
    )


def test_registry_builds_the_configured_driver_and_fails_loudly() -> None:
    assert set(DRIVERS) == {"p3at"}
    robot = make_robot(settings_for("socket://127.0.0.1:1"))
    assert isinstance(robot, P3atRobot) and robot.max_speed_mps == 0.4
    with pytest.raises(ValueError, match="no robot driver named 'sim'"):
        make_robot(Settings(hardware="sim"))
    with pytest.raises(DriverInitError):
        open_robot(settings_for("/dev/does-not-exist"))


def test_open_robot_connects_to_the_simulated_robot() -> None:
    server = ArcosServer(SimRobotModel(seed=0), time_scale=5.0)
    url = f"socket://127.0.0.1:{server.serve_tcp()}"
    server.start()
    try:
        robot = open_robot(settings_for(url))
        try:
            assert robot.state().motors_enabled
        finally:
            robot.close()
    finally:
        server.stop()
