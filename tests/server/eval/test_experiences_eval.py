"""`retrace eval`'s ``experiences`` group machinery (issue 18) on the first 12 m of the plaza
world's short route: teaching with runs kept as experiences, then a hard repeat with the
teaching alone and with both experiences, measured as the group's results are."""

from __future__ import annotations

from typing import Any

import pytest

from server.eval import experiences_eval
from server.eval.closed_loop import StackConfig, run_experiment
from server.eval.experiences_eval import teach_with_experiences
from server.eval.experiments import (
    EXPERIENCE_ROUTE,
    KEPT_CONDITIONS,
    NO_DISTURBANCE,
    Disturbance,
    experience_experiments,
)
from server.eval.results import summary
from server.store import RouteStore

pytestmark = pytest.mark.slow


def test_the_group_teaches_keeps_and_repeats_with_and_without_experiences(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = StackConfig(
        world="plaza", seed=3, time_scale=10.0, db_root=tmp_path_factory.mktemp("exp-eval"),
        keep_recordings=False, teach_length_m=12.0,
    )  # fmt: skip
    # the second run kept under a disturbance (+1 EV), as a `SELF_KEPT_CASES` route keeps
    # its one: that run goes on a runtime of its own over the same database
    dusk_light, overcast = KEPT_CONDITIONS
    brighter = Disturbance(exposure_stops=1.0)
    monkeypatch.setattr(
        experiences_eval, "kept_runs",
        lambda route: ((dusk_light, NO_DISTURBANCE), (overcast, brighter)),
    )  # fmt: skip
    built: list[tuple[str, object, str]] = []
    make_runtime = experiences_eval.make_runtime

    def spy(*args: Any, **kwargs: Any) -> Any:
        runtime = make_runtime(*args, **kwargs)
        sim = type(runtime.hardware.sim).__name__
        built.append((kwargs["condition"], kwargs["disturbance"], sim))
        return runtime

    monkeypatch.setattr(experiences_eval, "make_runtime", spy)
    taught = teach_with_experiences(config, EXPERIENCE_ROUTE)
    assert built == [("13:57-overcast", brighter, "DisturbedSim")]  # the dusk run: teaching's
    assert taught.route == EXPERIENCE_ROUTE
    assert taught.kept == ("16:47-dusk", "13:57-overcast, exposure 1")
    with RouteStore.open_in(taught.db_dir) as store:
        kept = store.experiences(taught.route_id)
        assert [e.info["condition"] for e in kept] == ["16:47-dusk", "13:57-overcast"]
    dusk = [e for e in experience_experiments() if e.name.startswith("experiences/dusk")]
    zk = {e.experiences: e for e in dusk if e.method == "zk"}
    results = [run_experiment(config, taught, zk[n]) for n in (1, 3)]
    for n, result in zip((1, 3), results, strict=True):
        assert result.measured["experiences"] == n, result.error
        assert result.completed, result.stop_reason
    entries = summary(results, seed=3, quick=False)["experiments"]
    assert [(e["group"], e["experiences"]) for e in entries] == [
        ("experiences", 1), ("experiences", 3),
    ]
