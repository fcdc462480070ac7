"""Experiences of a route (issue 18): keep a completed run, list, drop."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, status

from server.api.deps import RouteIdPath, RuntimeDep
from server.api.responses import RUNTIME, errors
from server.api.schemas import MAX_ID, ExperienceCreate, ExperiencePublic

router = APIRouter(prefix="/api/routes", tags=["experiences"], responses=RUNTIME)

ExperienceIdPath = Annotated[int, Path(ge=1, le=MAX_ID, description="an experience id")]


@router.post(
    "/{route_id}/experiences",
    response_model=ExperiencePublic,
    status_code=status.HTTP_201_CREATED,
    responses=errors(400, 404, 409, 422),
)
def keep_experience(
    route_id: RouteIdPath, body: ExperienceCreate, runtime: RuntimeDep
) -> ExperiencePublic:
    """Keep a completed forward run of the route as an experience: one frame per reference,
    of those the run localised within 15 cm of it the one that matches it best (seconds of
    CPU on a long route). 404 for an unknown route or run; 409 while teaching or repeating,
    for a run of another route, one that did not complete, ran in reverse, is kept already
    or has no recorded steps; 422 when it does not cover every place."""
    return ExperiencePublic.from_info(runtime.keep_experience(route_id, body.run_id))


@router.get(
    "/{route_id}/experiences", response_model=list[ExperiencePublic], responses=errors(404, 422)
)
def read_experiences(route_id: RouteIdPath, runtime: RuntimeDep) -> list[ExperiencePublic]:
    """The route's experiences, oldest first (runs use every one on their reference set)."""
    return [ExperiencePublic.from_info(e) for e in runtime.list_experiences(route_id)]


@router.delete(
    "/{route_id}/experiences/{experience_id}",
    response_model=ExperiencePublic,
    responses=errors(404, 409, 422),
)
def delete_experience(
    route_id: RouteIdPath, experience_id: ExperienceIdPath, runtime: RuntimeDep
) -> ExperiencePublic:
    """Drop an experience (409 while the active run navigates with it); returns it."""
    return ExperiencePublic.from_info(runtime.delete_experience(route_id, experience_id))
