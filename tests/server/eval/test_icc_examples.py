"""The plot-side ICC oracle recovers known rolls (sign convention of DESIGN section 2)."""

from __future__ import annotations

import numpy as np
import pytest

from core.image import measurement_strip, normalise_patches, reference_template, strip_geometry
from core.params import NavParams
from server.eval.icc_examples import normalised_icc


@pytest.mark.parametrize("roll_px", [-20, -3, 0, 5, 30])
def test_icc_peak_is_the_roll_in_degrees(roll_px: int) -> None:
    params = NavParams().image
    rng = np.random.default_rng(1)
    pano = (rng.random((70, 360)) * 255).astype(np.uint8)
    ref = normalise_patches(pano, params)
    cur = normalise_patches(np.roll(pano, roll_px, axis=1), params)
    icc = normalised_icc(reference_template(ref, params), measurement_strip(cur, params))
    lags = strip_geometry(360, params).lags_deg()
    assert icc.shape == lags.shape
    assert lags[int(np.argmax(icc))] == pytest.approx(roll_px * 1.0)


def test_identical_template_scores_one_and_shapes_are_checked() -> None:
    t = np.random.default_rng(2).random((4, 10)).astype(np.float32)
    strip = np.concatenate([np.zeros((4, 3)), t, np.zeros((4, 3))], axis=1).astype(np.float32)
    icc = normalised_icc(t, strip)
    assert icc[3] == pytest.approx(1.0)
    with pytest.raises(ValueError):
        normalised_icc(t, t[:, :5])
