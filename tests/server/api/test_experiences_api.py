"""Experiences (issue 18) through the real stack: the console app on the simulator (REST via
TestClient, the real Runtime, store and navigator; no mocks).

A 15 m straight route is taught at 12:37 (sunny) and repeated at 16:47 (dusk); that run is
kept as an experience, and a second dusk run navigates with the teaching and the dusk
experience: it completes, uses the dusk experience on most frames, and `retrace replay`
reproduces every decision and every experience choice, also after the kept run's recorded
steps are dropped. Then the REST lifecycle with its refusals.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from core.experiences import pick_frames, place_tolerances_m
from server.app import create_app
from server.config import ServerSettings, Settings
from server.eval.scripted import drive_polyline
from server.hardware import hardware_from_sim
from server.services.replay import replay_run
from server.sim.conditions import TEACHING_CONDITION
from server.sim.hardware import SimHardware
from tests.conftest import TEST_CLIENT_HOST

pytestmark = pytest.mark.slow

DUSK = "16:47-dusk"
POINTS = [(0.0, 0.0), (15.0, 0.0)]


@dataclass
class Stack:
    client: TestClient
    runtime: Any
    route_id: int
    other_route_id: int
    dusk_run_id: int


def _reset(client: TestClient, x_m: float, condition: str) -> None:
    r = client.post(
        "/api/sim/reset", json={"x_m": x_m, "y_m": 0.0, "theta_deg": 0.0, "condition": condition}
    )
    assert r.status_code == 200, r.text
    client.app.state.runtime.hardware.clock.sleep(0.5)  # type: ignore[attr-defined]


def _run(client: TestClient, route_id: int, **extra: Any) -> dict[str, Any]:
    """A run from the route's start at dusk, until it ends; its record."""
    _reset(client, 0.0, DUSK)
    r = client.post("/api/runs", json={"route_id": route_id, **extra})
    assert r.status_code == 200, r.text
    run_id = r.json()["run_id"]
    info = client.app.state.runtime.wait_run(run_id, timeout_s=120.0)  # type: ignore[attr-defined]
    assert info.state != "running"
    return dict(client.get(f"/api/runs/{run_id}").json())


def _teach(client: TestClient, name: str, points: list[tuple[float, float]]) -> int:
    runtime = client.app.state.runtime  # type: ignore[attr-defined]
    (x0, _), (x1, _) = points[0], points[1]
    _reset(client, x0, TEACHING_CONDITION)
    route_id = int(client.post("/api/teach/start", json={"name": name}).json()["route_id"])
    drive_polyline(runtime, points)
    assert client.post("/api/teach/stop").status_code == 200
    r = client.post(
        f"/api/routes/{route_id}/references", json={"max_separation_m": 0.35, "max_rotation_deg": 5}
    )
    assert r.status_code == 200, r.text
    del x1
    return route_id


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    os.environ.pop("RETRACE_CONFIG", None)
    data: Path = tmp_path_factory.mktemp("experiences") / "routes_db"
    sim = SimHardware(condition=TEACHING_CONDITION, time_scale=50.0)
    app = create_app(
        Settings(
            hardware="sim", routes_db=data,
            server=ServerSettings(allowed_hosts=[TEST_CLIENT_HOST]),
        ),
        hardware=hardware_from_sim(sim), live_view=False,
    )  # fmt: skip
    with TestClient(app) as client:
        route_id = _teach(client, "experience route", POINTS)
        other = _teach(client, "elsewhere", [(15.0, 0.0), (18.0, 0.0)])
        dusk = _run(client, route_id)
        assert dusk["state"] == "completed", dusk["stop_reason"]
        assert dusk["experiences"] == []  # none kept yet
        yield Stack(client, app.state.runtime, route_id, other, dusk["run_id"])


@pytest.fixture(scope="module")
def kept(stack: Stack) -> dict[str, Any]:
    r = stack.client.post(
        f"/api/routes/{stack.route_id}/experiences", json={"run_id": stack.dusk_run_id}
    )
    assert r.status_code == 201, r.text
    return dict(r.json())


def test_keeping_a_completed_run_makes_an_experience_of_every_place(
    stack: Stack, kept: dict[str, Any]
) -> None:
    route = stack.client.get(f"/api/routes/{stack.route_id}").json()
    assert kept["run_id"] == stack.dusk_run_id and kept["route_id"] == stack.route_id
    assert kept["count"] == route["reference_count"] and kept["bytes"] > 0
    assert kept["condition"] == DUSK and kept["created"].endswith("+00:00")
    listed = stack.client.get(f"/api/routes/{stack.route_id}/experiences").json()
    assert [e["id"] for e in listed] == [kept["id"]]
    # the run says what was kept from it, in its record and in the history
    assert stack.client.get(f"/api/runs/{stack.dusk_run_id}").json()["kept_as"] == kept["id"]
    history = {r["run_id"]: r["kept_as"] for r in stack.client.get("/api/runs").json()}
    assert history[stack.dusk_run_id] == kept["id"]
    assert [k for r, k in history.items() if r != stack.dusk_run_id] == [None] * (len(history) - 1)
    # each place got the run's frame nearest it, with the run's heading there
    store = stack.runtime.store
    _seqs, distances, offsets = store.experience_table(kept["id"])
    ref_d = store.reference_table(kept["reference_set_id"])[1]
    gap = np.abs(distances - (ref_d - ref_d[0]))
    assert np.all(gap <= place_tolerances_m(ref_d)) and np.median(gap) < 0.04
    assert np.max(np.abs(np.degrees(offsets))) < 10.0


def test_the_kept_frames_lie_at_their_places_by_the_simulators_truth(
    stack: Stack, kept: dict[str, Any]
) -> None:
    """Placed by image (`core.experience_placement`): each kept frame was taken within a
    few cm of its teaching reference along the (straight, x-axis) route, nearer (rms) than
    the frames the run's own localisation put nearest."""
    store = stack.runtime.store
    seqs, _distances, _offsets = store.experience_table(kept["id"])
    ref_seq = store.reference_table(kept["reference_set_id"])[0]
    teach = store.teach_frames(stack.route_id, images=False)
    ref_x = teach.truth[np.searchsorted(teach.seq, ref_seq), 0]
    samples = {s.seq: s for s in store.run_samples(stack.dusk_run_id, images=False)}
    placed = np.array([samples[int(q)].truth.x_m for q in seqs]) - ref_x  # type: ignore[union-attr]
    # what the run's localisation alone picks (`pick_frames`, as `keep` starts from)
    usable = [s for s in samples.values()
              if s.localisation_ok and s.diagnostics.get("theta_delta_rad") is not None]
    route = stack.runtime.routes.load(kept["reference_set_id"])
    nearest = pick_frames(
        route, np.array([s.distance_m for s in usable]),
        np.array([float(s.diagnostics["theta_delta_rad"]) for s in usable]),
    ).samples
    by_localisation = np.array([usable[i].truth.x_m for i in nearest]) - ref_x  # type: ignore[union-attr]
    rms = lambda v: float(np.sqrt(np.mean(v**2)))  # noqa: E731
    print(f"\nalong error (cm): placed by image mean {100 * placed.mean():+.1f} rms "
          f"{100 * rms(placed):.1f} max {100 * np.abs(placed).max():.1f}; by localisation "
          f"mean {100 * by_localisation.mean():+.1f} rms {100 * rms(by_localisation):.1f} "
          f"max {100 * np.abs(by_localisation).max():.1f}")
    # measured over 3 invocations: rms 2.1 against 2.7 cm, max 4.3-6.1 cm, means -0.5 to
    # +0.1 cm against -1.1 to -1.4 (the run's estimate lags); the sim's timing varies
    assert np.abs(placed).max() < 0.08
    assert rms(placed) < rms(by_localisation)


def test_a_run_whose_frames_are_another_size_is_not_kept(
    stack: Stack, kept: dict[str, Any]
) -> None:
    """A completed forward run whose frames are panoramas of another width than the route's
    references (a camera file changed in between) is refused with a 409 naming both sizes,
    and nothing is kept. (Before the test below drops the dusk run's recorded steps.)"""
    copy = _copy_of_run(stack, stack.dusk_run_id, (70, 300))
    r = stack.client.post(f"/api/routes/{stack.route_id}/experiences", json={"run_id": copy})
    assert r.status_code == 409, r.text
    assert "70 x 300 px" in r.json()["detail"] and "70 x 360" in r.json()["detail"]
    listed = stack.client.get(f"/api/routes/{stack.route_id}/experiences").json()
    assert [e["run_id"] for e in listed] == [stack.dusk_run_id]
    assert stack.client.get(f"/api/runs/{copy}").json()["kept_as"] is None


def _copy_of_run(stack: Stack, run_id: int, shape: tuple[int, int] | None = None) -> int:
    """A completed forward run of the route with `run_id`'s recorded steps (their panoramas
    cut to `shape`), straight into the store."""
    store = stack.runtime.store
    source = store.run(run_id)
    samples = store.run_samples(run_id)
    assert samples, f"run {run_id}'s recorded steps are needed"
    copy = store.create_run(
        source.route_id, source.reference_set_id, method=source.method,
        params=source.params, condition=source.condition, info={"direction": "forward"},
    )  # fmt: skip
    for sample in samples:
        pano = sample.panorama if shape is None else sample.panorama[: shape[0], : shape[1]]
        store.add_run_sample(copy, replace(sample, panorama=pano.copy()))
    store.finish_run(copy, state="completed", stop_code=None, stop_reason=None)
    return copy


def test_a_run_whose_steps_are_dropped_while_it_is_kept_is_not_kept(
    stack: Stack, kept: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The run's recorded steps are dropped (a real DELETE in the store) right after the
    placement read its frames and before its strips are cut: a 409 saying they are gone,
    and no half-kept experience."""
    store = stack.runtime.store
    copy = _copy_of_run(stack, stack.dusk_run_id)
    read = store.run_sample_images
    calls = []

    def read_then_drop(run_id: int, seqs: Any) -> Any:
        calls.append(run_id)
        out = read(run_id, seqs)
        if len(calls) == 1:
            assert store.drop_run_samples(run_id) > 0
        return out

    monkeypatch.setattr(store, "run_sample_images", read_then_drop)
    r = stack.client.post(f"/api/routes/{stack.route_id}/experiences", json={"run_id": copy})
    assert r.status_code == 409, r.text
    assert "recorded steps are gone" in r.json()["detail"]
    assert len(calls) == 2  # the placement's one batch, then the strips'
    listed = stack.client.get(f"/api/routes/{stack.route_id}/experiences").json()
    assert [e["run_id"] for e in listed] == [stack.dusk_run_id]


def test_a_dusk_run_with_the_dusk_experience_uses_it_and_replays_identically(
    stack: Stack, kept: dict[str, Any]
) -> None:
    run = _run(stack.client, stack.route_id)
    print(f"\ndusk run with the dusk experience: {run['metrics']}")
    assert run["state"] == "completed", run["stop_reason"]
    assert run["experiences"] == [kept["id"]]
    samples = stack.runtime.store.run_samples(run["run_id"], images=False)
    used_a = np.array([s.diagnostics["experience_a"] for s in samples])
    share = float(np.mean(used_a == 1))
    print(f"frames using the dusk experience at A: {share:.0%} of {used_a.size}")
    assert share > 0.6
    best = np.array([s.diagnostics["experience_best"] for s in samples])
    assert best.shape[1] == 2 and np.median(best[:, 1]) > np.median(best[:, 0])
    if "lateral_cm" in run["metrics"]:
        assert run["metrics"]["lateral_cm"]["max"] <= 15.0
    report = replay_run(stack.runtime.store, run["run_id"])
    assert report.identical, report.to_json()
    assert report.experiences == (kept["id"],) and report.frames == len(samples)
    # the kept run's recorded steps go; the experience (its own copies) stays usable
    assert stack.runtime.store.drop_run_samples(stack.dusk_run_id) > 0
    again = replay_run(stack.runtime.store, run["run_id"])
    assert again.identical, again.to_json()


def test_a_run_may_opt_out_of_experiences_or_name_them(
    stack: Stack, kept: dict[str, Any]
) -> None:
    c = stack.client
    _reset(c, 0.0, DUSK)
    for bad in (1, "yes", [0], [kept["id"] + 1000]):
        r = c.post("/api/runs", json={"route_id": stack.route_id, "experiences": bad})
        assert r.status_code == 422, (bad, r.text)
    assert "not experiences of route" in r.json()["detail"]
    r = c.post("/api/runs", json={"route_id": stack.route_id, "experiences": False})
    assert r.status_code == 200, r.text
    run_id = r.json()["run_id"]
    assert c.get(f"/api/runs/{run_id}").json()["experiences"] == []
    c.post(f"/api/runs/{run_id}/stop")
    samples = stack.runtime.store.run_samples(run_id, images=False)
    assert all("experience_best" not in s.diagnostics for s in samples)
    assert all(s.diagnostics["experience_a"] == 0 for s in samples)


def test_keeping_refuses_what_is_no_experience_of_the_route(
    stack: Stack, kept: dict[str, Any]
) -> None:
    c = stack.client
    route, exp_id = stack.route_id, kept["id"]
    assert c.post("/api/routes/9999/experiences", json={"run_id": 1}).status_code == 404
    r = c.post(f"/api/routes/{route}/experiences", json={"run_id": 9999})
    assert r.status_code == 404 and "no run 9999" in r.json()["detail"]
    r = c.post(f"/api/routes/{route}/experiences", json={"run_id": "x"})
    assert r.status_code == 422
    r = c.post(f"/api/routes/{route}/experiences", json={"run_id": 1, "extra": 1})
    assert r.status_code == 422
    r = c.post(f"/api/routes/{stack.other_route_id}/experiences",
               json={"run_id": stack.dusk_run_id})
    assert r.status_code == 409 and "not route" in r.json()["detail"]
    r = c.post(f"/api/routes/{route}/experiences", json={"run_id": stack.dusk_run_id})
    assert r.status_code == 409 and "kept already" in r.json()["detail"]
    # a run that ended at 6 m of 15 m completed, but covers too little of the route
    short = _run(c, route, to_m=6.0, experiences=False)
    assert short["state"] == "completed", short["stop_reason"]
    r = c.post(f"/api/routes/{route}/experiences", json={"run_id": short["run_id"]})
    assert r.status_code == 422 and "covers too little" in r.json()["detail"], r.text
    assert "places" in r.json()["detail"]
    # a stopped run
    _reset(c, 0.0, DUSK)
    stopped = c.post("/api/runs", json={"route_id": route, "experiences": False}).json()
    c.post(f"/api/runs/{stopped['run_id']}/stop")
    r = c.post(f"/api/routes/{route}/experiences", json={"run_id": stopped["run_id"]})
    assert r.status_code == 409 and "did not complete" in r.json()["detail"]
    # not while a run navigates with it
    _reset(c, 0.0, DUSK)
    active = c.post("/api/runs", json={"route_id": route}).json()["run_id"]
    r = c.delete(f"/api/routes/{route}/experiences/{exp_id}")
    assert r.status_code == 409 and "in use" in r.json()["detail"]
    # nor keeping one while the robot is under way (seconds of CPU)
    r = c.post(f"/api/routes/{route}/experiences", json={"run_id": short["run_id"]})
    assert r.status_code == 409 and "while repeating" in r.json()["detail"], r.text
    c.post(f"/api/runs/{active}/stop")
    # deleting: another route's id, an unknown id, then the experience itself
    assert c.delete(f"/api/routes/{stack.other_route_id}/experiences/{exp_id}").status_code == 404
    assert c.delete(f"/api/routes/{route}/experiences/{exp_id + 1000}").status_code == 404
    r = c.delete(f"/api/routes/{route}/experiences/{exp_id}")
    assert r.status_code == 200 and r.json()["id"] == exp_id
    assert c.get(f"/api/routes/{route}/experiences").json() == []
    assert c.delete(f"/api/routes/{route}/experiences/{exp_id}").status_code == 404
    assert c.get("/api/routes/9999/experiences").status_code == 404
    assert math.isfinite(kept["created_unix_s"])
