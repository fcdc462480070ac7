"""A bounded schemathesis run over every operation of the console's OpenAPI document,
against a real server (uvicorn on loopback, the simulator behind it), with a fixed seed.

It passes when no response is a server error and every response matches the document:
status codes declared, bodies valid against their schemas, content types and `Allow` headers
right, malformed requests refused. One check is left out: `positive_data_acceptance`, which
expects every schema-valid request to succeed, while the console rightly refuses many of
them in its current state (no such route, teaching not started, the E-STOP latched).
"""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.live_server import LiveConsole, sim_console

pytestmark = pytest.mark.slow

SEED = 0
EXAMPLES_PER_OPERATION = 20
MAX_SECONDS = 30
#: Operations slow by design, with their own response-time limit (s; `--checks all` holds
#: every other one to 10 s): a camera fit collects frames for up to
#: `server.api.routes.camera.MAX_FIT_WAIT_S` (4 s) and then fits the mirror on each of up
#: to 15 (it took 12.4 s for 14 frames in a CI run beside the other test worker).
SLOW_OPERATIONS = {"POST /api/camera/fit": 30.0}


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveConsole]:
    # no REST rate limit to wait for (its 429s are tested in test_security)
    with sim_console(tmp_path_factory.mktemp("fuzz") / "routes_db", api_rate_per_s=1e5) as console:
        yield console


def test_every_operation_answers_within_its_schema_and_never_with_a_server_error(
    live: LiveConsole, tmp_path: Path
) -> None:
    cli = Path(sys.executable).with_name("schemathesis")
    config = tmp_path / "schemathesis.toml"
    config.write_text("".join(
        f'[[operations]]\ninclude-name = "{name}"\nchecks.max_response_time = {limit_s}\n\n'
        for name, limit_s in SLOW_OPERATIONS.items()
    ))  # fmt: skip
    command = [
        str(cli), "--config-file", str(config), "run", f"{live.url}openapi.json",
        "--checks", "all", "--exclude-checks", "positive_data_acceptance",
        "--seed", str(SEED), "--max-examples", str(EXAMPLES_PER_OPERATION),
        "--workers", "1", "--request-timeout", "30",
        "--max-time", str(MAX_SECONDS), "--no-color",
    ]  # fmt: skip
    result = subprocess.run(
        command, capture_output=True, text=True, timeout=MAX_SECONDS + 120, cwd=tmp_path
    )
    out = result.stdout + result.stderr
    counts = re.search(r"(\d+) generated, (\d+) passed", out)
    print(counts.group(0) if counts else out[-2000:])
    assert result.returncode == 0, out[-6000:]
    assert counts is not None and int(counts.group(1)) == int(counts.group(2)) > 300
    selected = re.search(r"Selected: (\d+)/(\d+)", out)
    tested = re.search(r"Tested: (\d+)", out)
    assert selected is not None and selected.group(1) == selected.group(2)  # all operations
    assert tested is not None and tested.group(1) == selected.group(1)  # all within the budget
    assert live.runtime.loop_errors == 0
