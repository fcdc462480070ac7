"""The teleop bench's wire probe: a relay in its own process that timestamps each VEL."""

from __future__ import annotations

import select
import socket
import threading
import time

from server.commands.bench_relay import (
    VelRecorder,
    enable_rx_timestamps,
    monotonic_s,
    recv_stamped,
)
from server.commands.bench_teleop import RelayProcess
from server.drivers.p3at import protocol as p


def test_recorder_times_each_vel_across_chunk_boundaries() -> None:
    recorder = VelRecorder()
    wire = p.encode_vel(120) + p.encode_rvel(-5) + p.encode_pulse() + p.encode_vel(121)
    recorder.feed(wire[:4], 1.0)  # half a VEL: nothing yet
    assert recorder.snapshot() == {}
    recorder.feed(wire[4:], 2.0)
    assert recorder.snapshot() == {120: [2.0], 121: [2.0]}


def test_an_arrival_is_the_kernels_receive_time_not_when_the_probe_read_it() -> None:
    """The probe's own scheduling must not count: the stamp is taken when the bytes reached
    the socket, before the relay got round to reading them."""
    with socket.create_server(("127.0.0.1", 0)) as listener:
        sender = socket.create_connection(listener.getsockname())
        receiver, _ = listener.accept()
        with sender, receiver:
            assert enable_rx_timestamps(receiver)
            for _ in range(100):  # until the kernel has turned stamping on
                sender.sendall(b"w")
                if recv_stamped(receiver)[2]:
                    break
                time.sleep(0.01)
            t_send = monotonic_s()
            sender.sendall(p.encode_vel(150))
            assert select.select([receiver], [], [], 5.0)[0]  # arrived
            time.sleep(0.1)  # the probe reads late
            t_read = monotonic_s()
            data, t_arrival, stamped = recv_stamped(receiver)
    assert data == p.encode_vel(150) and stamped
    assert t_send - 0.01 <= t_arrival < t_read - 0.05


def test_the_relay_process_forwards_both_ways_and_reports_vel_arrivals() -> None:
    upstream = socket.create_server(("127.0.0.1", 0))
    got = bytearray()
    done = threading.Event()

    def robot() -> None:
        conn, _ = upstream.accept()
        with conn:
            while len(got) < len(p.encode_vel(150)):
                got.extend(conn.recv(100))
            conn.sendall(b"SIP")
            done.wait(5.0)

    thread = threading.Thread(target=robot, daemon=True)
    thread.start()
    relay = RelayProcess(upstream.getsockname()[1])
    try:
        with socket.create_connection(("127.0.0.1", relay.port)) as driver:
            t0 = monotonic_s()
            driver.sendall(p.encode_vel(150))
            assert driver.recv(10) == b"SIP"  # the robot's reply came back through the relay
            relay.collect()
        assert bytes(got) == p.encode_vel(150)
        t1 = relay.first_after(150, t0)
        assert t1 is not None and t1 >= t0  # one clock for both processes
        assert relay.first_after(150, t1 + 1e-6) is None
        assert relay.first_after(151, t0) is None
    finally:
        done.set()
        relay.close()
        upstream.close()


def test_the_bench_driver_keeps_the_simulators_settings() -> None:
    """The bench re-points the simulator's driver at its relay; with the real robot's 0.5 s
    link timeout a loaded VM pausing the lockstep loop dropped the link mid-measurement."""
    from server.commands.bench_teleop import driver_via
    from server.drivers.p3at.driver import P3atRobot
    from server.sim.clock import SimClock

    clock = SimClock(50.0)
    like = P3atRobot(
        "socket://127.0.0.1:1",
        link_timeout_s=2.0,
        max_speed_mps=0.5,
        turn_accel_dps2=90.0,
        clock=clock,
    )
    robot = driver_via("socket://127.0.0.1:2", like)
    assert robot.url == "socket://127.0.0.1:2"
    assert robot.link_timeout_s == 2.0 and robot.max_speed_mps == 0.5
    assert robot.clock is clock  # the link judged on the simulator's clock too
    assert robot.max_turn_rate_radps == like.max_turn_rate_radps
    assert robot.turn_accel_radps2 == like.turn_accel_radps2
