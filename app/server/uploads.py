"""What an upload must be before anything is stored: the image and its metadata.

Checked in order, cheapest first, each failure a 4xx with the reason: size, type by content
(JPEG/PNG magic bytes; the name and the declared content type are not trusted), file name and
metadata here; then `Store.add_capture` runs `storage.images.probe` before writing anything: the
header's pixel count (a decompression bomb is refused before any pixel is decoded) and a full
decode (truncated files).
"""
from __future__ import annotations

import json
from datetime import datetime
from typing import Literal

from fastapi import HTTPException
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from storage.accounts import NAME_PATTERN

MAX_UPLOAD_BYTES = 20 * 1024 * 1024   # far above a camera frame, small enough that no client fills the disk
MAX_METADATA_BYTES = 16 * 1024
JPEG_MAGIC, PNG_MAGIC = b"\xff\xd8\xff", b"\x89PNG\r\n\x1a\n"


class BodyTooLarge(Exception):
    """Raised while a request body streams in, once it passes the limit (app.BodyLimit answers 413)."""


class CaptureMetadata(BaseModel):
    """The JSON `metadata` part of an upload (every field optional, none unknown)."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    robot: str | None = Field(None, pattern=NAME_PATTERN.pattern, description="must match the token's robot")
    captured_at: datetime | None = Field(None, description="ISO 8601 time the image was taken")
    pose: tuple[float, float, float] | None = Field(None, description="x, y (metres), yaw (radians)")
    camera_height: float | None = Field(None, ge=0, le=10, description="metres above the floor")
    lighting: Literal["day", "night", "unknown"] = "unknown"
    filename: str | None = Field(None, max_length=255, description="the robot's file name, no folders")


def check_filename(name: str | None) -> None:
    """Refuse names that could be paths: the server never uses them as such, but a name that
    carries folders or `..` is a client bug or an attack, and the sender should hear so."""
    if name is None:
        return
    bad = [c for c in ("/", "\\", "\x00") if c in name]
    if bad or name in (".", "..") or ".." in name or any(ord(c) < 32 for c in name) or len(name) > 255:
        raise HTTPException(
            422, f"file name {name!r} is not allowed: send a plain name without folders, '..' or control characters"
        )


def parse_metadata(text: str | bytes | None) -> CaptureMetadata:
    if text is None or text == "" or text == b"":
        return CaptureMetadata()
    if len(text) > MAX_METADATA_BYTES:
        raise HTTPException(413, f"metadata is over {MAX_METADATA_BYTES} bytes; send only the documented fields")
    try:
        if not isinstance(json.loads(text), dict):
            raise HTTPException(422, "metadata must be a JSON object, e.g. {\"robot\": \"giraff-x\"}")
        return CaptureMetadata.model_validate_json(text)
    except json.JSONDecodeError as error:
        raise HTTPException(422, f"metadata is not valid JSON ({error.msg} at position {error.pos})") from None
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "metadata"
        raise HTTPException(422, f"metadata field {where!r}: {first['msg']}") from None


def check_image(data: bytes) -> None:
    """Size and kind by content; HTTPException with the reason when it is not acceptable.

    The pixel-count and full-decode checks are `storage.images.probe`, which `Store.add_capture`
    runs before writing anything (once: a second decode here would double the cost)."""
    if len(data) == 0:
        raise HTTPException(422, "the image is empty (0 bytes): send the JPEG or PNG file's bytes")
    if len(data) > MAX_UPLOAD_BYTES:
        raise HTTPException(413, f"the image is over {MAX_UPLOAD_BYTES // (1024 * 1024)} MB; downscale or recompress it")
    if not (data.startswith(JPEG_MAGIC) or data.startswith(PNG_MAGIC)):
        raise HTTPException(415, "the file is not a JPEG or PNG image (judged by its content, not its name)")
