"""`retrace robot status|drive|sim` against the simulated P3-AT on TCP (DESIGN section 4)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from server.cli import main
from server.commands.robot import DRIVE_KEYS, STATUS_KEYS
from server.drivers.p3at.driver import P3atRobot
from server.sim.arcos_server import ArcosServer
from server.sim.robot_model import SimRobotModel

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture
def sim() -> Iterator[tuple[ArcosServer, str]]:
    server = ArcosServer(SimRobotModel(seed=1), time_scale=5.0)
    url = f"socket://127.0.0.1:{server.serve_tcp()}"
    server.start()
    try:
        yield server, url
    finally:
        server.stop()


def test_status_json(sim: tuple[ArcosServer, str], capsys: pytest.CaptureFixture[str]) -> None:
    _, url = sim
    assert main(["robot", "status", "--url", url, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert tuple(result) == STATUS_KEYS
    assert (result["name"], result["class"], result["subclass"]) == (
        "RetraceSim",
        "Pioneer",
        "p3at",
    )
    assert result["battery_v"] == 13.0
    assert (result["x_m"], result["y_m"], result["theta_deg"]) == (0.0, 0.0, 0.0)


def test_status_text_lists_the_sonar(
    sim: tuple[ArcosServer, str], capsys: pytest.CaptureFixture[str]
) -> None:
    _, url = sim
    assert main(["robot", "status", "--url", url]) == 0
    out = capsys.readouterr().out
    assert "RetraceSim (Pioneer p3at)" in out
    assert out.count("5.00") == 16


def test_drive_json_reports_the_final_odometry(
    sim: tuple[ArcosServer, str], capsys: pytest.CaptureFixture[str]
) -> None:
    server, url = sim
    x0 = server.truth().x_m
    assert main(["robot", "drive", "--url", url, "--v", "0.3", "--seconds", "0.6", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert tuple(result) == DRIVE_KEYS
    moved = server.truth().x_m - x0
    assert moved > 0.5  # 3 s of simulated driving at up to 0.3 m/s
    assert result["x_m"] == pytest.approx(moved, rel=0.02)
    assert result["left_m"] == pytest.approx(moved, rel=0.02)
    assert result["right_m"] == pytest.approx(moved, rel=0.02)
    assert abs(result["theta_deg"]) < 1.0
    assert not server.model.moving
    names = [r.command.name for r in server.received()[-4:]]
    assert names == ["VEL", "RVEL", "ENABLE", "CLOSE"]


def test_drive_refuses_a_speed_over_the_limit(sim: tuple[ArcosServer, str]) -> None:
    server, url = sim
    assert main(["robot", "drive", "--url", url, "--v", "0.9", "--seconds", "1"]) == 2
    assert server.received() == []  # refused before connecting


def test_unreachable_robot_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robot", "status", "--url", "/dev/does-not-exist", "--json"]) == 1
    assert "cannot open robot port" in capsys.readouterr().err


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_during_drive_stops_disables_and_closes(
    sim: tuple[ArcosServer, str], signum: int, code: int
) -> None:
    server, url = sim
    proc = subprocess.Popen(
        [sys.executable, "-m", "server", "robot", "drive", "--url", url, "--v", "0.3",
         "--seconds", "60"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 20.0
        while not server.model.velocity[0] > 0.1:
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.01)
        os.kill(proc.pid, signum)
        assert proc.wait(timeout=10.0) == code
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    names = [r.command.name for r in server.received()]
    assert names[-4:] == ["VEL", "RVEL", "ENABLE", "CLOSE"]
    deadline = time.monotonic() + 3.0
    while server.model.moving:
        assert time.monotonic() < deadline
        time.sleep(0.01)


def test_sim_robot_command_serves_a_robot_the_driver_can_use() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "server", "sim", "robot", "--tcp", "0", "--world", "none",
         "--time-scale", "5"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert "serving on socket://127.0.0.1:" in line
        url = line.split()[-1]
        with P3atRobot(url, close_delay_s=0.02) as robot:
            robot.set_velocity(0.4, 0.0)
            state = robot.wait_for_state()
            deadline = time.monotonic() + 5.0
            while state.x_m < 0.2:
                assert time.monotonic() < deadline
                state = robot.wait_for_state(newer_than=state.stamp_s)
            assert math.isclose(state.battery_v, 13.0)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=5.0) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_both_spellings_of_the_sim_robot_command_parse() -> None:
    from server.cli import build_parser

    for argv in (["sim", "robot", "--pty"], ["robot", "sim", "--tcp", "8102"]):
        args = build_parser().parse_args(argv)
        assert args.func.__name__ == "run_sim_robot"
