"""The error responses each operation declares in the OpenAPI document.

Every error body is `ErrorBody`: a domain error's sentence (with its class in `error` and, for
some, a `hint` saying what to do), or a list of validation errors naming the bad fields.
Answers of the security middleware (401 token, 413 size, 421 host, 429 rate) apply to every
operation alike and are described in `server.api.security`, not repeated per operation.
"""

from __future__ import annotations

from typing import Any

from server.api.schemas import ErrorBody

_MEANING = {
    400: "the body is not valid JSON",
    404: "no such route, run or reference set",
    409: "refused in the current state (busy, latched E-STOP, not at the route start...)",
    422: "a malformed or meaningless request (names the bad fields)",
    503: "the runtime, the robot, the camera or the simulator is not available",
}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """`responses=` for an operation that can answer with these error `codes`."""
    return {code: {"model": ErrorBody, "description": _MEANING[code]} for code in codes}


#: Every operation that needs the runtime can answer 503 while it is not running.
RUNTIME = errors(503)
