"""All REST and WebSocket routers under one `api_router`."""

from fastapi import APIRouter

from server.api.routes import status

api_router = APIRouter()
api_router.include_router(status.router)
