"""Taught routes: list, detail, rename, delete, thumbnail, reference selection."""

from __future__ import annotations

from fastapi import APIRouter, Response

from server.api.deps import RouteIdPath, RuntimeDep
from server.api.network_schemas import RouteDeleted
from server.api.responses import RUNTIME, errors
from server.api.schemas import ReferencePublic, ReferenceRequest, RoutePublic, RouteRename

router = APIRouter(prefix="/api/routes", tags=["routes"], responses=RUNTIME)


@router.get("", response_model=list[RoutePublic])
def read_routes(runtime: RuntimeDep) -> list[RoutePublic]:
    """Every stored route, newest first."""
    routes = [RoutePublic.from_info(r) for r in runtime.list_routes()]
    return sorted(routes, key=lambda r: r.created_unix_s, reverse=True)


@router.get("/{route_id}", response_model=RoutePublic, responses=errors(404, 422))
def read_route(route_id: RouteIdPath, runtime: RuntimeDep) -> RoutePublic:
    return RoutePublic.from_info(runtime.get_route(route_id))


@router.patch("/{route_id}", response_model=RoutePublic, responses=errors(400, 404, 422))
def rename_route(route_id: RouteIdPath, body: RouteRename, runtime: RuntimeDep) -> RoutePublic:
    return RoutePublic.from_info(runtime.rename_route(route_id, body.name))


@router.delete("/{route_id}", response_model=RouteDeleted, responses=errors(404, 409, 422))
def delete_route(route_id: RouteIdPath, runtime: RuntimeDep) -> RouteDeleted:
    """Delete a route with its frames, reference sets, runs, places and junctions (409 while
    in use); says which places, junctions and (planned) missions went with it."""
    return RouteDeleted.from_deletion(runtime.delete_route(route_id))


@router.get(
    "/{route_id}/thumbnail.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}, **errors(404, 422)},
)
def read_thumbnail(route_id: RouteIdPath, runtime: RuntimeDep) -> Response:
    """A PNG of the route's first panorama."""
    return Response(
        runtime.route_thumbnail(route_id),
        media_type="image/png",
        headers={"Cache-Control": "max-age=60"},
    )


@router.post(
    "/{route_id}/references", response_model=ReferencePublic, responses=errors(400, 404, 409, 422)
)
def select_references(
    route_id: RouteIdPath, body: ReferenceRequest, runtime: RuntimeDep
) -> ReferencePublic:
    """Select references from the teaching frames; returns their count and storage."""
    summary = runtime.select_references(
        route_id, body.max_separation_m, body.max_rotation_deg, body.sharp_turn_threshold,
        mode=body.mode,
    )  # fmt: skip
    return ReferencePublic.from_summary(summary)
