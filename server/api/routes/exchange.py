"""Data exchange: run trajectories (JSON, CSV), MCAP exports and recorded-drive imports.

- `GET /api/runs/{id}/trajectory`: per step time, distance, estimate, odometry, command,
  peak, and on the simulator truth and `lateral_cm` (`TrajectoryPublic`);
- `GET /api/runs/{id}/trajectory.csv`: the same steps as CSV (`trajectory.CSV_COLUMNS`);
- `GET /api/runs/{id}/export.mcap`, `GET /api/routes/{id}/export.mcap`: MCAP with the
  Foxglove schemas (`server.services.exchange.mcap_export`), streamed;
- `POST /api/routes/import?image_topic=T&odom_topic=T[&name=N][&unwarped=true]`: the body is
  the recording (a ROS 1 bag, an MCAP file, or a zip of a ROS 2 bag folder), at most
  `IMPORT_MAX_BYTES` -> `ImportPublic`.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Annotated, Any

from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import JSONResponse, StreamingResponse
from starlette.concurrency import run_in_threadpool

from server.api.deps import RouteIdPath, RunIdPath, RuntimeDep
from server.api.exchange_schemas import ImportPublic, TrajectoryPublic
from server.api.limits import IMPORT_MAX_BYTES
from server.api.responses import RUNTIME, errors
from server.api.schemas import ErrorBody
from server.services.errors import InvalidRequest

router = APIRouter(tags=["exchange"], responses=RUNTIME)

MCAP_MEDIA_TYPE = "application/x-mcap"
#: Exports up to this size stay in memory while written; larger ones spill to a temp file.
_SPOOL_BYTES = 16 * 1024 * 1024
_CHUNK_BYTES = 1024 * 1024

_MCAP_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {
        "content": {MCAP_MEDIA_TYPE: {"schema": {"type": "string", "format": "binary"}}},
        "description": "an MCAP file (Foxglove well-known schemas)",
    },
    **errors(404, 422),
}


@router.get(
    "/api/runs/{run_id}/trajectory",
    response_model=TrajectoryPublic,
    responses=errors(404, 422),
)
def read_trajectory(run_id: RunIdPath, runtime: RuntimeDep) -> TrajectoryPublic:
    """A recorded run step by step (422 if its steps were dropped)."""
    return TrajectoryPublic.from_trajectory(runtime.exchange.trajectory(run_id))


@router.get(
    "/api/runs/{run_id}/trajectory.csv",
    response_class=Response,
    responses={200: {"content": {"text/csv": {"schema": {"type": "string"}}}}, **errors(404, 422)},
)
def read_trajectory_csv(run_id: RunIdPath, runtime: RuntimeDep) -> Response:
    """The trajectory as CSV (one row per step; empty cells where a value does not exist)."""
    text = runtime.exchange.trajectory(run_id).to_csv()
    return Response(
        text,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="run-{run_id}-trajectory.csv"'},
    )


def _streamed(write: Callable[[IO[bytes]], Any], filename: str) -> StreamingResponse:
    """Write an export into a spooled temp file (domain errors raise here, before the
    response starts), then stream it in chunks."""
    spool = tempfile.SpooledTemporaryFile(max_size=_SPOOL_BYTES)  # noqa: SIM115 (streamed)
    try:
        write(spool)
        size = spool.tell()
        spool.seek(0)
    except BaseException:
        spool.close()
        raise

    def chunks() -> Iterator[bytes]:
        with spool:
            while block := spool.read(_CHUNK_BYTES):
                yield block

    return StreamingResponse(
        chunks(),
        media_type=MCAP_MEDIA_TYPE,
        headers={
            "Content-Disposition": f'attachment; filename="{filename}"',
            "Content-Length": str(size),
        },
    )


@router.get(
    "/api/runs/{run_id}/export.mcap", response_class=StreamingResponse, responses=_MCAP_RESPONSE
)
def export_run(run_id: RunIdPath, runtime: RuntimeDep) -> StreamingResponse:
    """The recorded run as MCAP: panoramas, references, poses, TF, commands, diagnostics,
    ICC curves, belief, stop reason, simulator truth (422 if it recorded no steps)."""
    return _streamed(
        lambda out: runtime.exchange.export_run(run_id, out),  # type: ignore[arg-type]
        f"retrace-run-{run_id}.mcap",
    )


@router.get(
    "/api/routes/{route_id}/export.mcap",
    response_class=StreamingResponse,
    responses=_MCAP_RESPONSE,
)
def export_route(route_id: RouteIdPath, runtime: RuntimeDep) -> StreamingResponse:
    """The taught route as MCAP: teaching frames, odometry, TF, path, references."""
    return _streamed(
        lambda out: runtime.exchange.export_route(route_id, out),  # type: ignore[arg-type]
        f"retrace-route-{route_id}.mcap",
    )


@router.api_route(
    "/api/routes/import",
    methods=["GET", "HEAD", "PUT", "PATCH", "DELETE", "OPTIONS"],
    include_in_schema=False,
)
def import_wrong_method(request: Request) -> JSONResponse:
    """405 for other methods: without it `/api/routes/{route_id}` takes "import" for an id
    (422). This router is included before the routes router."""
    return JSONResponse(
        {"detail": f"{request.method} is not allowed here", "error": "MethodNotAllowed"},
        status_code=405,
        headers={"Allow": "POST"},
    )


Topic = Annotated[str, Query(min_length=1, max_length=256, pattern=r"^\S+$")]


@router.post(
    "/api/routes/import",
    response_model=ImportPublic,
    responses={
        413: {"model": ErrorBody, "description": f"the upload is over {IMPORT_MAX_BYTES} bytes"},
        **errors(404, 422),
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "description": "the recording: a ROS 1 .bag, an .mcap file, or a .zip of a ROS 2 "
            f"bag folder (metadata.yaml + .db3 or .mcap); at most {IMPORT_MAX_BYTES} bytes",
            "content": {
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}
            },
        }
    },
)
async def import_route(
    request: Request,
    runtime: RuntimeDep,
    image_topic: Topic,
    odom_topic: Topic,
    name: Annotated[str, Query(min_length=1, max_length=200)] = "imported drive",
    unwarped: bool = False,
    filename: Annotated[str | None, Query(max_length=255)] = None,
) -> ImportPublic:
    """Make a route of a recorded drive (raw frames unwarped with the camera in use, or
    panoramas with `unwarped=true`); 422 names what is wrong and the topics that are there."""
    with tempfile.TemporaryDirectory(prefix="retrace-upload-") as folder:
        path = Path(folder) / "upload"
        size = 0
        with path.open("wb") as out:
            async for block in request.stream():
                size += len(block)
                if size > IMPORT_MAX_BYTES:
                    raise InvalidRequest(f"the upload is over {IMPORT_MAX_BYTES} bytes")
                # off the event loop: a slow disk must not stall the E-STOP and teleop
                await run_in_threadpool(out.write, block)
        if size == 0:
            raise InvalidRequest("the request body is empty: send the recording's bytes")
        result = await run_in_threadpool(
            runtime.exchange.import_recording,
            path,
            image_topic=image_topic,
            odom_topic=odom_topic,
            name=name,
            unwarped=unwarped,
            source=filename,
        )
    return ImportPublic.from_result(result)
