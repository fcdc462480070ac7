"""Camera setup (the page's Camera panel): live raw frame, preview, fit, check, save.

| endpoint | request -> response |
|---|---|
| `GET /api/camera` | -> `{"camera", "camera_file", "frame_shape"}` (the model in use) |
| `GET /api/camera/frame.jpg` | -> the newest raw frame (JPEG) |
| `POST /api/camera/panorama` | camera -> the newest frame unwarped with it (PNG) |
| `POST /api/camera/fit` | `{"frames", "interval_s"}` -> fit + suggested camera |
| `POST /api/camera/check` | `{"camera", "turn_deg"}` -> commanded vs measured turn |
| `PUT /api/camera` | camera -> written to the settings' camera file, used from now on |
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import cv2
from fastapi import APIRouter, Depends, Request, Response
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from server.api.deps import RuntimeDep, SettingsDep
from server.api.responses import errors
from server.services.camera_setup import CameraModel, CameraSetup, model_from_fit
from server.services.errors import HardwareUnavailable, InvalidRequest

# Every camera operation may meet a malformed body, a busy console or a missing camera.
router = APIRouter(prefix="/api/camera", tags=["camera"], responses=errors(400, 409, 422, 503))

Pair = tuple[float, float]
#: Longest a fit request collects frames for (s, wall clock).
MAX_FIT_WAIT_S = 4.0


class CameraBody(BaseModel):
    """A camera file's contents (DESIGN section 2); pixels and degrees."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    @field_validator(
        "center_px", "radius_px", "elevation_deg", "forward_deg", "width_px", "height_px",
        mode="before",
    )
    @classmethod
    def _no_booleans(cls, value: Any) -> Any:
        items = value if isinstance(value, list | tuple) else [value]
        if any(isinstance(v, bool) for v in items):
            raise ValueError("a number is needed, not true/false")
        return value

    center_px: Annotated[Pair, Field(description="mirror centre x, y (px)")]
    radius_px: Annotated[Pair, Field(description="radii of elevation_deg[0], [1] (px)")]
    elevation_deg: Pair = (-50.0, 20.0)
    forward_deg: float = 90.0
    bearing_clockwise: bool = True
    width_px: int = Field(360, ge=8, le=2048)
    height_px: int = Field(70, ge=3, le=512)

    def to_model(self) -> CameraModel:
        """The core model; `InvalidRequest` (422) for an impossible geometry."""
        if max(abs(v) for v in (*self.center_px, *self.radius_px)) > 20000:
            raise InvalidRequest("camera pixel values must be within +/-20000")
        if max(abs(v) for v in self.elevation_deg) > 90:
            raise InvalidRequest("elevation_deg must be within -90..90")
        try:
            return CameraModel(
                center_px=self.center_px,
                radius_px=self.radius_px,
                elevation_deg=self.elevation_deg,
                forward_deg=self.forward_deg % 360.0,
                bearing_clockwise=self.bearing_clockwise,
                width_px=self.width_px,
                height_px=self.height_px,
            )
        except ValueError as error:
            raise InvalidRequest(str(error)) from error

    @classmethod
    def from_model(cls, model: CameraModel) -> CameraBody:
        return cls.model_validate(model, from_attributes=True)  # the same-named fields


class CameraInfo(BaseModel):
    camera: CameraBody
    camera_file: str | None = Field(description="the file Save writes (None: not set)")
    frame_shape: tuple[int, int] | None = Field(description="raw frame height, width (px)")


class FitRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)

    frames: int = Field(1, ge=1, le=15, description="frames to fit")
    interval_s: float = Field(0.25, ge=0.0, le=1.0, description="wall time between frames")

    @model_validator(mode="after")
    def _bounded(self) -> FitRequest:
        if self.frames * self.interval_s > MAX_FIT_WAIT_S:
            raise ValueError(
                f"frames x interval_s must be at most {MAX_FIT_WAIT_S:g} s (one request "
                "collects the frames while the operator waits)"
            )
        return self


class FitPublic(BaseModel):
    center_px: Pair
    radius_px: Pair
    residual_px: float | None
    frames_used: int
    rim_radius_px: float
    cue: str
    disagreeing: list[int]
    warnings: list[str]
    camera: CameraBody = Field(description="the camera in use with the fitted centre and radii")


class CheckRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    camera: CameraBody
    turn_deg: float = Field(30.0, ge=-80.0, le=80.0, description="turn, deg CCW (5..80 either way)")

    @field_validator("turn_deg", mode="before")
    @classmethod
    def _no_boolean(cls, value: Any) -> Any:
        if isinstance(value, bool):
            raise ValueError("a number is needed, not true/false")
        return value


class CheckPublic(BaseModel):
    commanded_deg: float
    measured_deg: float
    peak: float
    bearing_ok: bool
    scale: float
    scale_ok: bool
    centre_error_px: Pair | None = Field(
        description="estimated model centre - true centre (px); null with a wrong bearing"
    )
    centre_ok: bool | None
    suggested_center_px: Pair | None = Field(description="a hint when the centre looks off")
    summary: str
    corrected: CameraBody = Field(description="the camera with the bearing corrected")


class SavedPublic(BaseModel):
    camera_file: str
    camera: CameraBody


def get_camera_setup(request: Request, runtime: RuntimeDep, settings: SettingsDep) -> CameraSetup:
    """One `CameraSetup` per app and runtime (made on first use)."""
    setup = getattr(request.app.state, "camera_setup", None)
    if isinstance(setup, CameraSetup) and setup.runtime is runtime:
        return setup
    fresh = CameraSetup(runtime, settings.camera.camera_file)
    request.app.state.camera_setup = fresh
    return fresh


CameraSetupDep = Annotated[CameraSetup, Depends(get_camera_setup)]
NO_STORE = {"Cache-Control": "no-store"}


@router.get("", response_model=CameraInfo)
def read_camera(setup: CameraSetupDep) -> CameraInfo:
    """The camera model the console unwarps with, and the file Save writes."""
    shape: tuple[int, int] | None = None
    try:
        h, w = setup.raw_frame().shape[:2]
        shape = (int(h), int(w))
    except HardwareUnavailable:
        pass  # no frame yet: the panel shows the model anyway
    return CameraInfo(
        camera=CameraBody.from_model(setup.model()),
        camera_file=None if setup.camera_file is None else str(setup.camera_file),
        frame_shape=shape,
    )


@router.get("/frame.jpg", response_class=Response, responses={200: {"content": {"image/jpeg": {}}}})
def read_frame(setup: CameraSetupDep) -> Response:
    """The newest raw camera frame (JPEG)."""
    ok, buf = cv2.imencode(".jpg", setup.raw_frame(), [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        raise InvalidRequest("the frame cannot be encoded")
    return Response(buf.tobytes(), media_type="image/jpeg", headers=NO_STORE)


@router.post("/panorama", response_class=Response, responses={200: {"content": {"image/png": {}}}})
def preview_panorama(body: CameraBody, setup: CameraSetupDep) -> Response:
    """The newest frame unwarped with the given camera (PNG; column 0 looks at -180 deg)."""
    pano = setup.panorama(body.to_model())
    ok, buf = cv2.imencode(".png", pano, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    if not ok:
        raise InvalidRequest("the panorama cannot be encoded")
    return Response(buf.tobytes(), media_type="image/png", headers=NO_STORE)


@router.post("/fit", response_model=FitPublic)
def fit_camera(body: FitRequest, setup: CameraSetupDep) -> FitPublic:
    """Fit the mirror on the newest frames (422 with a sentence when there is none)."""
    fit = setup.fit(body.frames, body.interval_s)
    return FitPublic(
        center_px=fit.center_px,
        radius_px=fit.radius_px,
        residual_px=fit.residual_px if math.isfinite(fit.residual_px) else None,
        frames_used=len(fit.frames_used),
        rim_radius_px=fit.rim_radius_px,
        cue=fit.cue,
        disagreeing=list(fit.disagreeing),
        warnings=list(fit.warnings),
        camera=CameraBody.from_model(model_from_fit(fit, base=setup.model())),
    )


@router.post("/check", response_model=CheckPublic)
def check_camera(body: CheckRequest, setup: CameraSetupDep) -> CheckPublic:
    """Turn the robot on the spot by `turn_deg` and compare with the panorama shift
    (409 unless the console is idle; the robot moves!)."""
    if abs(body.turn_deg) < 5.0:
        raise InvalidRequest("turn_deg must be 5..80 deg either way")
    result = setup.check(body.camera.to_model(), body.turn_deg)
    c = result.check
    hint = result.suggested_center_px
    return CheckPublic(
        commanded_deg=c.commanded_deg,
        measured_deg=c.measured_deg,
        peak=c.peak,
        bearing_ok=c.bearing_ok,
        scale=c.scale,
        scale_ok=c.scale_ok,
        centre_error_px=c.centre_error_px,
        centre_ok=c.centre_ok,
        suggested_center_px=None if hint is None else (hint[0], hint[1]),
        summary=c.summary(),
        corrected=CameraBody.from_model(result.corrected),
    )


@router.put("", response_model=SavedPublic)
def save_camera(body: CameraBody, setup: CameraSetupDep) -> SavedPublic:
    """Write the camera file named in the settings; the console uses it from the next
    frame on (409 without a camera file in the settings, or while teaching/repeating)."""
    model = body.to_model()
    path = setup.save(model)
    return SavedPublic(camera_file=str(path), camera=CameraBody.from_model(model))
