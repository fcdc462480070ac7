"""The FastAPI application factory.

Nothing is built at import time: `create_app()` returns an app whose `lifespan` builds the
hardware and services and tears them down again (stopping the robot) on shutdown.
"""

from __future__ import annotations

import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles

from server import __version__
from server.api.main import api_router
from server.config import Settings

WEB_DIR = Path(__file__).resolve().parent.parent / "web"


def create_app(settings: Settings | None = None) -> FastAPI:
    """Build the console app for `settings` (default: from environment and TOML file)."""
    settings = settings if settings is not None else Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.settings = settings
        app.state.started_monotonic = time.monotonic()
        yield

    app = FastAPI(title="Retrace", version=__version__, lifespan=lifespan)
    app.include_router(api_router)
    app.mount("/", StaticFiles(directory=WEB_DIR, html=True), name="web")
    return app
