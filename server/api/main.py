"""All REST and WebSocket routers under one `api_router`."""

from fastapi import APIRouter

from server.api.routes import (
    camera,
    exchange,
    routes,
    runs,
    sim,
    status,
    teach,
    viser_proxy,
    ws,
)

api_router = APIRouter()
for module in (status, teach, routes, runs, exchange, sim, ws, viser_proxy, camera):
    api_router.include_router(module.router)
