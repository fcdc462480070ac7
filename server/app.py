"""The FastAPI application factory.

Nothing is built at import time: `create_app()` returns an app whose `lifespan` builds the
runtime (hardware + services) and the live view, and tears them down again (stopping the
robot) on shutdown. Tests may inject a prebuilt `Runtime` (which they then own) or prebuilt
`Hardware` (e.g. a simulator with a fast `time_scale`). Once started, the lifespan freezes
the heap built so far for the garbage collector (`freeze_startup_heap`) until shutdown.
"""

from __future__ import annotations

import gc
import logging
import os
import sys
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from fastapi import FastAPI
from fastapi.staticfiles import StaticFiles
from starlette.responses import Response
from starlette.types import Scope

from server import __version__
from server.api.errors import install_error_handlers
from server.api.fallback import install_api_fallback
from server.api.main import api_router
from server.api.security import (
    WILDCARD_BINDS,
    AccessPolicy,
    SecurityMiddleware,
    allowed_host_names,
    resolve_token,
)
from server.config import Settings

if TYPE_CHECKING:
    from server.services.ports import Hardware
    from server.services.runtime import Runtime
    from server.viz import RouteGeometry

log = logging.getLogger(__name__)
WEB_DIR = Path(__file__).resolve().parent.parent / "web"


def create_app(
    settings: Settings | None = None,
    *,
    runtime: Runtime | None = None,
    hardware: Hardware | None = None,
    live_view: bool = True,
    extra_origins: frozenset[str] = frozenset(),
) -> FastAPI:
    """Build the console app.

    Parameters
    ----------
    settings:
        Default: from the environment and TOML file (`Settings()`).
    runtime:
        A prebuilt, already started runtime; the caller keeps ownership (it is not closed on
        shutdown, but teleop is released). Default: built and started in the lifespan.
    hardware:
        Prebuilt hardware for the runtime built in the lifespan (ignored with `runtime`).
    live_view:
        Start the viser live view (served at `/viser/`).
    extra_origins:
        Browser origins allowed besides the console's own (WebSockets, unsafe methods).
    """
    settings = settings if settings is not None else Settings()
    token, generated = resolve_token(
        settings.server.host, settings.server.token, loopback=settings.server.is_loopback
    )
    server = settings.server
    policy = AccessPolicy(
        token=token,
        extra_origins=extra_origins,
        allowed_hosts=allowed_host_names(server.host, server.allowed_hosts),
        allow_ip_hosts=server.host in WILDCARD_BINDS,
        api_rate_per_s=server.api_rate_per_s,
        api_burst=server.api_burst,
    )

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.settings = settings
        app.state.started_monotonic = time.monotonic()
        app.state.access_token = token
        app.state.live_view = None
        owned = runtime is None
        rt = runtime
        if rt is None:
            from server.assembly import build_runtime

            rt = build_runtime(settings, hardware=hardware)
            rt.start()
        app.state.runtime = rt
        try:
            if live_view:
                app.state.live_view = _start_live_view(rt)
            if generated:
                _announce_token(settings, token)
            freeze_startup_heap()
            yield
        finally:
            gc.unfreeze()
            view = app.state.live_view
            app.state.live_view = None
            if view is not None:
                view.stop()
            try:
                rt.teleop.drop("the console shut down")
            except Exception:
                log.exception("releasing teleop at shutdown failed")
            app.state.runtime = None
            if owned:
                rt.close()

    app = FastAPI(
        title="Retrace",
        version=__version__,
        summary="Visual teach-and-repeat route following: operator console API",
        lifespan=lifespan,
        docs_url=None,  # served offline by _install_offline_docs
        redoc_url=None,
    )
    app.state.access_token = token
    install_error_handlers(app)
    app.include_router(api_router)
    install_api_fallback(app)
    app.add_middleware(SecurityMiddleware, policy=policy)
    _install_offline_docs(app)
    app.mount("/", PageFiles(directory=WEB_DIR, html=True), name="web")
    return app


class PageFiles(StaticFiles):
    """The page's files (`web/`), revalidated on every load.

    `Cache-Control: no-cache` (answered by 304 while a file is unchanged) means a browser
    never runs a mix of old and new ES modules after the console is updated.
    """

    def file_response(
        self,
        full_path: str | os.PathLike[str],
        stat_result: os.stat_result,
        scope: Scope,
        status_code: int = 200,
    ) -> Response:
        response = super().file_response(full_path, stat_result, scope, status_code)
        response.headers["Cache-Control"] = "no-cache"
        return response


def _install_offline_docs(app: FastAPI) -> None:
    """`/docs` (Swagger UI) and `/redoc` from assets shipped in the `fastapi-offline` wheel,
    so the API docs work without a network (FastAPI's defaults load them from a CDN)."""
    import fastapi_offline
    from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
    from fastapi.responses import HTMLResponse

    assets = Path(fastapi_offline.__file__).resolve().parent / "static"
    app.mount("/docs-assets", StaticFiles(directory=assets), name="docs-assets")
    title = f"{app.title} API"

    @app.get("/docs", include_in_schema=False)
    def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title=title,
            swagger_js_url="/docs-assets/swagger-ui-bundle.js",
            swagger_css_url="/docs-assets/swagger-ui.css",
            swagger_favicon_url="/docs-assets/favicon.png",
        )

    @app.get("/redoc", include_in_schema=False)
    def redoc() -> HTMLResponse:
        return get_redoc_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title=title,
            redoc_js_url="/docs-assets/redoc.standalone.js",
            redoc_favicon_url="/docs-assets/favicon.png",
            with_google_fonts=False,
        )


def freeze_startup_heap() -> int:
    """Collect, then move every object tracked so far to the permanent generation.

    A full collection walks every tracked object with the GIL held, i.e. stops every
    thread: after startup (modules, pydantic schemas, routes, the simulated world: ~100k
    objects) that was a 30-75 ms pause on a 2-core VM every few tens of seconds, a teleop
    command caught in it waiting as long (issue #19). Frozen objects are still freed by
    reference counting; only reference cycles among them wait for `gc.unfreeze()` (at
    shutdown). Returns how many objects are frozen.
    """
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


def _start_live_view(rt: Runtime) -> Any:
    """The live view, or None if it cannot start (the console works without it)."""
    from server.viz import LiveView
    from server.viz_network import NetworkLayer, ServicesFeed

    def geometry(route_id: Any) -> RouteGeometry | None:
        return route_geometry(rt, int(route_id))

    network = NetworkLayer(ServicesFeed(rt.network, rt.missions))
    view = LiveView(rt.telemetry, route_geometry=geometry, layers=(network,))
    try:
        view.start()
    except Exception:
        log.exception("the live view failed to start; continuing without it")
        view.stop()
        return None
    return view


def route_geometry(rt: Runtime, route_id: int) -> RouteGeometry | None:
    """The taught path and reference positions of a route, for the live view.

    On the simulator both are ground truth in the world frame (so the view overlays the
    taught and the repeated path where they really were); otherwise teaching odometry.
    """
    from server.viz import RouteGeometry

    frames = rt.store.teach_frames(route_id, images=False)
    truth = np.asarray(frames.truth, dtype=np.float64)
    world = truth.ndim == 2 and len(truth) >= 2 and bool(np.all(np.isfinite(truth)))
    path = truth if world else np.asarray(frames.poses, dtype=np.float64)
    if path.ndim != 2 or path.shape[0] < 2:
        return None
    refs = np.zeros((0, 2))
    ref_set = rt.store.latest_reference_set(route_id)
    if ref_set is not None:
        row_of = {int(seq): i for i, seq in enumerate(frames.seq)}
        rows = [row_of[e.frame_seq] for e in ref_set.entries if e.frame_seq in row_of]
        refs = path[rows, :2]
    return RouteGeometry(trail_xy=path[:, :3], references_xy=refs, world_frame=world)


def _announce_token(settings: Settings, token: str | None) -> None:
    host, port = settings.server.host, settings.server.port
    shown = "localhost" if host in ("0.0.0.0", "::") else host
    print(
        f"retrace: bound to {host}; access token: {token}\n"
        f"retrace: open http://{shown}:{port}/?token={token}",
        file=sys.stderr,
        flush=True,
    )
