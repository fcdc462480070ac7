"""The navigator: one pure step from (state, image, odometry) to (state, command).

    nav = Navigator(route, params, unwarp_map)      # unwarp_map only for raw frames
    state = nav.initial_state()
    state, out = nav.step(state, frame, odometry_increment)
    robot.send(out.command)

State in, state out: `NavState` is a frozen value; the navigator holds only the route, the
parameters and a bounded cache of reference spectra (pure memoisation), so one navigator
may serve several states. Methods: "zk" (the paper) and "matsumoto" (single nearest
reference, relocalise when the next matches better; paper Section IV-B baseline).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.camera import UnwarpMap
from core.localisation import Belief
from core.orientation import OrientationEstimate
from core.params import NavParams
from core.route import Route
from core.types import OdometryIncrement, Twist


@dataclass(frozen=True, slots=True)
class NavState:
    """Everything the navigator carries from one step to the next.

    Attributes
    ----------
    belief : along-route Markov belief (local window around the mode).
    orientation : relative-orientation Kalman estimate theta_delta (rad, rad^2).
    distance_m : current along-route distance estimate (m).
    nearest_index : Matsumoto mode: index of the current nearest reference.
    poor_frames : consecutive frames of poor localisation quality.
    steps : steps taken since `initial_state`.
    """

    belief: Belief
    orientation: OrientationEstimate
    distance_m: float
    nearest_index: int = 0
    poor_frames: int = 0
    steps: int = 0


@dataclass(frozen=True, slots=True, eq=False)
class StepDiagnostics:
    """What the navigator saw and decided in one step (for the live view and recordings).

    Attributes
    ----------
    belief : (K,) belief over the window states; `state_distances_m` (K,) their distances.
    ref_indices : (R,) route indices of the references compared (R <= 11).
    icc_curves : (R, L) ICC scores (normalised, 1 = identical) per reference and lag;
        `lags_deg` (L,) the shift of each lag (deg).
    peak_scores : (R,) score of the peak nearest the predicted orientation (0 if none).
    peak_shifts_deg : (R,) sub-degree position of that peak (deg, NaN if none).
    ref_a, ref_b : route indices of the references behind / in front; u in [0, 1].
    theta_a_rad, theta_b_rad : observed theta_delta_A / _B (rad, NaN if no peak).
    var_a_rad2, var_b_rad2 : their observation variances (rad^2, NaN if no peak).
    gate_a, gate_b : the validation-gate decisions (False also when not observed).
    observed : an observation update was applied this step.
    theta_delta_rad, theta_var_rad2 : the Kalman estimate after the step.
    sharp_turn : the robot is in a sharp turn (observation updates suspended).
    distance_m : along-route estimate (m); `concentration` the belief mass near the mode.
    best_score : the highest peak score among the compared references.
    """

    belief: NDArray[np.float64]
    state_distances_m: NDArray[np.float64]
    ref_indices: NDArray[np.intp]
    icc_curves: NDArray[np.float32]
    lags_deg: NDArray[np.float64]
    peak_scores: NDArray[np.float64]
    peak_shifts_deg: NDArray[np.float64]
    ref_a: int
    ref_b: int
    u: float
    theta_a_rad: float
    theta_b_rad: float
    var_a_rad2: float
    var_b_rad2: float
    gate_a: bool
    gate_b: bool
    observed: bool
    theta_delta_rad: float
    theta_var_rad2: float
    sharp_turn: bool
    distance_m: float
    concentration: float
    best_score: float


@dataclass(frozen=True, slots=True, eq=False)
class StepOutput:
    """Result of one navigator step.

    Attributes
    ----------
    command : velocity command (never NaN); STOP at the end or when localisation is lost.
    progress : along-route progress, 0..1.
    at_end : the estimate has reached the end of the route.
    localisation_ok : False after `quality.lost_after_frames` consecutive poor frames (see
        `core.params.QualityParams`).
    diagnostics : see `StepDiagnostics`.
    """

    command: Twist
    progress: float
    at_end: bool
    localisation_ok: bool
    diagnostics: StepDiagnostics


class Navigator:
    """Route follower for one route and one parameter set (see the module docstring).

    Parameters
    ----------
    route : the taught route.
    params : navigation parameters (`params.method` selects "zk" or "matsumoto").
    unwarp_map : remap tables for raw frames; without it `step` takes panoramas only.
    """

    def __init__(
        self, route: Route, params: NavParams, unwarp_map: UnwarpMap | None = None
    ) -> None:
        raise NotImplementedError

    def initial_state(self, start_distance_m: float = 0.0) -> NavState:
        """State at `start_distance_m` along the route, heading aligned (theta_delta 0)."""
        raise NotImplementedError

    def reset(self) -> NavState:
        """Drop cached spectra and return `initial_state()`."""
        raise NotImplementedError

    def step(
        self, state: NavState, image: NDArray[np.uint8], odom: OdometryIncrement
    ) -> tuple[NavState, StepOutput]:
        """One navigation update.

        Parameters
        ----------
        state : the previous state.
        image : raw frame (H, W[, 3]) uint8 (needs `unwarp_map`) or (H, W) uint8 panorama of
            the route's panorama size.
        odom : odometry since the previous step.

        Raises
        ------
        ValueError / TypeError : bad image or non-finite odometry.
        """
        raise NotImplementedError
