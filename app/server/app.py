"""`create_app(data_dir, ui_port=...)`: the API, the login page and the proxy to viser, on one port."""
from __future__ import annotations

from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, HTTPException, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.server import login, routes
from app.server.proxy import ViserProxy
from app.server.uploads import MAX_UPLOAD_BYTES, BodyTooLarge
from labeling import LabelError
from storage import Store, StoreError
from storage.accounts import Accounts

# Bodies above this are cut off while they stream in (the upload limit plus multipart overhead).
MAX_BODY_BYTES = MAX_UPLOAD_BYTES + 256 * 1024


class BodyLimit:
    """ASGI middleware: refuse a request body over `limit` bytes as it arrives (413), so a
    client that sends no Content-Length cannot fill the disk with a spooled upload."""

    def __init__(self, app, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        seen, started = 0, False

        async def limited_receive():
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise BodyTooLarge()
            return message

        async def tracking_send(message):
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge:
            if started:
                raise
            mb = MAX_UPLOAD_BYTES // (1024 * 1024)
            response = JSONResponse({"error": f"the request body is over {mb} MB; downscale or recompress the image"},
                                    status_code=413)
            await response(scope, receive, send)


def _error(status: int, message: str, headers=None) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status, headers=headers)


def _one_line(error: RequestValidationError) -> str:
    first = error.errors()[0]
    where = ".".join(str(p) for p in first.get("loc", ()) if p != "body") or "request"
    return f"{where}: {first.get('msg', 'invalid')}"


def _openapi_with_error_bodies(app: FastAPI):
    """FastAPI documents 422 as its own validation schema; ours answer `ErrorBody` like every error."""
    original = app.openapi

    def openapi():
        if app.openapi_schema is None:
            schema = original()
            for path in schema.get("paths", {}).values():
                for operation in path.values():
                    answer = operation.get("responses", {}).get("422")
                    if answer is not None:
                        answer["content"] = {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}}
                        answer["description"] = "bad input: the reason is in `error`"
            schema.get("components", {}).get("schemas", {}).pop("HTTPValidationError", None)
            schema.get("components", {}).get("schemas", {}).pop("ValidationError", None)
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi


def create_app(data_dir: str | Path, *, ui_port: int | None = None, local_mode: bool = False) -> FastAPI:
    """The server for `data_dir`; `ui_port` is the loopback port of the viser UI to proxy to
    (None: the UI paths answer 503); `local_mode`: loopback requests need no login while there
    is no account (app/server/auth.py)."""
    store = Store.open(data_dir)
    proxy = ViserProxy(ui_port)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        yield
        await proxy.aclose()

    app = FastAPI(
        title="doorqual",
        description="Robots upload captures; technicians label, qualify and export.",
        lifespan=lifespan,
        docs_url="/api/docs",
        redoc_url=None,
        openapi_url="/api/v1/openapi.json",
    )
    app.state.store = store
    app.state.accounts = Accounts(store)
    app.state.local_mode = local_mode
    app.state.proxy = proxy
    app.add_middleware(BodyLimit, limit=MAX_BODY_BYTES)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, error: StarletteHTTPException):
        return _error(error.status_code, str(error.detail), getattr(error, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, error: RequestValidationError):
        return _error(422, _one_line(error))

    @app.exception_handler(StoreError)
    @app.exception_handler(LabelError)
    async def bad_input(request: Request, error: Exception):
        return _error(400, str(error).splitlines()[0])

    app.include_router(routes.router)
    app.include_router(login.router)

    # Anything under /api/ that no route took is an API 404, never the UI.
    @app.api_route("/api/{rest:path}", methods=["GET", "POST", "PUT", "PATCH", "DELETE", "HEAD"],
                   include_in_schema=False)
    async def api_not_found(rest: str):
        raise HTTPException(404, f"no API route /api/{rest}; see /api/v1/openapi.json")

    @app.api_route("/{path:path}", methods=["GET", "HEAD"], include_in_schema=False)
    async def ui_http(request: Request, path: str):
        return await proxy.http(request, path)

    @app.websocket("/{path:path}")
    async def ui_websocket(websocket: WebSocket, path: str):
        await proxy.websocket(websocket, path)

    _openapi_with_error_bodies(app)
    return app
