"""The experiment matrices of `retrace eval`: which route, condition, method and disturbance.

Pure data: nothing here touches the simulator. The paper's experiments (Zhang & Kleeman,
section V) map onto groups:

- ``lighting``: Table I, 23 times of day / weather on the ~322 m "medium" route;
- ``ground_truth``: Table II, 9 conditions, lateral and along-route error at waypoints;
- ``occlusion``: pedestrians (Fig. 16) and the market (Fig. 21);
- ``long``: the ~732 m "long" route under 7 conditions (section V-D);
- ``odometry``: systematic slip and wheel-radius error during the repeat (beyond the paper);
- ``network``: the paper's future work (issue 16): reverse runs of the 322 m route under the
  Table II conditions, each starting where teaching ended (so it turns round on the spot
  first), forward runs starting at 10 places along it, and missions over the campus
  network of four routes (`NETWORK_ROUTES`, taught into one database) under three
  conditions (`MISSIONS`, `MISSION_CONDITIONS`);
- ``experiences`` (issue 18): the "short" route taught at 12:37 with runs at 16:47 dusk and
  13:57 overcast kept as experiences (`EXPERIENCE_ROUTE`, `KEPT_CONDITIONS`), repeated
  under the hardest conditions (`HARD_CASES`: low sun, late dusk, a changed scene, late
  autumn, +4 EV exposure, people covering 0.4 of the view) with the teaching alone
  (`experiences` 1) and with both experiences (3), and each of `SELF_KEPT_CASES` once more
  on the route taught anew with one run kept under that case (2);
- ``quick``: the reduced CI set on the ~50 m "short" route;
- ``sweep``: one disturbance at a time along an axis (`server.eval.sweeps`).

Every route is taught once under `TEACH_CONDITION` (12:37, sunny) and every experiment is
run with both methods (``zk`` and the ``matsumoto`` baseline) on the same world.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

from server.sim.conditions import TABLE_I as SIM_TABLE_I

Method = Literal["zk", "matsumoto"]
METHODS: tuple[Method, ...] = ("zk", "matsumoto")
Occluders = Literal["none", "pedestrians", "market"]
GROUPS: tuple[str, ...] = (
    "quick", "lighting", "ground_truth", "occlusion", "long", "indoor", "odometry", "network",
    "experiences", "selection", "sweep",
)  # fmt: skip
#: A route name with this suffix is the world route before it, taught together with the
#: runs kept as its experiences (`server.eval.experiences_eval`); followed by "-" and a
#: `HARD_CASES` slug, the one run kept is under that hard case itself (`kept_runs`).
EXPERIENCES_SUFFIX = "+experiences"
#: A route name with this suffix is the world route before it, taught the same way but
#: with its references placed by the adaptive selection (`core.adaptive_selection`).
ADAPTIVE_SUFFIX = "+adaptive"


#: A route name ending in this and a number is the route before it taught and repeated on
#: ground of that terrain amplitude (`TerrainParams.amplitude`, 1 = `campus`): the
#: ``terrain`` sweep, whose ground is the same at teaching as at repeating. It goes last,
#: after any other suffix (`terrain_route`).
TERRAIN_SUFFIX = "+terrain"
MAX_TERRAIN = 8.0


def terrain_route(route: str, amplitude: float) -> str:
    """`route` on ground of terrain `amplitude` (x the `campus` preset's, 0..`MAX_TERRAIN`)."""
    if not 0.0 <= amplitude <= MAX_TERRAIN:
        raise ValueError(f"terrain amplitude must be in [0, {MAX_TERRAIN:g}], got {amplitude}")
    return f"{route}{TERRAIN_SUFFIX}{amplitude:g}"


def route_terrain(route: str) -> float | None:
    """The terrain amplitude a route name asks for (`terrain_route`), None for the preset's.

    Raises
    ------
    ValueError
        For a terrain suffix without a number in 0..`MAX_TERRAIN` after it.
    """
    base, suffix, value = route.rpartition(TERRAIN_SUFFIX)
    if not suffix or not base:
        return None
    try:
        amplitude = float(value)
    except ValueError:
        amplitude = math.nan
    if not 0.0 <= amplitude <= MAX_TERRAIN:  # NaN fails too
        raise ValueError(
            f"route {route!r}: {TERRAIN_SUFFIX!r} must end the name, followed by an amplitude "
            f"in [0, {MAX_TERRAIN:g}]"
        )
    return amplitude


def _without_terrain(route: str) -> str:
    """`route` without its terrain suffix (`terrain_route`), which goes last."""
    return route.rpartition(TERRAIN_SUFFIX)[0] if route_terrain(route) is not None else route


def world_route(route: str) -> str:
    """The simulator world's route behind an evaluation route name (its suffixes off)."""
    route = _without_terrain(route)
    if is_experience_route(route):
        route = route.rpartition(EXPERIENCES_SUFFIX)[0]
    return route.removesuffix(ADAPTIVE_SUFFIX)


def is_experience_route(route: str) -> bool:
    """`route` is taught with runs kept as experiences: it ends (before any terrain suffix)
    in `EXPERIENCES_SUFFIX`, or in it, "-" and a case's slug."""
    _base, suffix, case = _without_terrain(route).rpartition(EXPERIENCES_SUFFIX)
    return bool(suffix) and (case == "" or (case.startswith("-") and len(case) > 1))
Direction = Literal["forward", "reverse"]
#: Start-anywhere runs of the ``network`` group: this many places spread along the route.
START_PLACES = 10
#: The `Experiment.route` of a mission: the campus network, `NETWORK_ROUTES` taught one
#: after the other into one database (the junction scans after each selection join them).
NETWORK = "network"
#: The campus world's network routes (`server.sim.world`), in teaching order.
NETWORK_ROUTES: tuple[str, ...] = ("mall", "south", "east", "north")

#: The ``indoor`` group's route: the long route's last 47 m, through the lab's door into its
#: cluttered hall (`server.sim.lab`; only in a world built with its interior).
INDOOR_ROUTE = "lab"
#: World routes that exist only in a world built with the lab's interior.
INDOOR_ROUTES: frozenset[str] = frozenset({INDOOR_ROUTE})

TEACH_TIME = "12:37"
TEACH_SKY = "sunny"


@dataclass(frozen=True, slots=True)
class Condition:
    """A time of day and sky as in the paper's tables.

    Attributes
    ----------
    time : str
        ``"H:MM"`` or ``"HH:MM"`` local time.
    sky : str
        ``"sunny"``, ``"partly-sunny"``, ``"overcast"`` or ``"dusk"``.
    """

    time: str
    sky: str

    def __post_init__(self) -> None:
        hours, sep, minutes = self.time.partition(":")
        if not (sep and hours.isdigit() and minutes.isdigit() and len(minutes) == 2):
            raise ValueError(f"condition time must be 'HH:MM', got {self.time!r}")
        if not (0 <= int(hours) < 24 and 0 <= int(minutes) < 60):
            raise ValueError(f"condition time out of range: {self.time!r}")
        if self.sky not in SKIES:
            raise ValueError(f"sky must be one of {sorted(SKIES)}, got {self.sky!r}")

    @property
    def name(self) -> str:
        """The simulator's condition name, ``"HH:MM-sky"`` (zero-padded hours)."""
        hours, _, minutes = self.time.partition(":")
        return f"{int(hours):02d}:{minutes}-{self.sky}"

    @property
    def weather(self) -> str:
        """The paper's weather column ("Sunny", "Partly Sunny", ...)."""
        return self.sky.replace("-", " ").title()


SKIES = frozenset({"sunny", "partly-sunny", "overcast", "dusk"})
TEACH_CONDITION = Condition(TEACH_TIME, TEACH_SKY)


def _conditions(rows: Iterable[tuple[str, str]]) -> tuple[Condition, ...]:
    return tuple(Condition(time, sky) for time, sky in rows)


#: Table I: the 23 lighting experiments on the 322 m route (exp. number = index + 1).
TABLE_I: tuple[Condition, ...] = _conditions(
    (time.removeprefix("0"), sky)
    for time, sky in SIM_TABLE_I  # the paper writes 9:14
)

#: Table II: the 9 ground-truth experiments (exp. number = index + 1).
TABLE_II: tuple[Condition, ...] = _conditions(
    [
        ("16:20", "overcast"),
        ("16:46", "overcast"),
        ("11:20", "overcast"),
        ("12:46", "sunny"),
        ("14:28", "sunny"),
        ("15:22", "sunny"),
        ("15:37", "sunny"),
        ("9:38", "sunny"),
        ("10:27", "sunny"),
    ]
)

#: The 732 m route's 7 conditions. The paper does not list them (Fig. 20 shows examples);
#: this spread of morning, noon, afternoon, overcast and dusk is our choice.
LONG_ROUTE: tuple[Condition, ...] = _conditions(
    [
        ("9:38", "sunny"),
        ("11:20", "overcast"),
        ("12:46", "sunny"),
        ("14:28", "sunny"),
        ("15:37", "sunny"),
        ("16:46", "overcast"),
        ("17:34", "dusk"),
    ]
)

#: The CI set on the short route: low morning sun and dusk, the two extremes of Table I
#: (2 conditions x 2 methods keeps `retrace eval --quick` within 3 minutes on 2 cores).
QUICK: tuple[Condition, ...] = _conditions([("9:14", "sunny"), ("16:47", "dusk")])


@dataclass(frozen=True, slots=True)
class OdometryCorruption:
    """A systematic odometry error applied during the repeat only (not while teaching).

    Attributes
    ----------
    left_slip, right_slip : float
        Extra fractional loss of wheel travel (0.05 = the wheel moves 5 % less than the
        encoder reports).
    left_radius_error, right_radius_error : float
        Fractional error of the wheel radius the odometry assumes (0.02 = encoders report
        2 % more travel than the wheel makes).
    rough_slip : float
        Rough ground: each wheel loses a random, half-normal fraction of its travel with this
        scale, drawn anew per metre-square cell (`server.sim.robot_model`). Unlike the
        constant errors above it is a random turn disturbance that changes every metre.
    """

    left_slip: float = 0.0
    right_slip: float = 0.0
    left_radius_error: float = 0.0
    right_radius_error: float = 0.0
    rough_slip: float = 0.0

    def __post_init__(self) -> None:
        for name in ("left_slip", "right_slip"):
            value = getattr(self, name)
            if not 0.0 <= value < 0.5:
                raise ValueError(f"{name} must be in [0, 0.5), got {value}")
        for name in ("left_radius_error", "right_radius_error"):
            value = getattr(self, name)
            if not -0.2 < value < 0.2:
                raise ValueError(f"{name} must be in (-0.2, 0.2), got {value}")
        if not 0.0 <= self.rough_slip < 0.2:
            raise ValueError(f"rough_slip must be in [0, 0.2), got {self.rough_slip}")

    @property
    def is_identity(self) -> bool:
        return not any(
            (
                self.left_slip,
                self.right_slip,
                self.left_radius_error,
                self.right_radius_error,
                self.rough_slip,
            )
        )

    def encoder_scale(self) -> tuple[float, float]:
        """Reported / true wheel travel for (left, right): the combined systematic error
        (without `rough_slip`, which varies along the way)."""
        left = (1.0 + self.left_radius_error) / (1.0 - self.left_slip)
        right = (1.0 + self.right_radius_error) / (1.0 - self.right_slip)
        return left, right

    def label(self) -> str:
        parts = []
        if self.left_slip or self.right_slip:
            parts.append(f"slip L{self.left_slip:.0%} R{self.right_slip:.0%}")
        if self.left_radius_error or self.right_radius_error:
            parts.append(f"radius L{self.left_radius_error:+.0%} R{self.right_radius_error:+.0%}")
        if self.rough_slip:
            parts.append(f"rough ground {self.rough_slip:.0%}")
        return ", ".join(parts) or "none"


NO_CORRUPTION = OdometryCorruption()


@dataclass(frozen=True, slots=True)
class Disturbance:
    """What a robustness sweep changes in the repeat (not while teaching); zero = default.

    Attributes
    ----------
    occlusion : float
        Fraction of the panorama covered by people standing beside the route (0..0.9;
        `server.eval.disturbed_sim` measures what they cover).
    exposure_stops : float
        Offset of the auto-gain target from the teaching camera's (EV; + brighter).
    start_offset_m : float
        Start this far left of the taught start, same heading (m; - right).
    speed_mps : float or None
        Straight-section speed (m/s; turns at the paper's 0.45/0.60 of it); None: the paper's.
    structure : float
        Fraction of the scene's movable things changed (0..1; needs a simulator feature).
    season : float
        How much later in the year (0 = as taught, 1 = late autumn: bare trees, dry lawn;
        `server.sim.world_change`).
    """

    occlusion: float = 0.0
    exposure_stops: float = 0.0
    start_offset_m: float = 0.0
    speed_mps: float | None = None
    structure: float = 0.0
    season: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.occlusion <= 0.9:
            raise ValueError(f"occlusion must be in [0, 0.9], got {self.occlusion}")
        if not abs(self.exposure_stops) <= 6.0:
            raise ValueError(f"exposure_stops must be in [-6, 6], got {self.exposure_stops}")
        if not abs(self.start_offset_m) <= 3.0:
            raise ValueError(f"start_offset_m must be in [-3, 3], got {self.start_offset_m}")
        if self.speed_mps is not None and not 0.05 <= self.speed_mps <= 1.5:
            raise ValueError(f"speed_mps must be in [0.05, 1.5], got {self.speed_mps}")
        if not 0.0 <= self.structure <= 1.0:
            raise ValueError(f"structure must be in [0, 1], got {self.structure}")
        if not 0.0 <= self.season <= 1.0:
            raise ValueError(f"season must be in [0, 1], got {self.season}")

    def start_pose(self, x_m: float, y_m: float, theta_deg: float) -> tuple[float, float, float]:
        """(x m, y m, heading deg) of a start `start_offset_m` to the left of the given one."""
        theta = math.radians(theta_deg)
        off = self.start_offset_m
        return x_m - off * math.sin(theta), y_m + off * math.cos(theta), theta_deg

    def sim_features(self) -> dict[str, float]:
        """``{SimHardware keyword: value}`` of the non-zero fields in `SIM_FEATURES`."""
        return {kw: getattr(self, name) for name, kw in SIM_FEATURES.items() if getattr(self, name)}

    def label(self) -> str:
        parts = [
            f"{name} {value:g}"
            for name, value in (
                ("occlusion", self.occlusion),
                ("exposure", self.exposure_stops),
                ("start offset", self.start_offset_m),
                ("structure", self.structure),
                ("season", self.season),
            )
            if value
        ]
        if self.speed_mps is not None:
            parts.append(f"speed {self.speed_mps:g}")
        return ", ".join(parts) or "none"


NO_DISTURBANCE = Disturbance()

#: `Disturbance` fields the simulator has to provide, and the `SimHardware` keyword each
#: becomes (`Disturbance.sim_features`).
SIM_FEATURES: dict[str, str] = {"structure": "scene_change", "season": "season"}

#: Beyond the paper: errors that do NOT repeat between teaching and repeating.
ODOMETRY_CASES: tuple[tuple[str, OdometryCorruption], ...] = (
    ("slip-both-5pct", OdometryCorruption(left_slip=0.05, right_slip=0.05)),
    ("slip-left-3pct", OdometryCorruption(left_slip=0.03)),
    ("radius-right-2pct", OdometryCorruption(right_radius_error=0.02)),
    ("radius-both-3pct", OdometryCorruption(left_radius_error=0.03, right_radius_error=0.03)),
    ("rough-1pct", OdometryCorruption(rough_slip=0.01)),
    ("rough-3pct", OdometryCorruption(rough_slip=0.03)),
)


@dataclass(frozen=True, slots=True)
class Mission:
    """A mission of the ``network`` group: the robot is put on route `start_route` at
    `start_m` (m of true arclength along its taught path), facing the way it was taught,
    and sent to route `goal_route` at `goal_m` (m of true arclength) through
    `POST /api/missions`' service.

    Attributes
    ----------
    slug : str
        Short name (``"south-to-mall"``).
    start_route, goal_route : str
        Routes of the taught network (`NETWORK_ROUTES` in the matrix).
    start_m, goal_m : float
        Along their true taught paths (m).
    expected : tuple of (route, direction)
        The legs the planner should choose (the summary reports the plan it chose).
    """

    slug: str
    start_route: str
    start_m: float
    goal_route: str
    goal_m: float
    expected: tuple[tuple[str, Direction], ...]

    def __post_init__(self) -> None:
        if not (self.start_m >= 0 and self.goal_m >= 0):
            raise ValueError("mission start_m and goal_m must be >= 0")

    @property
    def label(self) -> str:
        legs = ", ".join(f"{r} {'fwd' if d == 'forward' else 'rev'}" for r, d in self.expected)
        start = f"{self.start_route} {self.start_m:g} m"
        return f"{start} -> {self.goal_route} {self.goal_m:g} m ({legs})"


#: The missions: together they use every route, each has a leg in reverse (a turn-around
#: on the spot where it starts) and a junction hand-over at (140, 0) or (200, 100).
MISSIONS: tuple[Mission, ...] = (
    Mission("south-to-mall", "south", 30.0, "mall", 100.0,
            (("south", "reverse"), ("mall", "reverse"))),
    Mission("east-to-south", "east", 40.0, "south", 30.0,
            (("east", "reverse"), ("south", "forward"))),
    Mission("north-to-east", "north", 30.0, "east", 120.0,
            (("north", "reverse"), ("east", "reverse"))),
    Mission("mall-to-north", "mall", 110.0, "north", 20.0,
            (("mall", "forward"), ("east", "forward"), ("north", "forward"))),
)  # fmt: skip

#: The missions' conditions: sunny at another time than teaching, overcast, dusk.
MISSION_CONDITIONS: tuple[Condition, ...] = _conditions(
    [("14:28", "sunny"), ("16:46", "overcast"), ("17:34", "dusk")]
)


@dataclass(frozen=True, slots=True)
class Experiment:
    """One closed-loop run: a taught route repeated under one condition with one method.

    Attributes
    ----------
    group : str
        One of `GROUPS`.
    name : str
        Unique within a matrix for a given method, e.g. ``"lighting/03"``.
    route : str
        The world's route name ("short", "medium", "long").
    condition : Condition
        Lighting during the repeat.
    method : Method
        ``"zk"`` or ``"matsumoto"``.
    occluders : Occluders
        Dynamic occluders present during the repeat only.
    corruption : OdometryCorruption
        Systematic odometry error during the repeat only.
    disturbance : Disturbance
        What else differs from teaching during the repeat (the sweeps).
    waypoint_spacing_m : float
        Ground-truth waypoint spacing along the taught path (m).
    label : str
        Human-readable row label (the paper's experiment number, etc.).
    direction : Direction
        The way the route is followed; a reverse run drives back to the route's start.
    start_m : float, optional
        Where the robot is put before the run, along the true taught path (m), facing the
        way it was taught; None: the route's start (forward) or where teaching ended
        (reverse: the run turns round on the spot first).
    mission : Mission, optional
        A mission over the taught network (`route` is then `NETWORK`) instead of one run.
    experiences : int
        What the run navigates with: 1 the teaching alone, more the teaching and every
        experience kept on the route (`route` is then an `is_experience_route`).
    """

    group: str
    name: str
    route: str
    condition: Condition
    method: Method
    occluders: Occluders = "none"
    corruption: OdometryCorruption = field(default=NO_CORRUPTION)
    disturbance: Disturbance = field(default=NO_DISTURBANCE)
    waypoint_spacing_m: float = 10.0
    label: str = ""
    direction: Direction = "forward"
    start_m: float | None = None
    mission: Mission | None = None
    experiences: int = 1

    def __post_init__(self) -> None:
        if self.experiences < 1:
            raise ValueError(f"experiences must be >= 1, got {self.experiences}")
        if self.experiences > 1 and not is_experience_route(self.route):
            raise ValueError(f"runs with experiences need a route with {EXPERIENCES_SUFFIX}")
        if (self.mission is not None) != (self.route == NETWORK):
            raise ValueError(f"a mission's route is {NETWORK!r}, and only a mission's")
        if self.group not in GROUPS:
            raise ValueError(f"group must be one of {GROUPS}, got {self.group!r}")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.occluders not in ("none", "pedestrians", "market"):
            raise ValueError(f"unknown occluders {self.occluders!r}")
        if not self.waypoint_spacing_m > 0:
            raise ValueError("waypoint_spacing_m must be > 0")
        if self.direction not in ("forward", "reverse"):
            raise ValueError(f"direction must be forward or reverse, got {self.direction!r}")
        if self.start_m is not None and not self.start_m >= 0:
            raise ValueError(f"start_m must be >= 0, got {self.start_m}")

    @property
    def key(self) -> str:
        """Unique id across methods: ``"lighting/03:zk"``."""
        return f"{self.name}:{self.method}"

    @property
    def teach_key(self) -> str:
        """Experiments with the same teach key share one taught route."""
        return self.route

    @property
    def world_route(self) -> str:
        """The simulator world's route it runs on."""
        return world_route(self.route)


def _both(
    group: str, name: str, route: str, condition: Condition, **kwargs: object
) -> list[Experiment]:
    return [
        Experiment(group, name, route, condition, method, **kwargs)  # type: ignore[arg-type]
        for method in METHODS
    ]


def quick_matrix() -> tuple[Experiment, ...]:
    """The CI set: the short route under `QUICK` conditions, both methods."""
    out: list[Experiment] = []
    for i, condition in enumerate(QUICK, start=1):
        out += _both(
            "quick",
            f"quick/{i:02d}",
            "short",
            condition,
            waypoint_spacing_m=5.0,
            label=f"Q{i}",
        )
    return tuple(out)


def full_matrix() -> tuple[Experiment, ...]:
    """Every experiment of the paper's section V (+ odometry corruption), both methods."""
    out: list[Experiment] = []
    for i, c in enumerate(TABLE_I, start=1):
        out += _both("lighting", f"lighting/{i:02d}", "medium", c, label=f"Exp. {i}")
    for i, c in enumerate(TABLE_II, start=1):
        out += _both("ground_truth", f"ground_truth/{i}", "medium", c, label=f"Exp. {i}")
    pedestrians = Condition("13:13", "sunny")
    out += _both(
        "occlusion",
        "occlusion/pedestrians",
        "medium",
        pedestrians,
        occluders="pedestrians",
        label="pedestrians",
    )
    market = Condition("11:17", "sunny")
    out += _both(
        "occlusion", "occlusion/market", "medium", market, occluders="market", label="market"
    )
    for i, c in enumerate(LONG_ROUTE, start=1):
        out += _both("long", f"long/{i}", "long", c, label=f"Exp. {i}")
    for i, c in enumerate(LONG_ROUTE, start=1):  # the long route's last 47 m, into the lab
        out += _both(
            "indoor", f"indoor/{i}", INDOOR_ROUTE, c, waypoint_spacing_m=5.0, label=f"Exp. {i}"
        )
    odo = Condition("12:46", "sunny")
    for case, corruption in ODOMETRY_CASES:
        out += _both(
            "odometry", f"odometry/{case}", "medium", odo, corruption=corruption, label=case
        )
    return tuple(
        out + network_experiments() + experience_experiments() + selection_experiments()
    )


def network_experiments(route: str = "medium", length_m: float = 322.0) -> list[Experiment]:
    """The ``network`` group: reverse runs of `route` under the Table II conditions from
    where teaching ended, and forward runs from `START_PLACES` places spread over its first
    `length_m` (m) minus 30 m (a run needs some route ahead to be measured on)."""
    out: list[Experiment] = []
    for i, c in enumerate(TABLE_II, start=1):
        out += _both(
            "network",
            f"network/reverse-{i}",
            route,
            c,
            direction="reverse",
            label=f"reverse, Exp. {i}",
        )
    anywhere = Condition("12:46", "sunny")
    step = (length_m - 30.0) / START_PLACES
    for k in range(START_PLACES):
        at = round(step * (k + 0.5), 1)
        out += _both(
            "network",
            f"network/start-{at:g}m",
            route,
            anywhere,
            start_m=at,
            label=f"start at {at:g} m",
        )
    return out + mission_experiments()


#: The ``experiences`` group's route (the short one: runs of its 50 m take ~1.5 min each).
EXPERIENCE_ROUTE = "short" + EXPERIENCES_SUFFIX
#: Runs kept as experiences after teaching, in this order (issue 18).
KEPT_CONDITIONS: tuple[Condition, ...] = (
    Condition("16:47", "dusk"), Condition("13:57", "overcast"),
)
#: The hard repeats of the ``experiences`` group: (slug, condition, disturbance).
HARD_CASES: tuple[tuple[str, Condition, Disturbance], ...] = (
    ("low-sun", Condition("9:14", "sunny"), NO_DISTURBANCE),
    ("dusk", Condition("17:57", "dusk"), NO_DISTURBANCE),
    ("changed-scene", Condition("12:46", "sunny"), Disturbance(structure=1.0)),
    ("late-autumn", Condition("12:46", "sunny"), Disturbance(season=1.0)),
    # the appearance axes' hardest points in the --quick sweeps under `campus`: ZK's
    # worst exposure (+4 EV: 12.9 cm) and the baseline's breaking occlusion (0.4)
    ("brighter-4ev", Condition("12:46", "sunny"), Disturbance(exposure_stops=4.0)),
    ("crowd-0.4", Condition("12:46", "sunny"), Disturbance(occlusion=0.4)),
)


#: Hard cases repeated once more with the teaching and one run kept under that case itself
#: (ours, beyond the issue's two lights: an experience of the disturbance, VT&R3's use).
SELF_KEPT_CASES: tuple[str, ...] = ("brighter-4ev",)


def kept_runs(route: str) -> tuple[tuple[Condition, Disturbance], ...]:
    """The (condition, disturbance) of each run kept as an experience when `route` (an
    `is_experience_route`) is taught: `KEPT_CONDITIONS` as taught, or one run under the
    hard case named after the suffix (``short+experiences-brighter-4ev``)."""
    if not is_experience_route(route):
        raise ValueError(f"{route!r} is not a route with {EXPERIENCES_SUFFIX}")
    case = _without_terrain(route).rpartition(EXPERIENCES_SUFFIX)[2].removeprefix("-")
    if not case:
        return tuple((c, NO_DISTURBANCE) for c in KEPT_CONDITIONS)
    for slug, condition, disturbance in HARD_CASES:
        if slug != case:
            continue
        if disturbance.start_offset_m or disturbance.speed_mps is not None:
            # `experiences_eval` repeats a kept run from the start at the paper's speeds
            raise ValueError(f"route {route!r}: a run is not kept under a start offset or speed")
        return ((condition, disturbance),)
    raise ValueError(f"route {route!r}: no hard case {case!r}")


def experience_experiments(route: str = EXPERIENCE_ROUTE) -> list[Experiment]:
    """The ``experiences`` group: every `HARD_CASES` repeat with the teaching alone and with
    the teaching plus the `KEPT_CONDITIONS` experiences, and each `SELF_KEPT_CASES` one with
    the teaching plus a run kept under it, both methods."""
    out: list[Experiment] = []
    for slug, condition, disturbance in HARD_CASES:
        variants = [(f"{slug}-e{n}", route, n) for n in (1, 1 + len(kept_runs(route)))]
        if slug in SELF_KEPT_CASES:
            own = f"{route}-{slug}"
            n = 1 + len(kept_runs(own))
            variants.append((f"{slug}-self-e{n}", own, n))
        for name, taught_as, n in variants:
            out += _both(
                "experiences",
                f"experiences/{name}",
                taught_as,
                condition,
                disturbance=disturbance,
                experiences=n,
                waypoint_spacing_m=5.0,
                label=f"{name.rsplit('-e', 1)[0]}, {n} experience{'s' if n > 1 else ''}",
            )
    return out


#: The ``selection`` group's routes: the 50 m one between facades, the 322 m one in the open,
#: and the 47 m one into the lab's cluttered hall (under a preset with the interior).
SELECTION_ROUTES: tuple[str, ...] = ("short", "medium", INDOOR_ROUTE)
#: ... repeated under these lights (the teaching's noon and the two hard ends of the day).
SELECTION_CONDITIONS: tuple[Condition, ...] = (
    Condition("12:46", "sunny"), Condition("9:14", "sunny"), Condition("17:57", "dusk"),
)  # fmt: skip


def selection_experiments(
    routes: Sequence[str] = SELECTION_ROUTES,
    conditions: Sequence[Condition] = SELECTION_CONDITIONS,
) -> list[Experiment]:
    """The ``selection`` group (issue 18): each route taught once with the fixed 35 cm / 5
    deg selection and once with the adaptive one (the same scripted teaching), each repeated
    under each of `conditions` by ZK, whose references they are (the baseline is left out
    to halve the cost)."""
    out: list[Experiment] = []
    for route in routes:
        for mode, taught in (("fixed", route), ("adaptive", route + ADAPTIVE_SUFFIX)):
            for i, c in enumerate(conditions, start=1):
                name = f"selection/{route}-{mode}-{i}"
                label = f"{route}, {mode}"
                out.append(
                    Experiment(
                        "selection", name, taught, c, "zk", waypoint_spacing_m=5.0, label=label
                    )
                )
    return out


def mission_experiments(
    missions: Sequence[Mission] = MISSIONS,
    conditions: Sequence[Condition] = MISSION_CONDITIONS,
) -> list[Experiment]:
    """The ``network`` group's missions: each of `missions` under each of `conditions`,
    both methods, on the taught campus network (`NETWORK`)."""
    out: list[Experiment] = []
    for mission in missions:
        for i, c in enumerate(conditions, start=1):
            out += _both(
                "network",
                f"network/mission-{mission.slug}-{i}",
                NETWORK,
                c,
                mission=mission,
                label=f"{mission.slug}, {c.time} {c.sky}",
            )
    return out


def matrix(quick: bool) -> tuple[Experiment, ...]:
    """`quick_matrix()` or `full_matrix()`."""
    return quick_matrix() if quick else full_matrix()


def routes_needed(experiments: Iterable[Experiment]) -> tuple[str, ...]:
    """Distinct routes to teach, in first-use order."""
    seen: dict[str, None] = {}
    for experiment in experiments:
        seen.setdefault(experiment.route, None)
    return tuple(seen)


def resolve_condition(condition: Condition, available: Iterable[str]) -> str:
    """The simulator's name for `condition`, tolerant of hour padding and sky spelling.

    Raises
    ------
    ValueError
        If no available condition matches (the message lists the available names).
    """
    names = list(available)

    def canon(name: str) -> str:
        time, _, sky = name.partition("-")
        hours, _, minutes = time.partition(":")
        hours = hours.lstrip("0") or "0"
        return f"{hours}:{minutes}-{sky.replace('_', '-').replace(' ', '-').lower()}"

    wanted = canon(condition.name)
    for name in names:
        if canon(name) == wanted:
            return name
    raise ValueError(f"simulator has no condition {condition.name!r}; available: {names}")


def pair_by_name(
    items: Sequence[Experiment],
) -> Mapping[str, Mapping[str, Experiment]]:
    """``{name: {method: experiment}}``: the two methods of each experiment side by side."""
    out: dict[str, dict[str, Experiment]] = {}
    for item in items:
        out.setdefault(item.name, {})[item.method] = item
    return out


def with_method(experiment: Experiment, method: Method) -> Experiment:
    """The same experiment run with the other method."""
    return replace(experiment, method=method)
