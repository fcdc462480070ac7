"""Clouds that pass the sun during a run, so the light changes within it (issue 17; beyond
the paper, whose partly-sunny repeats met it but whose simulator counterpart had a fixed sky).

A cloud over the sun takes away most of the direct light and a little of the sky's; its
edges soften the change over seconds. `CloudShadows.sun_factor(t_s)` is the fraction of
the direct sun that gets through at simulated time `t_s` (1 = clear): a seeded,
smooth, band-limited process whose value is below 1 about `cover` of the time, each cloud
lasting about `period_s`. The whole scene darkens at once (no travelling cloud shadow on
the ground): with clouds a few hundred metres across, a robot's view of ~100 m is mostly
under one. The auto-gain then follows the light with its lag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from server.sim.validation import require_fractions

#: Harmonics of the process (more: sharper cloud edges).
HARMONICS = 12


@dataclass(frozen=True, slots=True)
class CloudShadows:
    """Clouds passing the sun (module docstring); `cover` 0 is a clear sky.

    Attributes
    ----------
    cover : fraction of the time the sun is behind a cloud (0..1).
    depth : fraction of the direct sun a cloud takes away (0..1; thick cumulus ~0.8).
    period_s : typical time a cloud takes to pass the sun (s).
    seed : the clouds' own seed.
    """

    cover: float = 0.0
    depth: float = 0.8
    period_s: float = 40.0
    seed: int = 0

    def __post_init__(self) -> None:
        require_fractions(self, ("cover", "depth"))
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ValueError(f"clouds period_s must be > 0, got {self.period_s!r}")

    @property
    def active(self) -> bool:
        return self.cover > 0 and self.depth > 0

    def _process(self, t_s: float) -> float:
        """A smooth zero-mean, unit-variance process at time `t_s` (s)."""
        rng = np.random.default_rng([self.seed, 0xC10D])
        freq = rng.uniform(0.3, 1.7, HARMONICS) / self.period_s  # Hz
        phase = rng.uniform(0.0, 2 * math.pi, HARMONICS)
        return float(np.sum(np.sin(2 * math.pi * freq * t_s + phase)) * math.sqrt(2 / HARMONICS))

    def sun_factor(self, t_s: float) -> float:
        """Fraction of the direct sun that gets through at `t_s` (s): 1 - depth x the
        cloud's opacity, which is 0 about 1 - `cover` of the time (a normal quantile)."""
        if not self.active:
            return 1.0
        threshold = NormalDist().inv_cdf(min(max(1.0 - self.cover, 1e-12), 1.0 - 1e-12))
        opacity = 0.5 * (1.0 + math.tanh(3.0 * (self._process(t_s) - threshold)))
        return 1.0 - self.depth * opacity
