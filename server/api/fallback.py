"""Answers for `/api` paths no operation takes: 405 with `Allow` for a known path asked with
the wrong method, 404 for an unknown one (JSON both). Without it the page's static mount at
`/` would answer any of them with its own 404. Known paths and methods come from the app's
own OpenAPI document, the contract clients see."""

from __future__ import annotations

import re
from functools import cache

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse

_ALL_METHODS = ["GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"]


def install_api_fallback(app: FastAPI) -> None:
    """Register the fallback; call after every API router is included."""

    @cache
    def operations() -> tuple[tuple[re.Pattern[str], frozenset[str]], ...]:
        out = []
        for template, item in app.openapi()["paths"].items():
            pattern = re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template))
            out.append((re.compile(pattern + "$"), frozenset(m.upper() for m in item)))
        return tuple(out)

    @app.api_route("/api/{rest:path}", methods=_ALL_METHODS, include_in_schema=False)
    async def api_fallback(request: Request, rest: str) -> JSONResponse:
        del rest
        path = request.url.path
        allowed = set().union(*(methods for rx, methods in operations() if rx.match(path)))
        if allowed:
            if "GET" in allowed:
                allowed.add("HEAD")
            return JSONResponse(
                {"detail": f"{request.method} is not allowed here", "error": "MethodNotAllowed"},
                status_code=405,
                headers={"Allow": ", ".join(sorted(allowed))},
            )
        return JSONResponse(
            {"detail": f"no API operation at {path}", "error": "NotFound"}, status_code=404
        )
