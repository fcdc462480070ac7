"""Is the robot beside the taught path? The rear parallax at a found place (not in the paper).

`core.global_localisation` finds the place along the route and the heading, but one
frontal template cannot tell a lateral offset from a heading error (paper Fig. 3): a robot
standing metres beside the path sees the scene ahead turned, which the heading absorbs.
The rear half of the panorama turns the other way under a lateral offset and the same way
under a rotation (`core.parallax`), so the front-minus-rear ICC shift against the found
reference carries the offset alone:

    p = theta_F - theta_R ~ x (1 / r_F + 1 / r_R)   (rad; x > 0: left of the path)

for features at distances r_F ahead and r_R behind. Its size in metres depends on those
distances, which a panorama does not give, so the check bounds p itself. Localisation
measures p at the reference it found (`Localisation.parallax_deg`); this module judges it.

Measured on the simulator's campus (references taught 12:37 sunny), over the frames that
localisation put on the route: on the "short" route at 0, 8 and 20 m along, under 12:37,
09:38 and 16:47 dusk light, facing along, turned 25 deg and facing back, and at the end
of the 322 m "medium" route under the 9 Table II lights: on the path |p| <= 0.6 deg (51
frames); 0.3 m to the left 1.6-2.3 deg (27); 0.6 m 2.4-4.2 deg, one 11.7 (27); 1 m
2.9-5.1 deg (24); 2 m 4.6-28 deg (15); 4 m 11-15 deg (3; beyond ~2 m the rear can match
another place). The robustness sweep's start offset breaks the route following at 1 m
(38 cm after 5 m), hence `MAX_PARALLAX_DEG` 4.0: 0.3 m off (the closed-loop tests' start
offset) always starts, 0.6 m 24 of 27 times, 1 m 13 of 24, 2 m never.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.global_localisation import Localisation

#: Front-minus-rear shift (deg) beyond which the robot stands beside the path (see above).
MAX_PARALLAX_DEG = 4.0


@dataclass(frozen=True, slots=True)
class LateralCheck:
    """The outcome of `check_lateral`.

    Attributes
    ----------
    parallax_deg : front-minus-rear ICC shift against the found reference (deg; > 0: the
        robot stands left of the path, facing along the route at that reference). NaN when
        it could not be measured (no rear strips, or no rear peak).
    max_parallax_deg : the bound it was checked against (deg).
    """

    parallax_deg: float
    max_parallax_deg: float

    @property
    def beside(self) -> bool:
        """The robot stands beside the path (False when it could not be measured)."""
        return math.isfinite(self.parallax_deg) and abs(self.parallax_deg) > self.max_parallax_deg

    @property
    def side(self) -> str:
        """ "left" or "right" of the path, facing along the route."""
        return "left" if self.parallax_deg > 0 else "right"


def check_lateral(found: Localisation, max_parallax_deg: float = MAX_PARALLAX_DEG) -> LateralCheck:
    """Whether the robot `found` on the route stands beside its taught path."""
    return LateralCheck(found.parallax_deg, max_parallax_deg)
