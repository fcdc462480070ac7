"""Teaching: record a route while the operator drives."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import RuntimeDep
from server.api.responses import RUNTIME, errors
from server.api.schemas import TeachProgressPublic, TeachStart, TeachStarted, TeachSummaryPublic

router = APIRouter(prefix="/api/teach", tags=["teach"], responses=RUNTIME)


@router.post("/start", response_model=TeachStarted, responses=errors(400, 409, 422))
def start_teaching(body: TeachStart, runtime: RuntimeDep) -> TeachStarted:
    """Start recording a new route named `name` (409 if teaching or repeating)."""
    return TeachStarted(route_id=runtime.teach_start(body.name))


@router.post("/stop", response_model=TeachSummaryPublic, responses=errors(409, 422))
def stop_teaching(runtime: RuntimeDep) -> TeachSummaryPublic:
    """Finish teaching: the route is stored (409 if not teaching)."""
    return TeachSummaryPublic.from_summary(runtime.teach_stop())


@router.get("", response_model=TeachProgressPublic)
def read_teaching(runtime: RuntimeDep) -> TeachProgressPublic:
    """Live distance and frame counters of the teaching session."""
    return TeachProgressPublic.from_progress(runtime.teach_progress())
