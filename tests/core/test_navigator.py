"""The navigator: closed-loop-ish runs on a procedural world, bad input, safety."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.camera import CameraModel, build_unwarp_map
from core.experiences import Experience
from core.icc import (
    anchored_peaks,
    find_peaks,
    icc,
    measurement_spectrum,
    nearest_peaks,
    template_energy,
    template_spectrum,
)
from core.image import normalised_strip, strip_geometry, strip_source_cols, unwarp
from core.navigator import Navigator, NavState, _SpectrumBank
from core.params import NavParams, QualityParams
from core.references import ArraySource
from core.route import Route, crop_rear_strips, crop_strips, weighted_template
from core.steering import add_curvature
from core.types import STOP, OdometryIncrement
from tests.core.synthetic import ROUTE_LENGTH_M as LENGTH
from tests.core.synthetic import ROUTE_SPACING_M as SPACING
from tests.core.synthetic import (
    FeatureWorld,
    blurred_texture,
    ghosted,
    straight_route_panoramas,
    texture_image,
)

#: 35 references of a synthetic straight route (the spectrum bank's property test)
_BANK_ROUTE = Route.from_panoramas(
    *straight_route_panoramas(FeatureWorld.random(seed=9, length_m=LENGTH)), NavParams()
)


def _odom(distance: float, dtheta: float = 0.0) -> OdometryIncrement:
    return OdometryIncrement(distance, distance, dtheta)


def _drive(
    nav: Navigator, world: FeatureWorld, state: NavState, *, x0: float, y0: float, th0: float,
    steps: int, odo_scale: float = 1.0, closed_loop: bool = True, dt: float = 0.25,
    disturbance_radpm: float = 0.0,
) -> list[tuple[float, float, float, object]]:
    """Unicycle truth driven by the navigator's commands (plus its curvature bias);
    odometry = truth x scale. `disturbance_radpm` turns the truth but not the odometry
    (a slipping wheel)."""
    x, y, th = x0, y0, th0
    log = []
    v, w = 0.6, 0.0
    for i in range(steps):
        pano = world.panorama(x, y, th, rng=np.random.default_rng(i), noise=2.0)
        moved = v * dt if i else 0.0
        state, out = nav.step(state, pano, _odom(moved * odo_scale, w * dt if i else 0.0))
        log.append((x, y, th, out))
        if out.at_end:
            break
        if closed_loop:
            sent = add_curvature(out.command, out.curvature_radpm)
            v, w = sent.v_mps, sent.omega_radps
            th += w * dt + disturbance_radpm * v * dt
            x += v * dt * math.cos(th)
            y += v * dt * math.sin(th)
        else:  # slide along the route with the heading held (no lateral drift)
            x += v * dt
    return log


def test_markov_localisation_converges_to_the_true_state(
    world: FeatureWorld, route: Route
) -> None:
    nav = Navigator(route, NavParams())
    # the robot is really 0.42 m further along than the navigator is told
    state = nav.initial_state(0.0, start_sigma_m=0.3)
    log = _drive(nav, world, state, x0=0.42, y0=0.0, th0=0.0, steps=40, closed_loop=False)
    errors = [abs(out.diagnostics.distance_m - x) for x, _, _, out in log]
    assert errors[0] > 0.2
    assert max(errors[-15:]) < 0.1
    assert all(out.localisation_ok for *_, out in log[-15:])


def test_a_start_along_the_route_with_a_measured_heading(
    world: FeatureWorld, route: Route
) -> None:
    """`initial_state(d, theta_delta_rad=...)` (a localised start, `core.global_localisation`):
    the belief starts at d, the Kalman estimate at the measured heading, and a run from there
    turns back onto the route."""
    nav = Navigator(route, NavParams())
    state = nav.initial_state(4.2, theta_delta_rad=math.radians(8.0))
    assert state.distance_m == pytest.approx(4.2, abs=0.04)
    assert state.orientation.theta_rad == pytest.approx(math.radians(8.0))
    with pytest.raises(ValueError, match="theta_delta_rad"):
        nav.initial_state(1.0, theta_delta_rad=math.nan)
    log = _drive(nav, world, state, x0=4.2, y0=0.0, th0=math.radians(8.0), steps=40)
    *_, last = log[-1]
    assert abs(last.diagnostics.theta_delta_rad) < math.radians(2.0)
    assert abs(last.diagnostics.distance_m - log[-1][0]) < 0.15


def test_markov_localisation_corrects_an_odometry_scale_error(
    world: FeatureWorld, route: Route
) -> None:
    nav = Navigator(route, NavParams())
    log = _drive(
        nav, world, nav.initial_state(), x0=0.0, y0=0.0, th0=0.0, steps=70, odo_scale=1.06,
        closed_loop=False,
    )
    final_x, _, _, out = log[-1]
    odometry_says = final_x * 1.06
    assert abs(odometry_says - final_x) > 0.5  # what odometry alone would get wrong
    assert abs(out.diagnostics.distance_m - final_x) < 0.2


def test_heading_estimate_tracks_a_known_offset(world: FeatureWorld, route: Route) -> None:
    nav = Navigator(route, NavParams())
    offset = math.radians(4.0)  # robot turned 4 deg CCW of the route, driving straight
    log = _drive(nav, world, nav.initial_state(), x0=0.0, y0=0.0, th0=offset, steps=30,
                 closed_loop=False)
    est = [out.diagnostics.theta_delta_rad for *_, out in log[5:]]
    assert np.max(np.abs(np.degrees(est) - 4.0)) < 0.5
    # and it steers back (clockwise)
    assert all(out.command.omega_radps < 0 for *_, out in log[5:])


@pytest.mark.slow
def test_closed_loop_converges_towards_the_route(world: FeatureWorld, route: Route) -> None:
    nav = Navigator(route, NavParams())
    log = _drive(nav, world, nav.initial_state(), x0=0.0, y0=0.3, th0=math.radians(6),
                 steps=120)
    xs = np.array([e[0] for e in log])
    ys = np.array([e[1] for e in log])
    ths = np.array([e[2] for e in log])
    assert log[-1][3].at_end and log[-1][3].command == STOP
    assert abs(ths[-1]) < math.radians(1.5)
    assert abs(ys[-1]) < 0.3  # lateral error does not grow
    d_err = [abs(out.diagnostics.distance_m - x) for x, _, _, out in log[:-1]]
    assert max(d_err) < 0.15
    assert xs[-1] > route.length_m - 0.3  # stops at the end, not before


def test_integral_action_learns_a_wheel_imbalance(world: FeatureWorld, route: Route) -> None:
    """A curvature disturbance the odometry does not see: the ZK navigator's bias grows
    against it and the lateral offset at the end is smaller than without it; the
    baseline keeps no bias."""
    ends = {}
    for name, params in {
        # a 4 m reset distance: the default 10 m needs more than this 12 m route
        "integral": NavParams(steering=replace(NavParams().steering, integral_m=4.0)),
        "proportional": NavParams(steering=replace(NavParams().steering, integral_m=0.0)),
        "matsumoto": NavParams(method="matsumoto"),
    }.items():
        nav = Navigator(route, params)
        log = _drive(nav, world, nav.initial_state(), x0=0.0, y0=0.0, th0=0.0, steps=120,
                     disturbance_radpm=-0.06)
        biases = [out.curvature_radpm for *_, out in log]
        ends[name] = (abs(log[-2][1]), biases)
    assert ends["integral"][1][-2] > 0.01  # against the clockwise disturbance
    assert ends["integral"][0] < 0.7 * ends["proportional"][0]
    assert all(b == 0.0 for b in ends["proportional"][1])
    assert all(b == 0.0 for b in ends["matsumoto"][1])
    assert ends["integral"][1][-1] == 0.0  # at the end: stopped, no curvature


def test_matsumoto_baseline_relocalises_along_the_route(
    world: FeatureWorld, route: Route
) -> None:
    nav = Navigator(route, NavParams(method="matsumoto"))
    log = _drive(nav, world, nav.initial_state(), x0=0.0, y0=0.0, th0=0.0, steps=60,
                 closed_loop=False)
    x, _, _, out = log[-1]
    nearest = int(out.diagnostics.ref_a)
    assert abs(route.distances_m[nearest] - x) < SPACING + 0.1
    assert all(math.isfinite(o.command.omega_radps) for *_, o in log)


def test_raw_frames_and_panoramas_give_the_same_step(route: Route) -> None:
    cam = CameraModel(width_px=route.panorama_width, height_px=route.panorama_height)
    rng = np.random.default_rng(8)
    raw = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    umap = build_unwarp_map(cam, raw.shape)
    nav = Navigator(route, NavParams(), umap)
    s0 = nav.initial_state()
    _, a = nav.step(s0, raw, _odom(0.1))
    _, b = nav.step(s0, unwarp(raw, umap), _odom(0.1))
    np.testing.assert_allclose(a.diagnostics.icc_curves, b.diagnostics.icc_curves, atol=1e-5)
    assert a.command == b.command


def test_no_observation_updates_in_sharp_turns(world: FeatureWorld, route: Route) -> None:
    sharp = replace(route, sharp_turn=np.ones(route.n_references, bool))
    nav = Navigator(sharp, NavParams())
    state = nav.initial_state()
    state, out = nav.step(state, world.panorama(0.1, 0.0, 0.05), _odom(0.1))
    assert out.diagnostics.sharp_turn and not out.diagnostics.observed
    assert out.command.v_mps == 0.45
    assert out.diagnostics.theta_var_rad2 >= state.orientation.var_rad2 - 1e-15


def test_lost_localisation_stops_the_robot(route: Route) -> None:
    params = replace(NavParams(), quality=QualityParams(lost_after_frames=3))
    nav = Navigator(route, params)
    state = nav.initial_state()
    flat = np.full((route.panorama_height, route.panorama_width), 100, np.uint8)
    outs = []
    for _ in range(4):
        state, out = nav.step(state, flat, _odom(0.1))
        outs.append(out)
    assert [o.localisation_ok for o in outs] == [True, True, False, False]
    assert outs[-1].command == STOP
    assert all(math.isfinite(o.diagnostics.theta_delta_rad) for o in outs)


def test_the_end_of_the_route_stops_the_robot(world: FeatureWorld, route: Route) -> None:
    nav = Navigator(route, NavParams())
    state = nav.initial_state(route.length_m)
    state, out = nav.step(state, world.panorama(LENGTH, 0.0, 0.0), _odom(0.0))
    assert out.at_end and out.command == STOP and out.progress == pytest.approx(1.0)


@given(
    st.sampled_from(["noise", "flat", "black", "white"]),
    st.floats(-0.5, 0.5),
    st.floats(-0.5, 0.5),
    st.floats(-0.5, 0.5),
    st.sampled_from(["zk", "matsumoto"]),
)
@settings(max_examples=25, deadline=None)
def test_a_command_is_never_nan(
    route: Route, kind: str, left: float, right: float, dtheta: float, method: str
) -> None:
    nav = Navigator(route, NavParams(method=method))  # type: ignore[arg-type]
    shape = (route.panorama_height, route.panorama_width)
    image = {
        "noise": np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8),
        "flat": np.full(shape, 77, np.uint8),
        "black": np.zeros(shape, np.uint8),
        "white": np.full(shape, 255, np.uint8),
    }[kind]
    state = nav.initial_state(3.0)
    for _ in range(3):
        state, out = nav.step(state, image, OdometryIncrement(left, right, dtheta))
        assert math.isfinite(out.command.v_mps) and math.isfinite(out.command.omega_radps)
        assert 0.0 <= out.progress <= 1.0
        assert np.all(np.isfinite(out.diagnostics.belief))


def test_bad_input_raises_clear_errors(route: Route) -> None:
    nav = Navigator(route, NavParams())
    state = nav.initial_state()
    good = np.zeros((route.panorama_height, route.panorama_width), np.uint8)
    with pytest.raises(ValueError, match="not finite"):
        nav.step(state, good, OdometryIncrement(math.nan, 0.1, 0.0))
    with pytest.raises(ValueError, match="not finite"):
        nav.step(state, good, OdometryIncrement(0.1, 0.1, math.inf))
    with pytest.raises(TypeError, match="uint8"):
        nav.step(state, good.astype(np.float32), _odom(0.1))
    with pytest.raises(ValueError, match="neither"):
        nav.step(state, np.zeros((480, 640, 3), np.uint8), _odom(0.1))
    with pytest.raises(ValueError, match="neither"):
        nav.step(state, np.zeros((10, 10), np.uint8), _odom(0.1))
    with pytest.raises(TypeError, match="OdometryIncrement"):
        nav.step(state, good, (0.1, 0.1, 0.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="patch"):
        Navigator(route, NavParams.from_dict({"image": {"patch_px": 9}}))
    with pytest.raises(ValueError, match="finite"):
        nav.initial_state(math.nan)
    cam = CameraModel(width_px=180, height_px=route.panorama_height)
    with pytest.raises(ValueError, match="unwarp map makes"):
        Navigator(route, NavParams(), build_unwarp_map(cam, (480, 640)))


def test_per_step_work_does_not_grow_with_route_length() -> None:
    # a 10 km route of tiny panoramas: the step touches the same number of states and
    # references as on a 10 m route
    rng = np.random.default_rng(3)
    params = NavParams()
    small = rng.integers(0, 256, (4, 12, 72), dtype=np.uint8)
    sizes = {}
    for length in (10.0, 10_000.0):
        n = int(length / SPACING) + 1
        panos = small[np.arange(n) % 4]
        route = Route.from_panoramas(panos, np.arange(n) * SPACING, params)
        nav = Navigator(route, params)
        state = nav.initial_state(length / 2)
        state, out = nav.step(state, panos[n // 2], _odom(0.15))
        sizes[length] = (out.diagnostics.belief.shape, out.diagnostics.ref_indices.shape)
        assert abs(out.diagnostics.distance_m - length / 2) < 1.0
    assert sizes[10.0] == sizes[10_000.0] == ((51,), (11,))


@pytest.mark.parametrize("method", ["zk", "matsumoto"])
def test_prefetch_changes_no_result_and_leaves_the_step_no_spectra_to_build(
    world: FeatureWorld, route: Route, method: str
) -> None:
    params = replace(NavParams(), method=method)
    plain, fetched = Navigator(route, params), Navigator(route, params)
    s_plain, s_fetched = plain.initial_state(), fetched.initial_state()
    fetched.prefetch(s_fetched)
    built_in_steps = 0
    for i in range(60):
        pano = world.panorama(0.2 * i, 0.0, 0.0, rng=np.random.default_rng(i), noise=2.0)
        odom = _odom(0.2 if i else 0.0)
        s_plain, out_plain = plain.step(s_plain, pano, odom)
        before = fetched.spectra_built
        s_fetched, out_fetched = fetched.step(s_fetched, pano, odom)
        built_in_steps += fetched.spectra_built - before
        fetched.prefetch(s_fetched)
        assert out_fetched.command == out_plain.command
        assert out_fetched.diagnostics.distance_m == out_plain.diagnostics.distance_m
        np.testing.assert_array_equal(
            out_fetched.diagnostics.icc_curves, out_plain.diagnostics.icc_curves
        )
        if out_plain.at_end:
            break
    assert plain.spectra_built > 20  # the plain navigator built its spectra in its steps
    assert built_in_steps == 0


def _with_shadow(pano: np.ndarray, col: int, cut: int) -> np.ndarray:
    """`pano` with a dark textured patch, fixed to the robot, on the ground rows from `cut`
    at columns col..col + 40 (like the robot's own shadow ahead)."""
    out = pano.copy()
    texture = np.random.default_rng(2).integers(0, 60, (pano.shape[0] - cut, 40))
    out[cut:, col : col + 40] = texture.astype(np.uint8)
    return out


@pytest.mark.parametrize(("template_rows", "orientation_rows"), [(0, 0), (40, 0), (0, 40)])
def test_the_frontal_shift_ignores_the_ground_below_its_rows(
    world: FeatureWorld, template_rows: int, orientation_rows: int
) -> None:
    """A feature fixed to the robot on the ground ahead (its shadow), taught at one bearing
    and seen 4 deg turned (the sun moved), beyond the normalisation's reach below
    `template_rows` or `orientation_rows`, leaves the frontal shift unchanged; with all rows
    (the paper's template) it pulls the shift towards its own turn."""
    h = world.panorama(0.0, 0.0, 0.0).shape[0]
    kept = template_rows or orientation_rows
    cut = kept + NavParams().image.patch_px // 2 if kept else h // 2
    image = replace(
        NavParams().image, template_rows=template_rows, orientation_rows=orientation_rows
    )
    params = replace(NavParams(), image=image)
    panos, d = straight_route_panoramas(world)
    route = Route.from_panoramas(np.stack([_with_shadow(p, 170, cut) for p in panos]), d, params)
    x = float(d[10])
    pano = world.panorama(x, 0.0, 0.0)
    nav = Navigator(route, params)
    steps = [
        nav.step(nav.initial_state(x), _with_shadow(pano, col, cut), _odom(0.05))
        for col in (170, 174)
    ]
    still, turned = (out.diagnostics.theta_a_rad for _, out in steps)
    if template_rows:  # nothing of it reaches the step
        assert turned == pytest.approx(still, abs=1e-7)
        assert steps[1][0].distance_m == pytest.approx(steps[0][0].distance_m, abs=1e-9)
    elif orientation_rows:  # the localisation sees it, the orientation does not
        assert turned == pytest.approx(still, abs=1e-7)
        curves = [out.diagnostics.icc_curves for _, out in steps]
        assert not np.array_equal(curves[0], curves[1])
    else:
        assert abs(math.degrees(turned - still)) > 0.1  # 0.16 deg seen


def test_a_recording_without_a_newer_parameter_replays_with_its_value_from_before() -> None:
    """`NavParams.from_recorded`: a key the recording lacks takes the value in force before
    it was added (`BEFORE_ADDED`); one it holds, and every other group, stay as recorded."""
    old = NavParams().to_dict()
    old["image"]["template_rows"] = 50  # held: the recorded value wins
    del old["image"]["orientation_rows"]
    del old["localisation"]["observe_with_pending"], old["localisation"]["estimate"]
    old["steering"]["gain"] = 0.7
    recorded = NavParams.from_recorded(old)
    assert recorded.image.template_rows == 50
    assert recorded.image.orientation_rows == 0  # before: the shift from every template row
    assert NavParams.from_dict(old).image.orientation_rows == 50  # today's default
    loc = recorded.localisation
    assert (loc.observe_with_pending, loc.estimate) == (False, "mode")  # as it ran
    assert recorded.steering.gain == 0.7
    new_default = NavParams.from_dict(old).localisation
    assert (new_default.observe_with_pending, new_default.estimate) == (True, "local_mean")
    del old["localisation"]  # a whole group missing: filled all the same
    loc = NavParams.from_recorded(old).localisation
    assert (loc.observe_with_pending, loc.estimate) == (False, "mode")
    assert NavParams.from_recorded(NavParams().to_dict()) == NavParams()  # a new recording
    with pytest.raises(ValueError, match="mapping"):
        NavParams.from_recorded([])  # type: ignore[arg-type]


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 34), st.integers(1, 10), st.booleans()), min_size=1,
                max_size=30))
def test_a_spectrum_bank_keeps_its_spectra_and_both_energies_as_its_window_moves(
    windows: list[tuple[int, int, bool]],
) -> None:
    """`_SpectrumBank` (memoisation): whatever windows are asked in whatever order, the
    spectra and the self-match energies (all rows, and the top `top_rows`) are those of the
    templates, computed afresh."""
    route = _BANK_ROUTE
    ip = NavParams().image
    geom = strip_geometry(route.panorama_width, ip)
    bank = _SpectrumBank(route.n_references, 70, geom, lambda i: route.template(i, ip), 10, 50)
    for lo, k, top in windows:
        lo = min(lo, route.n_references - k)
        spectra, energy = bank.window(lo, lo + k, top=top)
        for j in range(k):
            t = route.template(lo + j, ip)[: 50 if top else 70]
            np.testing.assert_array_equal(spectra[:, j, :], template_spectrum(t, geom))
            assert energy[j] == max(template_energy(t, geom), 1e-12)


def test_the_orientation_curves_of_mixed_experiences_are_each_ones_top_rows(
    world: FeatureWorld,
) -> None:
    """`_orientation_view` with A from an experience and B from the teaching (and the other
    way round): each curve is that reference's ICC over the top `orientation_rows` rows of
    its own experience's template, normalised by its own top-row energy."""
    params = NavParams()
    panos, d = straight_route_panoramas(world)
    route = Route.from_panoramas(panos, d, params)
    turned = np.stack([world.panorama(x, 0.0, math.radians(5.0)) for x in d])
    rear, _fov = crop_rear_strips(turned, params)
    exp = Experience(
        ArraySource(crop_strips(turned, params.image), rear), np.full(d.size, 0.087)
    )
    nav = Navigator(route, params, experiences=(exp,))
    ip = params.image
    geom = strip_geometry(route.panorama_width, ip)
    strip = normalised_strip(world.panorama(3.0, 0.0, 0.0)[:, strip_source_cols(360, ip)], ip)
    meas = measurement_spectrum(strip, geom)
    dummy = np.zeros((2, geom.n_lags), np.float32)
    templates = {0: lambda i: route.template(i, ip),
                 1: lambda i: weighted_template(exp.references.front(i, i + 1)[0], ip, 360)}
    for chosen in ([0, 1], [1, 0], [1, 1], [0, 0]):
        curves, mask = nav._orientation_view(8, np.array(chosen), meas, dummy, dummy > 0)
        for k, e in enumerate(chosen):
            t = templates[e](8 + k)[:50]
            want = icc(t, strip[:50], geom)[0]
            np.testing.assert_allclose(curves[k], want, atol=2e-6)
        np.testing.assert_array_equal(mask, find_peaks(curves, nav._half_window))


@pytest.mark.parametrize("method", ["zk", "matsumoto"])
@pytest.mark.parametrize("orientation_rows", [50, 0])
def test_the_curve_over_every_row_chooses_the_orientation_peak(
    method: str, orientation_rows: int
) -> None:
    """Known answer: the frame is the references' own texture (shift 0) with a faint ghost
    14 deg round in the top 50 rows, and the prediction (theta_delta = -9 deg) lies nearer
    the ghost. The top rows' curve has a peak at the ghost, the curve over every row none,
    so the observation is the true shift, not the ghost, with either `orientation_rows`."""
    texture = blurred_texture(3)
    plain = texture_image(texture)
    base = NavParams()
    params = replace(
        base, method=method, image=replace(base.image, orientation_rows=orientation_rows)
    )
    d = np.arange(20) * SPACING
    route = Route.from_panoramas(np.stack([plain] * d.size), d, params)
    nav = Navigator(route, params)
    frame = ghosted(texture, 14, 50)
    state = nav.initial_state(float(d[10]), theta_delta_rad=math.radians(-9.0))
    _, out = nav.step(state, frame, _odom(0.0))
    assert abs(math.degrees(out.diagnostics.theta_a_rad)) < 0.5
    # the set-up holds: the top rows alone, nearest the prediction, would read the ghost
    ip = params.image
    geom = strip_geometry(360, ip)
    strip = normalised_strip(frame[:, strip_source_cols(360, ip)], ip)
    top = icc(route.template(10, ip)[:50], strip[:50], geom)
    predicted = np.array([geom.search_px - 9.0])
    ghost = int(nearest_peaks(find_peaks(top, nav._half_window), predicted)[0])
    assert ghost - geom.search_px == -14
    # and the ICC over every row has no peak within 5 deg of the ghost
    full = find_peaks(out.diagnostics.icc_curves, nav._half_window)
    assert not full[:, ghost - 5 : ghost + 6].any()


def test_anchored_peaks_take_the_top_rows_peak_nearest_the_chosen_one() -> None:
    """`anchored_peaks`: the top rows' peak nearest each chosen peak; where none was chosen
    (-1), the one nearest the prediction; -1 where the top rows have no peak at all."""
    top = np.zeros((3, 20), bool)
    top[0, [3, 9, 15]] = True
    top[1, [4, 12]] = True
    chosen = np.array([14, -1, 7], np.intp)
    predicted = np.array([3.0, 5.4, 7.0])
    assert anchored_peaks(top, chosen, predicted).tolist() == [15, 4, -1]
