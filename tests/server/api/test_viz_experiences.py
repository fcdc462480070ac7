"""The live view's experiences panel (issue 18), against a real viser server fed from a real
Telemetry, without a browser."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest

from server.services.telemetry import Telemetry
from server.viz import LiveView, experiences_summary
from tests.server.api.test_viz import _diagnostics, _wait


def with_experiences(best: list[float], a: int, b: int) -> object:
    return dataclasses.replace(
        _diagnostics(), experience_best=np.array(best), experience_a=a, experience_b=b,
        ref_experiences=np.array([a, b]),
    )  # fmt: skip


def test_the_summary_bars_each_experience_and_marks_the_one_in_use() -> None:
    text = experiences_summary(
        {"experiences": [5, 9], "diagnostics": with_experiences([0.31, 0.82, 0.5], 1, 2)}
    )
    lines = text.splitlines()
    assert lines[0].startswith("**experiences**") and len(lines) == 4
    assert lines[1] == "- teaching `███░░░░░░░` 0.31"
    assert lines[2] == "- **experience 5** `████████░░` 0.82 ← A"
    assert lines[3] == "- **experience 9** `█████░░░░░` 0.50 ← B"
    both = experiences_summary({"experiences": [5], "diagnostics": with_experiences(
        [0.7, 0.2], 0, 0
    )})
    assert "- **teaching** `███████░░░` 0.70 ← AB" in both
    assert experiences_summary({"diagnostics": _diagnostics()}) == ""  # the teaching alone


@pytest.fixture
def view() -> Iterator[tuple[LiveView, Telemetry]]:
    telemetry = Telemetry()
    live = LiveView(telemetry, rate_hz=30.0)
    live.start()
    yield live, telemetry
    live.stop()


def test_the_experience_in_use_reaches_the_viser_panel(view: tuple[LiveView, Telemetry]) -> None:
    live, telemetry = view
    telemetry.publish("status", {"mode": "repeating"})
    telemetry.publish(
        "nav",
        {"t_s": 1.0, "progress": 0.2, "experiences": [3],
         "diagnostics": with_experiences([0.35, 0.77], 1, 1)},
    )  # fmt: skip
    assert _wait(lambda: "**experience 3**" in live._experiences.content)
    assert "0.77 ← AB" in live._experiences.content and "teaching" in live._experiences.content
    telemetry.publish(
        "nav", {"t_s": 2.0, "progress": 0.3, "experiences": [3],
                "diagnostics": with_experiences([0.66, 0.41], 0, 1)},
    )  # fmt: skip
    assert _wait(lambda: "**teaching** `███████░░░` 0.66 ← A" in live._experiences.content)
    telemetry.publish("nav", {"t_s": 3.0, "progress": 0.4, "diagnostics": _diagnostics()})
    assert _wait(lambda: live._experiences.content == "")
    assert live.errors == 0
