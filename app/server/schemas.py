"""The API's JSON bodies, as pydantic models (they are what the OpenAPI document shows)."""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from storage.records import Capture


class ErrorBody(BaseModel):
    """Every 4xx/5xx answer: one line saying what was wrong and how to fix it."""

    error: str


class Health(BaseModel):
    status: Literal["ok"]
    version: str
    login_required: bool


class LoginRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(max_length=64)
    password: str = Field(max_length=1024)


class LoginAnswer(BaseModel):
    user: str


class EnvironmentCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=100, description="e.g. lab-floor-1")


class EnvironmentOut(BaseModel):
    id: int
    name: str
    created: str
    captures: int
    labelled: int


class CaptureOut(BaseModel):
    id: int
    environment: str
    sha256: str
    width: int
    height: int
    quarter: int
    state: Literal["unlabelled", "labelled", "skipped"]
    version: int
    boxes: int
    captured_at: str | None
    robot: str | None
    pose: Annotated[list[float], Field(min_length=3, max_length=3)] | None = Field(
        description="x, y (metres), yaw (radians), or null"
    )
    camera_height: float | None
    lighting: Literal["day", "night", "unknown"]
    created: str

    @classmethod
    def of(cls, capture: Capture, environment: str, boxes: int) -> CaptureOut:
        return cls(
            id=capture.id, environment=environment, sha256=capture.sha256, width=capture.width,
            height=capture.height, quarter=capture.quarter, state=capture.state, version=capture.version,
            boxes=boxes, captured_at=capture.captured_at, robot=capture.robot,
            pose=list(capture.pose) if capture.pose is not None else None, camera_height=capture.camera_height, lighting=capture.lighting,
            created=capture.created,
        )


class CaptureList(BaseModel):
    environment: str
    count: int = Field(description="captures matching the filters, all pages together")
    offset: int
    captures: list[CaptureOut]


class HashCheck(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sha256: list[Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]] = Field(
        max_length=10_000, description="lower-case hex SHA-256 of each image's bytes"
    )


class HashAnswer(BaseModel):
    present: list[str] = Field(description="hashes the server has for this environment")
    missing: list[str] = Field(description="hashes to upload")
