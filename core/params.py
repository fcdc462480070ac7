"""Navigation parameters: one frozen, typed object, the paper's values by default.

`NavParams()` gives the values of Zhang & Kleeman (2009) where the paper states them, except
where a field's comment says "Ours": where the paper gives none (it calls them
"experimentally determined") or where we depart from it (e.g. the localisation's estimate).
Overrides come from a nested mapping (`NavParams.from_dict`); the shell reads them from a
TOML parameter file (`server.formats.read_nav_params`) holding one table
per group, e.g.::

    method = "zk"
    [selection]
    max_separation_m = 0.35
    [steering]
    gain = 1.5

Unknown keys raise `ValueError` (a typo must not silently fall back to a default).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, Literal, TypeVar, cast

Method = Literal["zk", "matsumoto"]
METHODS: tuple[str, ...] = ("zk", "matsumoto")


def require_positive(name: str, value: float) -> None:
    """`ValueError` unless `value` is a positive finite number (`name` says which)."""
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def _non_negative(name: str, value: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
        raise ValueError(f"{name} must be a non-negative finite number, got {value!r}")


@dataclass(frozen=True, slots=True)
class ImageParams:
    """Pre-processing and template geometry (paper Section IV-C, IV-D, V-E)."""

    patch_px: int = 17
    """Patch-normalisation neighbourhood, odd (px). Paper: 17 x 17."""
    sigma_floor: float = 1.0
    """Lower bound on the local standard deviation (grey levels). Ours: the paper has
    none; the floor keeps flat regions finite (they normalise to ~0 instead of inf)."""
    template_fov_deg: float = 180.0
    """Azimuth width of the reference template (deg). Paper: the frontal 180 deg."""
    search_deg: float = 38.0
    """Search range either side of the template (deg). Paper: +/-38 deg -> 70 x 256 (see
    `template_rows` for fewer rows)."""
    weight_sigma_deg: float = 30.0
    """Standard deviation of the Gaussian azimuth weight on templates (deg). Ours: the
    paper says "Gaussian, 1 at 0 deg, -> 0 at +/-90 deg"; 30 deg gives 0.011 at 90 deg."""
    template_rows: int = 0
    """Rows from the top of the panorama that the frontal templates and measurement strips
    use (px; 0 = all, the paper's full height, the default; 1 is refused). Ours, an option
    like `ParallaxParams.rear_rows`, and like it a pixel count: the default camera's
    360 x 70 panorama spans +20 deg to -50 deg, so 50 rows keep elevations above -30 deg.
    Below that, ahead of the robot when it drives away from the sun, lies its own shadow: a
    feature fixed to the robot that turns with the sun between teaching and repeating and
    pulls the frontal ICC peak towards itself. With 50 rows the lab route at 12:46 (taught
    12:37, seed 0) stays within 11.7 cm instead of drifting to 52.6 cm before the corner
    (40 rows: 14.8, 60: 28.5), but at 09:38 and 15:37 sunny both methods then fail to turn
    at that corner (3-5 m off, stopped by the sonar; the 732 m route likewise), and turn
    exits elsewhere are 1-2 cm worse. So the default keeps every row, and reads the
    orientation above the shadow instead (`orientation_rows`)."""
    orientation_rows: int = 50
    """Rows from the top of the panorama whose ICC gives the orientation observations
    (theta_delta at references A and B, Eq. 7, and the baseline's one reference; px; 0 = the
    templates' rows, the paper's form). Ours: the Markov observation keeps every template
    row, so the corners that 50-row templates miss are still found, while the shift is read
    above the robot's own shadow (`template_rows`). Which peak is the match is chosen on
    the ICC over every row (nearest the prediction); the shift is fitted at these rows'
    peak nearest it (their peak nearest the prediction lost turn exits under odometry
    error). On the lab route at 12:46 (seed 0, with the top rows' peak nearest the
    prediction) the every-step max was 9.4 cm with 50 rows, 16.8 with 40, 23.6 with 60 and
    47.5 with all 70; at 09:38 and 15:37 the corner is turned as with 70. The cost is the
    ICC of references A and B (the baseline: its one) over these rows, once more per step."""

    def __post_init__(self) -> None:
        if not (isinstance(self.patch_px, int) and self.patch_px >= 3 and self.patch_px % 2):
            raise ValueError(f"image.patch_px must be an odd integer >= 3, got {self.patch_px!r}")
        require_positive("image.sigma_floor", self.sigma_floor)
        if not 0 < self.template_fov_deg <= 180:
            raise ValueError("image.template_fov_deg must be in (0, 180]")
        if not 0 < self.search_deg <= 90:
            raise ValueError("image.search_deg must be in (0, 90]")
        require_positive("image.weight_sigma_deg", self.weight_sigma_deg)
        rows = self.template_rows
        if not (type(rows) is int and (rows == 0 or rows >= 2)):
            raise ValueError(f"image.template_rows must be 0 (all) or an int >= 2, got {rows!r}")
        rows = self.orientation_rows
        if not (type(rows) is int and (rows == 0 or rows >= 2)):
            raise ValueError(
                f"image.orientation_rows must be 0 (the templates') or an int >= 2, got {rows!r}"
            )


@dataclass(frozen=True, slots=True)
class IccParams:
    """Image cross-correlation and peak extraction (Section IV-D, IV-E, IV-F)."""

    peak_window_deg: float = 21.0
    """A peak is the highest value within a window this wide centred on it (deg). Paper."""
    n_references: int = 11
    """References compared against each frame for localisation. Paper: 11."""
    beta: float = 0.04
    """Eq. 15 constant: observation variance = beta * height / |a2| (deg^2). Ours (the
    paper's value is not given); see `core.icc.fit_peak` for the reading of Eq. 15."""
    variance_cap_deg2: float = 16.0
    """Upper limit on the observation variance (deg^2): wide peaks are not trusted more.
    Ours (the paper imposes a cap but gives no value)."""

    def __post_init__(self) -> None:
        require_positive("icc.peak_window_deg", self.peak_window_deg)
        if not (isinstance(self.n_references, int) and self.n_references >= 2):
            raise ValueError("icc.n_references must be an integer >= 2")
        require_positive("icc.beta", self.beta)
        require_positive("icc.variance_cap_deg2", self.variance_cap_deg2)


#: Along-route estimates `LocalisationParams.estimate` may name.
Estimate = Literal["mode", "local_mean"]
ESTIMATES: tuple[Estimate, ...] = ("mode", "local_mean")


@dataclass(frozen=True, slots=True)
class LocalisationParams:
    """Markov localisation along the route (Section IV-E)."""

    state_spacing_m: float = 0.07
    """Distance between localisation states (m). Paper: 7 cm."""
    odometry_sigma_per_sqrt_m: float = 0.2
    """Std of the along-route odometry error per sqrt(metre travelled) (m / sqrt(m)); sets
    the Gaussian blur of the prediction. Ours (the paper gives no value): 0.2 lets the
    belief follow a few per cent of wheel slip (7.7 cm per 15 cm step)."""
    observation_constant: float = 1.0
    """Constant added to the normalised scores, in units of 1/(number of window states).
    Ours: the paper's value was "experimentally determined" and is not given."""
    score_power: float = 10.0
    """Exponent applied to the interpolated ICC scores before normalisation. Ours (1 is
    the paper's formula): ICC peaks of neighbouring references differ by ~1 %, so raw
    scores barely localise; s**10 turns a 1 % score difference into ~10 %. The additive
    constant still bounds how much one frame can say. 20 was sharper than the frames
    deserve: on the 732 m route at 12:46 a few wrong frames after the last corner pulled
    the belief 5.25 m behind the truth (open-loop replay; 1.7 m at 10, 3.7 m at 15)."""
    window_half_m: float = 1.75
    """Half-width of the local window kept around the mode (m); states outside hold zero
    probability. Ours: +/-1.75 m = the span of 11 references 35 cm apart."""
    observe_with_pending: bool = True
    """Evaluate the observation at each state's distance plus the travel still pending
    (where the shifted belief says the robot is). Ours; False (the default before issue 17)
    evaluates it at the state distances, so a well-localised belief gets the
    pending travel twice: on recorded mission legs replayed open loop the along-route
    estimate ran 2.6-2.9 cm ahead of the truth on average (0.1-0.5 cm with True)."""
    estimate: Estimate = "local_mean"
    """Along-route estimate from the belief, plus the pending travel: ``"mode"`` (the
    paper's most likely state, on the 7 cm grid) or ``"local_mean"`` (ours, the default:
    the mean of the states within `estimate_radius_states` of the mode, continuous, so it
    does not jump a whole state between frames)."""
    estimate_radius_states: int = 3
    """Half-width of the local mean's neighbourhood (states) with ``estimate="local_mean"``."""

    def __post_init__(self) -> None:
        require_positive("localisation.state_spacing_m", self.state_spacing_m)
        _non_negative("localisation.odometry_sigma_per_sqrt_m", self.odometry_sigma_per_sqrt_m)
        _non_negative("localisation.observation_constant", self.observation_constant)
        require_positive("localisation.window_half_m", self.window_half_m)
        require_positive("localisation.score_power", self.score_power)
        if self.estimate not in ESTIMATES:
            raise ValueError(
                f"localisation.estimate must be one of {', '.join(ESTIMATES)}, "
                f"got {self.estimate!r}"
            )
        if not (isinstance(self.estimate_radius_states, int) and self.estimate_radius_states >= 0):
            raise ValueError(
                "localisation.estimate_radius_states must be an integer >= 0, "
                f"got {self.estimate_radius_states!r}"
            )


@dataclass(frozen=True, slots=True)
class OrientationParams:
    """Relative-orientation Kalman filter (Section IV-F, Appendix A)."""

    alpha_m: float = 0.0005
    """Eq. 13-14: Var(d) = alpha * |d| (m^2 per m). Ours (the paper gives no value)."""
    track_m: float = 0.5
    """Effective wheel separation W of Eq. 11-12 (m). Ours: ~ a P3-AT's skid-steer track."""
    gate_chi2: float = 3.84
    """Validation gate: chi-square(1) at 95 % (paper: "95 % confidence")."""
    initial_variance_deg2: float = 4.0
    """Variance of the relative orientation at the route start (deg^2). Ours."""
    modified_filter: bool = True
    """Appendix A: gate references A and B independently (the paper's final experiments)."""

    def __post_init__(self) -> None:
        require_positive("orientation.alpha_m", self.alpha_m)
        require_positive("orientation.track_m", self.track_m)
        require_positive("orientation.gate_chi2", self.gate_chi2)
        require_positive("orientation.initial_variance_deg2", self.initial_variance_deg2)


@dataclass(frozen=True, slots=True)
class SteeringParams:
    """Steering law (Eq. 16) and speed schedule (Section IV-G)."""

    gain: float = 1.5
    """kappa in omega = -kappa * theta_delta (1/s). Paper: 1.5 at 4 Hz."""
    v_straight_mps: float = 0.60
    """Forward speed on straight sections (m/s). Paper."""
    v_turn_mps: float = 0.45
    """Forward speed in sharp turns (m/s). Paper."""
    omega_max_radps: float = 0.8
    """Saturation of the turn rate (rad/s). Ours (the paper gives none)."""
    integral_m: float = 10.0
    """Reset distance of the integral action (m; 0 disables it and restores Eq. 16): a
    steady steering angle is matched by an equal curvature bias after this much travel
    (`core.steering`). Ours, ZK only: a wheel imbalance or radius error is a constant
    curvature disturbance, which the proportional law answers with a steady lateral
    offset. At 10 m it brings 3 % slip on the left wheel from |x| avg 3.4 / max 10.5 cm
    to 0.5 / 2.4 and a +2 % right wheel radius from 1.6 / 4.2 to 0.5 / 2.0 (322 m
    route, `retrace eval`)."""
    integral_band_deg: float = 3.0
    """The integral only accumulates while |steering angle| is below this (deg): it learns
    the steady disturbance, not a start offset or a turn exit. Ours."""
    integral_max_radpm: float = 0.1
    """Clamp on the curvature bias (rad/m; ~6 deg/m). 3 % slip on one wheel needs ~0.05.
    Ours."""

    def __post_init__(self) -> None:
        require_positive("steering.gain", self.gain)
        _non_negative("steering.v_straight_mps", self.v_straight_mps)
        _non_negative("steering.v_turn_mps", self.v_turn_mps)
        require_positive("steering.omega_max_radps", self.omega_max_radps)
        _non_negative("steering.integral_m", self.integral_m)
        require_positive("steering.integral_band_deg", self.integral_band_deg)
        _non_negative("steering.integral_max_radpm", self.integral_max_radpm)
        if self.integral_m > 0 and self.v_straight_mps <= 0:
            raise ValueError("steering.integral_m > 0 needs steering.v_straight_mps > 0")


@dataclass(frozen=True, slots=True)
class ParallaxParams:
    """Rear-parallax steering term (ours, beyond the paper; see `core.parallax`).

    The frontal ICC shift mixes the heading error with the lateral offset (paper Fig. 3);
    the rear 180 deg shifts the other way under a lateral offset and the same way under a
    rotation, so front minus rear isolates the lateral part. The steering law gets
    `gain` times its smoothed value on top of theta_delta. `gain = 0` is the paper's Eq. 16.
    """

    gain: float = 2.0
    """Weight of the parallax term in the steering angle. Ours; 0 disables it. On the
    simulator's campus a 0.3 m start offset halves in ~2 m at 2 (~9 m at 0); 3 is still
    well damped."""
    rear_fov_deg: float = 60.0
    """Azimuth width of the rear template, centred on 180 deg (deg); 0 stores no rear
    strips. Ours: 60 deg (the image weight's +/- 1 sigma) keeps the references, front and
    rear, within the 12 MB/km budget."""
    gate_deg: float = 4.0
    """A front-minus-rear observation further than this from the smoothed value is
    rejected (deg). Ours."""
    smoothing_m: float = 0.3
    """Distance constant of the exponential smoothing of the observations (m). Ours."""
    max_deg: float = 6.0
    """Clip on the smoothed parallax before it enters the steering angle (deg). Ours."""
    rear_rows: int = 50
    """Rows from the top of the panorama that the rear template uses (px; 0 = all). Ours.
    The default 360 x 70 panorama spans +20 deg to -50 deg, so 50 rows keep elevations
    above -30 deg. Below that lies the robot's own shadow. It points backwards when the
    robot drives towards the sun, and it turns with the sun between teaching and
    repeating, so the rear ICC gets a peak fixed to the robot. On the 732 m route at 12:46
    (taught 12:37) that made the parallax wrong-signed 0.3 m off the path at 12 % of the
    places; with 50 rows it was wrong at none."""
    resume_after_turn_m: float = 4.0
    """A sharp turn resets the parallax to 0 (a lateral offset before the turn is an
    along-route one after it); it is measured again only this far past the turn (m), once
    the turn-exit transient has passed and the rear no longer looks into the corner. Ours:
    on the 732 m route a parallax carried out of a corner held a 50 cm offset for 100 m."""

    def __post_init__(self) -> None:
        _non_negative("parallax.gain", self.gain)
        if not (isinstance(self.rear_fov_deg, int | float) and 0 <= self.rear_fov_deg <= 180):
            raise ValueError(
                f"parallax.rear_fov_deg must be in [0, 180], got {self.rear_fov_deg!r}"
            )
        require_positive("parallax.gate_deg", self.gate_deg)
        require_positive("parallax.smoothing_m", self.smoothing_m)
        require_positive("parallax.max_deg", self.max_deg)
        _non_negative("parallax.resume_after_turn_m", self.resume_after_turn_m)
        if not (isinstance(self.rear_rows, int) and self.rear_rows >= 0):
            raise ValueError(f"parallax.rear_rows must be an int >= 0, got {self.rear_rows!r}")


@dataclass(frozen=True, slots=True)
class SelectionParams:
    """Reference selection from the teaching log (Section IV-E)."""

    max_separation_m: float = 0.35
    """New reference once odometry has moved this far since the last (m). Paper: 35 cm."""
    max_rotation_deg: float = 5.0
    """... or turned this much (deg). Paper: 5 deg."""
    sharp_turn_deg_per_m: float = 30.0
    """Curvature threshold labelling a reference a "sharp turn" (deg of heading change per
    metre). Ours (the paper uses a threshold without a value)."""
    curvature_window_m: float = 0.5
    """Heading change is measured over +/- this distance around a reference (m). Ours."""

    def __post_init__(self) -> None:
        require_positive("selection.max_separation_m", self.max_separation_m)
        require_positive("selection.max_rotation_deg", self.max_rotation_deg)
        require_positive("selection.sharp_turn_deg_per_m", self.sharp_turn_deg_per_m)
        require_positive("selection.curvature_window_m", self.curvature_window_m)


@dataclass(frozen=True, slots=True)
class QualityParams:
    """The "localisation lost" signal and the end of the route (ours, not in the paper).

    A frame is *poor* when the best ICC peak score among the compared references is below
    `min_peak_score`, or the belief mass within `concentration_radius_m` of the mode is
    below `min_concentration`. Localisation is reported lost (`StepOutput.localisation_ok`
    False, command STOP) after `lost_after_frames` consecutive poor frames.
    """

    min_peak_score: float = 0.10
    min_concentration: float = 0.10
    concentration_radius_m: float = 0.21
    lost_after_frames: int = 8
    end_tolerance_m: float = 0.07
    """The route is finished once the estimate is within this of its end (m)."""

    def __post_init__(self) -> None:
        _non_negative("quality.min_peak_score", self.min_peak_score)
        _non_negative("quality.min_concentration", self.min_concentration)
        require_positive("quality.concentration_radius_m", self.concentration_radius_m)
        if not (isinstance(self.lost_after_frames, int) and self.lost_after_frames >= 1):
            raise ValueError("quality.lost_after_frames must be an integer >= 1")
        _non_negative("quality.end_tolerance_m", self.end_tolerance_m)


_G = TypeVar("_G")

_GROUPS: dict[str, type[Any]] = {
    "image": ImageParams,
    "icc": IccParams,
    "localisation": LocalisationParams,
    "orientation": OrientationParams,
    "steering": SteeringParams,
    "parallax": ParallaxParams,
    "selection": SelectionParams,
    "quality": QualityParams,
}


def _group_from_dict(cls: type[_G], name: str, data: Any) -> _G:
    if not isinstance(data, dict):
        raise ValueError(f"[{name}] must be a table, got {type(data).__name__}")
    known = {f.name: f for f in fields(cast(Any, cls))}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ValueError(f"unknown key(s) in [{name}]: {', '.join(unknown)}")
    coerced: dict[str, Any] = {}
    for key, value in data.items():
        default = getattr(cls(), key)
        if isinstance(default, bool):
            if not isinstance(value, bool):
                raise ValueError(f"{name}.{key} must be true or false, got {value!r}")
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{name}.{key} must be an integer, got {value!r}")
        elif isinstance(default, float):
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name}.{key} must be a number, got {value!r}")
            value = float(value)
        coerced[key] = value
    return cls(**coerced)


#: Parameters added or given a new default since issue 17, with the value they had before:
#: a recording that lacks one ran with that value (`NavParams.from_recorded`).
#: `template_rows` and `orientation_rows` came with issue 17 (before: the paper's full
#: height for templates and orientation alike); the localisation's two options became the
#: defaults then (recordings hold them from issue 16 on). Older
#: additions are not listed: a recording from before them replays with today's values.
BEFORE_ADDED: dict[str, dict[str, Any]] = {
    "image": {"template_rows": 0, "orientation_rows": 0},
    "localisation": {"observe_with_pending": False, "estimate": "mode"},
}


@dataclass(frozen=True, slots=True)
class NavParams:
    """Every navigation parameter, grouped; `NavParams()` = the paper's values except where
    a field says "Ours"."""

    method: Method = "zk"
    """"zk" (Zhang & Kleeman) or "matsumoto" (single nearest reference baseline)."""
    image: ImageParams = field(default_factory=ImageParams)
    icc: IccParams = field(default_factory=IccParams)
    localisation: LocalisationParams = field(default_factory=LocalisationParams)
    orientation: OrientationParams = field(default_factory=OrientationParams)
    steering: SteeringParams = field(default_factory=SteeringParams)
    parallax: ParallaxParams = field(default_factory=ParallaxParams)
    selection: SelectionParams = field(default_factory=SelectionParams)
    quality: QualityParams = field(default_factory=QualityParams)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}; got {self.method!r}")

    @classmethod
    def from_recorded(cls, data: dict[str, Any]) -> NavParams:
        """The parameters a recording (a run's `to_dict()`) ran with: `from_dict`, but a key
        of `BEFORE_ADDED` that the recording lacks takes the value it had before it was
        added or given its new default (other missing keys take today's defaults)."""
        if not isinstance(data, dict):
            raise ValueError("parameters must be a mapping")
        filled: dict[str, Any] = dict(data)
        for group, before in BEFORE_ADDED.items():
            recorded = filled.get(group, {})
            if isinstance(recorded, dict):  # anything else: `from_dict` says what is wrong
                filled[group] = {**before, **recorded}
        return cls.from_dict(filled)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> NavParams:
        """Parameters from a nested mapping (as read from TOML); missing keys = defaults."""
        if not isinstance(data, dict):
            raise ValueError("parameters must be a mapping")
        unknown = sorted(set(data) - {"method", *_GROUPS})
        if unknown:
            raise ValueError(f"unknown parameter group(s): {', '.join(unknown)}")
        kwargs: dict[str, Any] = {}
        if "method" in data:
            kwargs["method"] = data["method"]
        for name, group_cls in _GROUPS.items():
            if name in data:
                kwargs[name] = _group_from_dict(group_cls, name, data[name])
        return cls(**kwargs)

    def to_dict(self) -> dict[str, Any]:
        """A nested mapping that `from_dict` reads back to an equal object."""
        return asdict(self)

    def with_method(self, method: Method) -> NavParams:
        """A copy with another navigation method."""
        return replace(self, method=method)
