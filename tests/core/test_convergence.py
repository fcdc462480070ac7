"""The paper's convergence analysis (Section IV-B, Figs. 6-8) as assertions."""

from __future__ import annotations

import numpy as np
import pytest

from core.convergence import (
    approximation_error_curve,
    asymmetric_features,
    relative_orientation,
    simulate_point_features,
    symmetric_features,
)


def test_fig6_error_falls_asymptotically_with_feature_distance() -> None:
    radii = np.linspace(1.5, 20.0, 60)
    err = approximation_error_curve(radii)
    assert np.all(np.diff(err) < 0)
    assert err[0] > 3.0 and err[-1] < 0.05
    # asymptotically ~ 1 / r^2 (the error of a linear interpolation of Eq. 5's gradient)
    ratio = err[-1] / err[-10]
    assert ratio == pytest.approx((radii[-10] / radii[-1]) ** 2, rel=0.1)


def test_fig6_error_below_half_a_degree_four_separations_away() -> None:
    # measured from the virtual reference (the point the robot steers to): below 0.5 deg
    # for every feature 4 separations or more away
    far = approximation_error_curve(np.linspace(4.0, 40.0, 73), centre="virtual")
    assert far.max() < 0.5
    # the paper's layout (semicircle around A): 0.5 deg is crossed just past 4 separations
    around_a = approximation_error_curve(np.array([4.0, 4.25, 5.0]))
    assert around_a[0] < 0.6 and around_a[1] < 0.5 and around_a[2] < 0.35


def test_fig6_scales_with_separation() -> None:
    a = approximation_error_curve(np.array([4.0]), separation_m=1.0)
    b = approximation_error_curve(np.array([8.0]), separation_m=2.0)
    assert a[0] == pytest.approx(b[0], rel=1e-9)


def test_relative_orientation_is_the_heading_difference_for_a_pure_rotation() -> None:
    feats = symmetric_features()
    assert relative_orientation(feats, 0.0, 0.0, 0.0, 0.1) == pytest.approx(0.1, abs=1e-12)
    # left of the route with features ahead: positive -> steer clockwise, towards the route
    assert relative_orientation(feats, 0.0, 0.0, 0.5, 0.0) > 0


def _asymmetric_runs() -> tuple:
    feats = asymmetric_features(lateral_m=3.0, spacing_m=1.0)
    kw = {"ref_spacing_m": 1.0, "initial_offset_m": 1.0, "length_m": 30.0}
    return (
        simulate_point_features(feats, "zk", **kw),
        simulate_point_features(feats, "matsumoto", **kw),
    )


def test_fig8_asymmetric_features_zk_never_heads_away_from_the_route() -> None:
    zk, _ = _asymmetric_runs()
    assert np.all(zk.heading_away() <= 1e-9)
    assert abs(zk.y_m[-1]) < 0.5 * abs(zk.y_m[0])  # and it converges


def test_fig8_asymmetric_features_matsumoto_heads_away_at_times() -> None:
    zk, mats = _asymmetric_runs()
    assert mats.heading_away().max() > 1e-3
    assert np.count_nonzero(mats.heading_away() > 1e-3) >= 2
    # the proposed method gives the smoother motion: less total heading variation
    assert np.abs(np.diff(zk.heading_rad)).sum() < np.abs(np.diff(mats.heading_rad)).sum()


def test_fig7_symmetric_features_both_methods_behave_alike() -> None:
    feats = symmetric_features()
    zk = simulate_point_features(feats, "zk", initial_offset_m=1.0, length_m=30.0)
    mats = simulate_point_features(feats, "matsumoto", initial_offset_m=1.0, length_m=30.0)
    assert np.max(np.abs(zk.y_m - mats.y_m)) < 0.02
    assert np.all(zk.heading_away() <= 1e-9) and np.all(mats.heading_away() <= 1e-9)


def test_simulation_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="method"):
        simulate_point_features(symmetric_features(), "nearest")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"\(K, 2\)"):
        simulate_point_features(np.zeros((3,)), "zk")
    with pytest.raises(ValueError):
        approximation_error_curve([0.0, 1.0])
