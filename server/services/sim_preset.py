"""Which simulator preset a route was taught under, and a notice when a run repeats it
under another (issue 17: `campus` became the simulator's default, so a route taught under
`easy` now repeats in a harder world: terrain, camera effects, the lab's interior).

The preset is kept in the route's `info` (``sim_realism``) when it is taught on the
simulator; a route taught on a robot has none. Routes taught before it was kept were taught
under `easy`, then the only preset or the default.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

#: `RouteRecord.info` key of the preset a route was taught under on the simulator.
INFO_KEY = "sim_realism"
#: The preset of a simulator route taught before the preset was kept.
BEFORE_KEPT = "easy"


def taught_info(realism: str | None) -> dict[str, Any]:
    """The route `info` to keep for teaching under `realism` (None: on a robot)."""
    return {} if realism is None else {INFO_KEY: realism}


def preset_notice(world: str | None, info: Mapping[str, Any], realism: str | None) -> str | None:
    """What to tell the operator when a run repeats a route under another simulator preset
    than it was taught under (None when they agree, or off the simulator).

    Parameters
    ----------
    world : the simulator world the route was taught in (None: taught on a robot).
    info : the route's stored `info`.
    realism : the running simulator's preset (None: not on the simulator).
    """
    if world is None or realism is None:
        return None
    taught = str(info.get(INFO_KEY, BEFORE_KEPT))
    if taught == realism:
        return None
    return (
        f"this route was taught under the simulator's {taught!r} preset and repeats under "
        f"{realism!r} (another ground, camera and lab); start the console with "
        f"--realism {taught} to repeat it as taught"
    )
