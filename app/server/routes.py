"""The HTTP API under /api/v1/: environments, captures and uploads, exports, reports, models.

Handlers that touch SQLite or the image files are plain `def` (FastAPI runs them on its thread
pool, and the Store gives each thread its own connection); the upload handler is async only to
read the multipart body after the caller is known, then hands the work to the pool.
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import io
import tempfile
import zipfile
from pathlib import Path
from typing import Literal

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, Response
from starlette.datastructures import UploadFile

from app import deployment
from app.report import build_report
from app.server import uploads
from app.server.auth import SESSION_COOKIE, Principal, current, technician
from app.server.login import check_login, logged_in
from app.server.schemas import (
    CaptureList,
    CaptureOut,
    EnvironmentCreate,
    EnvironmentOut,
    ErrorBody,
    HashAnswer,
    HashCheck,
    Health,
    LoginAnswer,
    LoginRequest,
)
from labeling.exporter import WRITERS, export_env
from storage import AlreadyExists, Store, StoreError
from storage.records import LABEL_STATES, Environment
from storage.results import MODES, Results

try:
    VERSION = importlib.metadata.version("doorqual")
except importlib.metadata.PackageNotFoundError:  # running from a source tree that was not installed
    VERSION = "0+unknown"
ERRORS = {code: {"model": ErrorBody} for code in (400, 401, 403, 404, 409, 413, 415, 422, 429)}
router = APIRouter(prefix="/api/v1", responses=ERRORS)

UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["image"],
                    "properties": {
                        "image": {"type": "string", "format": "binary", "description": "JPEG or PNG, at most 20 MB"},
                        "metadata": {
                            "type": "string",
                            "description": "JSON object: robot, captured_at, pose [x, y, yaw], camera_height, "
                            "lighting (day|night|unknown), filename",
                        },
                    },
                }
            }
        },
    }
}


def _store(request: Request) -> Store:
    return request.app.state.store


def _environment(store: Store, principal: Principal, name: str) -> Environment:
    """The named environment, if the caller may use it (403 for a robot outside its scope)."""
    try:
        env = store.environment(name)
    except StoreError:
        if not principal.is_technician:
            # Don't tell a robot which environments exist beyond its own.
            raise HTTPException(403, f"this token may not use environment {name!r}") from None
        raise HTTPException(404, f"no environment {name!r}; create it with `doorqual env create NAME`") from None
    if not principal.may_use(env.id):
        raise HTTPException(
            403, f"this token may not use environment {name!r} (it is for {', '.join(principal.token.environment_names)})"
        )
    return env


def _capture_out(store: Store, capture, env_name: str) -> CaptureOut:
    return CaptureOut.of(capture, env_name, len(store.boxes(capture.id)))


@router.get("/health", response_model=Health, responses={})
def health(request: Request) -> Health:
    return Health(status="ok", version=VERSION, login_required=not request.app.state.local_mode
                  or request.app.state.accounts.has_users())


@router.post("/login", response_model=LoginAnswer)
async def login(request: Request, body: LoginRequest) -> Response:
    value = await check_login(request, body.name, body.password)
    return logged_in(request, value, body.name)


@router.post("/logout", status_code=204, response_class=Response)
def logout(request: Request) -> Response:
    request.app.state.accounts.end_session(request.cookies.get(SESSION_COOKIE))
    response = Response(status_code=204)
    response.delete_cookie(SESSION_COOKIE, path="/")
    return response


@router.get("/environments", response_model=list[EnvironmentOut])
def list_environments(request: Request, principal: Principal = Depends(technician)) -> list[EnvironmentOut]:
    store = _store(request)
    out = []
    for env in store.environments():
        count = store.capture_count(env.id)
        out.append(EnvironmentOut(id=env.id, name=env.name, created=env.created, captures=count.total,
                                  labelled=count.labelled))
    return out


@router.post("/environments", response_model=EnvironmentOut, status_code=201)
def create_environment(request: Request, body: EnvironmentCreate, principal: Principal = Depends(technician)):
    try:
        env = _store(request).create_environment(body.name)
    except AlreadyExists as error:
        return JSONResponse({"error": str(error)}, status_code=409)
    except StoreError as error:
        return JSONResponse({"error": str(error)}, status_code=422)
    return EnvironmentOut(id=env.id, name=env.name, created=env.created, captures=0, labelled=0)


@router.get("/environments/{env}/captures", response_model=CaptureList)
def list_captures(
    request: Request,
    env: str,
    quarter: int | None = Query(None, ge=1, le=4),
    state: Literal[LABEL_STATES] | None = None,
    offset: int = Query(0, ge=0, description="skip this many (in arrival order)"),
    limit: int = Query(1000, ge=1, le=10_000, description="at most this many"),
    principal: Principal = Depends(current),
) -> CaptureList:
    """Captures and their label state, in arrival order; `count` is the total before paging."""
    store = _store(request)
    environment = _environment(store, principal, env)
    every = store.captures(environment.id, quarter=quarter, state=state)
    captures = every[offset:offset + limit]
    counts = store.box_counts(environment.id)
    items = [CaptureOut.of(c, environment.name, counts.get(c.id, 0)) for c in captures]
    return CaptureList(environment=environment.name, count=len(every), offset=offset, captures=items)


@router.post("/environments/{env}/captures/check", response_model=HashAnswer)
def check_hashes(request: Request, env: str, body: HashCheck, principal: Principal = Depends(current)) -> HashAnswer:
    """Which of these images the server already has (what a resuming upload may skip)."""
    store = _store(request)
    environment = _environment(store, principal, env)
    wanted = list(dict.fromkeys(body.sha256))
    present = store.known_hashes(environment.id, wanted)
    return HashAnswer(present=[h for h in wanted if h in present], missing=[h for h in wanted if h not in present])


@router.post(
    "/environments/{env}/captures",
    response_model=CaptureOut,
    status_code=201,
    openapi_extra=UPLOAD_BODY,
    responses={200: {"model": CaptureOut, "description": "the same bytes were uploaded before: that capture"}},
)
async def upload_capture(request: Request, env: str) -> Response:
    """Upload one image (multipart: `image` + JSON `metadata`); the same bytes again → 200."""
    store = _store(request)
    principal = await run_in_threadpool(current, request)
    environment = await run_in_threadpool(_environment, store, principal, env)
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > uploads.MAX_UPLOAD_BYTES + 64 * 1024:
        raise HTTPException(413, f"the upload is over {uploads.MAX_UPLOAD_BYTES // (1024 * 1024)} MB; downscale or recompress it")
    if not request.headers.get("content-type", "").startswith("multipart/form-data"):
        raise HTTPException(415, "send multipart/form-data with an `image` file and a JSON `metadata` field")
    try:
        form = await request.form(max_files=1, max_fields=1, max_part_size=uploads.MAX_METADATA_BYTES)
    except HTTPException as error:
        raise HTTPException(400 if error.status_code >= 500 else error.status_code, error.detail) from None
    except uploads.BodyTooLarge:
        raise
    except Exception as error:  # python-multipart's parse errors: a malformed body
        raise HTTPException(400, f"the multipart body could not be read ({error})") from None
    try:
        image = form.get("image")
        if not isinstance(image, UploadFile):
            raise HTTPException(422, "the `image` part is missing: send the file as multipart field `image`")
        metadata_part = form.get("metadata")
        if isinstance(metadata_part, UploadFile):
            metadata_part = await metadata_part.read(uploads.MAX_METADATA_BYTES + 1)
        meta = uploads.parse_metadata(metadata_part)
        uploads.check_filename(image.filename)
        uploads.check_filename(meta.filename)
        data = await image.read(uploads.MAX_UPLOAD_BYTES + 1)
    finally:
        await form.close()
    if principal.token is not None and meta.robot is not None and meta.robot != principal.name:
        raise HTTPException(403, f"metadata says robot {meta.robot!r} but the token is for {principal.name!r}")
    return await run_in_threadpool(_store_capture, store, environment, principal, meta, data)


def _store_capture(store: Store, environment: Environment, principal: Principal, meta, data: bytes) -> Response:
    uploads.check_image(data)
    sha256 = hashlib.sha256(data).hexdigest()
    existed = store.find_capture(environment.id, sha256) is not None
    robot = principal.name if principal.token is not None else meta.robot
    try:
        capture = store.add_capture(
            environment.id, data, robot=robot, pose=meta.pose, camera_height=meta.camera_height,
            lighting=meta.lighting,
            captured_at=meta.captured_at.isoformat() if meta.captured_at is not None else None,
        )
    except StoreError as error:
        raise HTTPException(422, str(error).splitlines()[0]) from None
    body = _capture_out(store, capture, environment.name).model_dump(mode="json")
    return JSONResponse(body, status_code=200 if existed else 201)


@router.get(
    "/environments/{env}/export",
    response_class=Response,
    responses={200: {"content": {"application/zip": {}}, "description": "the labels in the chosen format, zipped"}},
)
def export_labels(
    request: Request, env: str, format: Literal[tuple(WRITERS)] = "coco",
    principal: Principal = Depends(technician),
) -> Response:
    store = _store(request)
    environment = _environment(store, principal, env)
    with tempfile.TemporaryDirectory(prefix="doorqual-export-") as folder:
        export_env(store, environment.name, format, Path(folder))
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in sorted(Path(folder).rglob("*")):
                if path.is_file():
                    archive.write(path, path.relative_to(folder).as_posix())
    filename = f"{environment.name}-{format}.zip".replace('"', "")
    return Response(buffer.getvalue(), media_type="application/zip",
                    headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get("/environments/{env}/report", response_model=dict)
def qualification_report(
    request: Request, env: str, mode: Literal[MODES] = "paper",
    principal: Principal = Depends(technician),
) -> dict:
    """The qualification table (GD, QD25, ...) as `doorqual report --json` prints it."""
    store = _store(request)
    environment = _environment(store, principal, env)
    return build_report(store, environment, mode=mode)


@router.get(
    "/environments/{env}/model",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}, "description": "the deployed checkpoint"}},
)
async def download_model(request: Request, env: str, format: Literal[deployment.FORMATS] = "pt",
                         principal: Principal = Depends(current)) -> FileResponse:
    """The environment's deployed detector (its newest fresh QD100, else its best-trained QD): the
    checkpoint, or with `format=onnx` the file a robot runs with ONNX Runtime (exported on the
    first request, a few seconds)."""
    store = _store(request)
    environment = _environment(store, principal, env)
    found = deployment.deployed(store, environment.id)
    if found is None:
        raise HTTPException(404, f"no qualified model file for {environment.name!r} yet: label its quarters "
                                 "and let the worker train")
    model, checkpoint = found
    path = await run_in_threadpool(deployment.robot_file, checkpoint, format)
    headers = {"X-Model-Row": model.row_name, "X-Model-SHA256": model.sha256 or ""}
    return FileResponse(path, media_type="application/octet-stream",
                        filename=f"{environment.name}-{model.row_name.lower()}.{format}", headers=headers)
