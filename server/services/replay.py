"""Offline verification (paper Section V): re-run a recorded run through the current code.

Every run records, per navigator step, the panorama and odometry increment it fed the
navigator and the decisions it made. `replay_run` rebuilds the route from the same stored
reference set, steps a fresh navigator through the recorded inputs, applies the same
decision rules (`server.services.run.decide`) and compares, step by step, the navigator's
command, progress, along-route estimate, localisation verdict, end-of-route verdict and the
command sent after the speed schedule, and the experience each step used at A and B and at
every compared reference (issue 18: the run's experiences, named in its `info`, are loaded
again; a run whose experience was deleted cannot be replayed). With unchanged code and
parameters a replay reproduces every decision exactly; after a change it says where
behaviour differs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from core.params import NavParams
from core.types import OdometryIncrement
from server.services.errors import InvalidRequest, NotFound
from server.services.experiences import load_experiences
from server.services.params import ServiceParams
from server.services.references import load_route
from server.services.run import DECIDED_FINISHES, Decision, decide
from server.services.safety import SafetyStop
from server.store import RecordNotFound, RouteStore, RunSample
from server.store.db import RunRecord

if TYPE_CHECKING:
    from core.navigator import Navigator, NavState, StepOutput

#: Compared per step: (name, recorded sample attribute).
COMPARED: tuple[str, ...] = (
    "cmd_v_mps",
    "cmd_omega_radps",
    "sent_v_mps",
    "sent_omega_radps",
    "progress",
    "distance_m",
    "localisation_ok",
    "at_end",
)
#: Compared per step when the recording has them: recorded diagnostics entries.
COMPARED_DIAGNOSTICS: tuple[str, ...] = ("experience_a", "experience_b", "ref_experiences")


@dataclass(frozen=True, slots=True)
class Difference:
    """One decision that differs: step, quantity, recorded and replayed values."""

    seq: int
    name: str
    recorded: Any
    replayed: Any


@dataclass(frozen=True, slots=True)
class ReplayReport:
    """Outcome of a replay.

    Attributes
    ----------
    run_id, frames:
        The run and how many recorded steps were replayed.
    identical:
        Every compared decision equal (within `tolerance`) and the same finish.
    differing_steps:
        Number of steps with at least one difference.
    first:
        The first differences found (at most `max_listed`).
    max_abs_diff:
        Largest absolute difference per numeric quantity.
    recorded_finish, replayed_finish:
        How the run ended (stop code or "completed") vs how the replay would end it.
    frames_per_s:
        Replay speed (wall clock), including decoding the recorded panoramas.
    """

    run_id: int
    frames: int
    identical: bool
    differing_steps: int
    first: tuple[Difference, ...]
    max_abs_diff: dict[str, float]
    recorded_finish: str | None
    replayed_finish: str | None
    frames_per_s: float
    params_source: str = "recorded"
    notes: list[str] = field(default_factory=list)
    experiences: tuple[int, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {
            "run_id": self.run_id,
            "frames": self.frames,
            "identical": self.identical,
            "differing_steps": self.differing_steps,
            "first_differences": [
                {"seq": d.seq, "name": d.name, "recorded": d.recorded, "replayed": d.replayed}
                for d in self.first
            ],
            "max_abs_diff": self.max_abs_diff,
            "recorded_finish": self.recorded_finish,
            "replayed_finish": self.replayed_finish,
            "frames_per_s": round(self.frames_per_s, 1),
            "params_source": self.params_source,
            "experiences": list(self.experiences),
        }


def recorded_start(nav: Navigator, info: dict[str, Any]) -> NavState:
    """The navigator state a recorded run started from (its `info`: where on the route and
    at which heading to it), so every re-run of its steps begins where the run did."""
    return nav.initial_state(
        float(info.get("start_distance_m", 0.0)),
        start_sigma_m=float(info.get("start_sigma_m", 0.0)),
        theta_delta_rad=float(info.get("start_theta_delta_rad", 0.0)),
    )


def _finish_name(finish: str | SafetyStop | None) -> str | None:
    if isinstance(finish, SafetyStop):
        return finish.code.value
    return finish


@dataclass
class _Comparison:
    """Step-by-step comparison of recorded and replayed decisions."""

    tolerance: float
    max_listed: int
    diffs: list[Difference] = field(default_factory=list)
    differing: int = 0
    max_abs: dict[str, float] = field(default_factory=dict)

    def add(self, sample: RunSample, replayed: dict[str, Any]) -> None:
        step_differs = False
        for name in COMPARED:
            a, b = getattr(sample, name), replayed[name]
            if isinstance(a, bool):
                same = a == b
            else:
                delta = abs(float(a) - float(b))
                self.max_abs[name] = max(self.max_abs.get(name, 0.0), delta)
                same = delta <= self.tolerance
            if not same:
                step_differs = True
                if len(self.diffs) < self.max_listed:
                    self.diffs.append(Difference(sample.seq, name, a, b))
        for name in COMPARED_DIAGNOSTICS:
            a = sample.diagnostics.get(name)  # None: recorded before experiences, or none
            b = replayed[name]
            if name == "ref_experiences" and a is None and any(b):
                a = [0] * len(b)  # recorded without experiences: the teaching throughout
            if a is not None and a != b:
                step_differs = True
                if len(self.diffs) < self.max_listed:
                    self.diffs.append(Difference(sample.seq, name, a, b))
        self.differing += step_differs


def _replayed(out: StepOutput, decision: Decision) -> dict[str, Any]:
    """The compared quantities of one replayed step (names as in `COMPARED`)."""
    return {
        "cmd_v_mps": out.command.v_mps,
        "cmd_omega_radps": out.command.omega_radps,
        "sent_v_mps": decision.send.v_mps,
        "sent_omega_radps": decision.send.omega_radps,
        "progress": float(out.progress),
        "distance_m": float(out.diagnostics.distance_m),
        "localisation_ok": bool(out.localisation_ok),
        "at_end": bool(out.at_end),
        "experience_a": int(out.diagnostics.experience_a),
        "experience_b": int(out.diagnostics.experience_b),
        "ref_experiences": [int(e) for e in out.diagnostics.ref_experiences],
    }


def _load(store: RouteStore, run_id: int) -> RunRecord:
    try:
        rec = store.run(run_id)
    except RecordNotFound as error:
        raise NotFound(str(error)) from error
    if rec.info.get("samples_dropped"):
        raise InvalidRequest(
            f"run {run_id}'s recorded steps were dropped ({rec.info['samples_dropped']} "
            "steps; `retrace eval` keeps them only with --keep-recordings): nothing to replay"
        )
    return rec


def _finishes_agree(recorded: str | None, replayed: str | None) -> bool:
    """A run stopped by `check_stops` or from outside (e-stop, camera, link, bumper...) has
    no navigator finish to reproduce; only the finishes `decide` makes are compared."""
    if recorded in DECIDED_FINISHES or replayed is not None:
        return recorded == replayed
    return True


def recorded_navigator(
    store: RouteStore, rec: RunRecord, nav_params: NavParams | None = None
) -> Navigator:
    """A navigator set up as run `rec` was: its direction's route (a reverse run's reverse
    route, `core.reverse`), the experiences it used, and `nav_params` or the parameters it
    recorded (`NavParams.from_recorded`). Not windowed: a replay reads no ahead."""
    from core.navigator import Navigator

    if nav_params is None:
        nav_params = NavParams.from_recorded(rec.params)
    route = load_route(store, rec.reference_set_id, direction=rec.info.get("direction", "forward"))
    exp_ids = [int(i) for i in rec.info.get("experiences", [])]
    exps, _ids = (
        load_experiences(store, route, rec.reference_set_id, exp_ids, windowed=False)
        if exp_ids
        else ((), ())
    )
    return Navigator(route, nav_params, experiences=exps)


def replay_run(
    store: RouteStore,
    run_id: int,
    *,
    nav_params: NavParams | None = None,
    params: ServiceParams | None = None,
    tolerance: float = 0.0,
    max_listed: int = 20,
) -> ReplayReport:
    """Replay recorded run `run_id` (see the module docstring).

    Parameters
    ----------
    nav_params:
        Navigation parameters to replay with; default the ones recorded with the run.
    params:
        Services parameters for the decision rules; default those recorded with the run.
    tolerance:
        Numeric differences up to this are "equal" (0: exact).
    """
    rec = _load(store, run_id)
    source = "recorded" if nav_params is None else "given"
    sparams = (
        params
        if params is not None
        else ServiceParams.from_dict(rec.info.get("service_params", {}))
    )
    nav = recorded_navigator(store, rec, nav_params)
    route = nav.route
    state = recorded_start(nav, rec.info)
    samples = store.run_samples(run_id)
    started_s = rec.info.get("started_clock_s")
    if started_s is None:
        started_s = samples[0].t_s if samples else 0.0
    comparison = _Comparison(tolerance, max_listed)
    loc_bad: float | None = None
    replayed_finish: str | None = None
    wall0 = time.perf_counter()
    for sample in samples:
        odom = OdometryIncrement(sample.odo_left_m, sample.odo_right_m, sample.odo_dtheta_rad)
        state, out = nav.step(state, sample.panorama, odom)
        decision = decide(
            out,
            t_s=sample.t_s,
            started_s=float(started_s),
            route_length_m=route.length_m,
            speed_limit_mps=float(sample.diagnostics.get("speed_limit_mps", float("inf"))),
            loc_bad_since_s=loc_bad,
            params=sparams,
            route=route,
            end_m=rec.info.get("end_m"),
        )
        loc_bad = decision.loc_bad_since_s
        comparison.add(sample, _replayed(out, decision))
        if decision.finish is not None and replayed_finish is None:
            replayed_finish = _finish_name(decision.finish)
    wall = time.perf_counter() - wall0
    recorded_finish = "completed" if rec.state == "completed" else rec.stop_code
    return ReplayReport(
        run_id=run_id,
        frames=len(samples),
        identical=comparison.differing == 0 and _finishes_agree(recorded_finish, replayed_finish),
        differing_steps=comparison.differing,
        first=tuple(comparison.diffs),
        max_abs_diff=comparison.max_abs,
        recorded_finish=recorded_finish,
        replayed_finish=replayed_finish,
        frames_per_s=len(samples) / wall if wall > 0 else float("inf"),
        params_source=source,
        experiences=tuple(int(i) for i in rec.info.get("experiences", [])),
    )
