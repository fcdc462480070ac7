"""All REST and WebSocket routers under one `api_router`."""

from fastapi import APIRouter

from server.api.routes import (
    camera,
    exchange,
    experiences,
    localise,
    network,
    routes,
    runs,
    sim,
    status,
    teach,
    viser_proxy,
    ws,
)

api_router = APIRouter()
# exchange before routes: its /api/routes/import must not be read as /api/routes/{route_id}
for module in (
    status, teach, exchange, routes, experiences, localise, network, runs, sim, ws, viser_proxy,
    camera,
):
    api_router.include_router(module.router)
