"""Realism presets of the simulator: how hard its world and camera are.

* ``easy``: today's world (flat ground, a still camera on the robot); every effect off, so
  frames and runs are bit-identical to the simulator before the presets existed.
* ``campus``: the terrain of a real campus (slopes of ~1-2 deg, 3 cm kerbs at the paths'
  edges, 2.5 cm bumps, rough grass patches that jolt the robot and make its wheels slip)
  and the camera of a real robot (mast vibration, motion blur of a 12 ms exposure, a 30 ms
  rolling-shutter readout, slow exposure and white-balance drift, flare when the sun is in
  view, a lightly dirty mirror). Water drops are left off (a dry day); set
  `OpticsEffects.mirror_drops` for rain. Indoors: the long route ends inside the
  robotics laboratory, through its door and corridor into a cluttered hall under lamps
  (`server.sim.lab`), as the paper's 732 m route did.

Chosen by `SimSettings.realism` (`retrace serve --sim --realism campus`) and
`retrace eval --realism easy`; the default is ``campus`` (the console's simulator and the
evaluation). `SimHardware` itself, the building block of both, defaults to ``easy``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, get_args

from server.config import RealismName
from server.sim.camera_motion import MotionEffects
from server.sim.camera_optics import OpticsEffects
from server.sim.terrain import TerrainParams

REALISM_NAMES: tuple[RealismName, ...] = get_args(RealismName)
DEFAULT_REALISM: RealismName = "campus"


@dataclass(frozen=True, slots=True)
class Realism:
    """One preset: the terrain and the camera effects (see the module docstring)."""

    name: str
    terrain: TerrainParams
    motion: MotionEffects
    optics: OpticsEffects
    indoor: bool = False  # the campus's lab with its interior (`server.sim.lab`)

    def render_options(self, base: Any = None) -> Any:
        """`server.sim.render.RenderOptions` (from `base`, default the defaults) carrying
        this preset's camera effects."""
        from server.sim.render import RenderOptions

        return replace(base or RenderOptions(), motion=self.motion, optics=self.optics)


PRESETS: dict[str, Realism] = {
    "easy": Realism("easy", TerrainParams(), MotionEffects(), OpticsEffects()),
    "campus": Realism(
        "campus",
        TerrainParams(amplitude=1.0),
        MotionEffects(vibration_deg=0.3, exposure_s=0.012, rolling_shutter_s=0.03),
        OpticsEffects(
            exposure_drift_stops=0.15,
            white_balance_drift=0.04,
            lens_flare=0.6,
            mirror_drops=0,
            mirror_dirt=0.25,
        ),
        indoor=True,
    ),
}


def realism(name: str) -> Realism:
    """The preset called `name`. Raises `ValueError` listing the valid names."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown realism {name!r}; valid: {', '.join(REALISM_NAMES)}") from None
