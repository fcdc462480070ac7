"""The `retrace` command line parses as DESIGN section 4 says."""

from __future__ import annotations

import subprocess
import sys

import pytest

from server.cli import build_parser, main
from server.commands.serve import settings_from_args


def test_help_lists_serve() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "server", "--help"], capture_output=True, text=True, check=True
    )
    assert "serve" in result.stdout


_BLAS_PROBE = """
import sys
import server.cli as cli
try:
    cli.main(["--version"])  # builds every subcommand's parser, then exits
except SystemExit:
    pass
# the variable only takes effect if OpenBLAS loads after it
assert "numpy" not in sys.modules, "a command module imports numpy at import time"
import ctypes, glob, os
import numpy
# the thread count OpenBLAS itself reports (numpy's wheels bundle it in numpy.libs)
count = -1
for lib in glob.glob(os.path.dirname(numpy.__file__) + ".libs/lib*openblas*.so*"):
    for name in ("scipy_openblas_get_num_threads64_", "openblas_get_num_threads64_",
                 "openblas_get_num_threads"):
        get = getattr(ctypes.CDLL(lib), name, None)
        if get is not None:
            count = get()
            break
print(os.environ["OPENBLAS_NUM_THREADS"], count)
"""


@pytest.mark.parametrize("given, expected", [(None, "1"), ("3", "3")])
def test_the_command_runs_blas_on_one_thread_unless_told(given: str | None, expected: str) -> None:
    import os

    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if given is not None:
        env["OPENBLAS_NUM_THREADS"] = given
    result = subprocess.run(
        [sys.executable, "-c", _BLAS_PROBE], capture_output=True, text=True, env=env, check=True
    )
    variable, threads = result.stdout.split()[-2:]
    assert variable == expected
    if given is None and threads != "-1":  # -1: a numpy without a bundled OpenBLAS
        assert threads == "1"


def test_serve_defaults_to_the_simulator_on_loopback(settings: object) -> None:
    args = build_parser().parse_args(["serve"])
    resolved = settings_from_args(args)
    assert resolved.hardware == "sim"
    assert resolved.server.host == "127.0.0.1"


def test_serve_robot_selects_p3at_and_keeps_the_url(tmp_path: object) -> None:
    args = build_parser().parse_args(
        ["serve", "--robot", "socket://127.0.0.1:8101", "--camera", "cam.toml", "--port", "9000"]
    )
    resolved = settings_from_args(args)
    assert resolved.hardware == "p3at"
    assert resolved.robot.url == "socket://127.0.0.1:8101"
    assert str(resolved.camera.camera_file) == "cam.toml"
    assert resolved.server.port == 9000


def test_robot_without_camera_file_is_a_clear_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", "--robot", "/dev/ttyUSB0"]) == 2
    assert "--camera" in capsys.readouterr().err


def test_sim_and_robot_are_mutually_exclusive() -> None:
    with pytest.raises(SystemExit):
        build_parser().parse_args(["serve", "--sim", "--robot", "loop://"])
