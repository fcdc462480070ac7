"""Where is the robot on a route? `POST /api/routes/{id}/localise` (beyond the paper).

The camera image localised along the whole route (`core.global_localisation`), and whether
a run could start there (`server.services.run_start`): `hint` says what to do when not.
"""

from __future__ import annotations

import math
from typing import Literal

from fastapi import APIRouter
from pydantic import BaseModel, Field

from server.api.deps import RouteIdPath, RuntimeDep
from server.api.responses import RUNTIME, errors
from server.services.models import Localised

router = APIRouter(prefix="/api/routes", tags=["routes"], responses=RUNTIME)


class LocalisePublic(BaseModel):
    """Where the robot was found on the route.

    `heading_deg` is relative to the direction found (CCW positive); `confidence` is how
    far the best place's ICC peak stands above the best other place's, at least 3 m away
    (score units, 0..1). `hint` (with `detail`, the reason) when a run could not start
    there: not on the route, beside the taught path, at the end it would drive to.
    `on_route` is false beside the path too (`beside_path`: the place matched, the path
    did not); `parallax_deg` is the front-minus-rear ICC shift that tells
    (`core.lateral_check`: > 0 left of the path, null when not measured). `spread_m` > 0:
    the view is alike along a stretch of the route, `distance_m` is its middle and a run
    starts with its belief spread over +/- `spread_m` (`core.start_stretch`).
    """

    on_route: bool
    distance_m: float
    direction: Literal["forward", "reverse"]
    heading_deg: float
    confidence: float = Field(ge=0.0, le=1.0)
    hint: str | None
    can_start: bool
    detail: str | None = None
    peak: float
    second_peak: float
    second_distance_m: float | None
    length_m: float
    notice: str | None = None
    parallax_deg: float | None = None
    beside_path: bool = False
    spread_m: float = 0.0

    @classmethod
    def from_localised(cls, loc: Localised) -> LocalisePublic:
        f = loc.found
        second = f.second_distance_m
        return cls(
            on_route=loc.on_route,
            distance_m=f.distance_m,
            direction=f.direction,
            heading_deg=f.heading_deg,
            confidence=min(max(f.margin, 0.0), 1.0),
            hint=loc.hint,
            can_start=loc.hint is None,
            detail=loc.detail,
            peak=f.peak,
            second_peak=f.second_peak,
            second_distance_m=second if math.isfinite(second) else None,
            length_m=loc.length_m,
            notice=loc.notice,
            parallax_deg=(
                loc.lateral.parallax_deg
                if loc.lateral is not None and math.isfinite(loc.lateral.parallax_deg)
                else None
            ),
            beside_path=f.on_route and not loc.on_route,
            spread_m=f.spread_m,
        )


@router.post(
    "/{route_id}/localise", response_model=LocalisePublic, responses=errors(400, 404, 409, 422)
)
def localise_robot(route_id: RouteIdPath, runtime: RuntimeDep) -> LocalisePublic:
    """Localise the camera image along the route: distance, direction, heading, confidence
    and, when a run could not start there, a hint (409 when the route has no references yet)."""
    return LocalisePublic.from_localised(runtime.localise(route_id))
