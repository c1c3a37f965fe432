"""The authenticating reverse proxy in front of viser (which has no authentication of its own).

Every path outside `/api/` and the login page is forwarded to viser on 127.0.0.1: GET/HEAD
over HTTP (viser answers nothing else) and the websocket, message by message. A caller without
a session gets the login page (HTML GETs), a 401 (other requests) or a refused handshake
(websocket). The one client message that is dropped is viser's request to open a public share
tunnel: viser honours it from any client, even with the share button hidden.
"""
from __future__ import annotations

import asyncio
from urllib.parse import quote, urlsplit

import httpx
import msgspec
import websockets
from fastapi import HTTPException, Request, WebSocket
from fastapi.responses import JSONResponse, RedirectResponse, Response
from starlette.websockets import WebSocketDisconnect

from app.server.auth import caller, require_technician

# Client -> server viser messages that would expose the UI to the internet.
DROPPED_MESSAGES = frozenset({"ShareUrlRequest", "ShareUrlDisconnect"})
FORWARDED_REQUEST_HEADERS = ("accept", "accept-encoding", "accept-language", "if-none-match", "if-modified-since", "range")
HOP_BY_HOP = frozenset({"connection", "keep-alive", "transfer-encoding", "upgrade", "proxy-authenticate",
                        "proxy-authorization", "te", "trailer", "content-length"})


def message_type(raw: bytes) -> str | None:
    """The `type` of a viser websocket message (a msgpack map), or None when it has none."""
    try:
        decoded = msgspec.msgpack.decode(raw)
    except msgspec.DecodeError:
        return None
    return decoded.get("type") if isinstance(decoded, dict) else None


class ViserProxy:
    """Forwards HTTP and websocket traffic to the viser server at 127.0.0.1:`port`."""

    def __init__(self, port: int | None) -> None:
        self.port = port
        self._client: httpx.AsyncClient | None = None
        self.dropped = 0  # share-tunnel requests dropped so far (tests and logs read it)

    async def aclose(self) -> None:
        if self._client is not None:
            await self._client.aclose()

    def _require_ui(self) -> int:
        if self.port is None:
            raise HTTPException(503, "the labelling UI is not running on this server; start it with `doorqual serve`")
        return self.port

    async def http(self, request: Request, path: str) -> Response:
        try:
            require_technician(caller(request))
        except HTTPException as refusal:
            if "text/html" in request.headers.get("accept", "") and request.method == "GET":
                target = "/" + path + (f"?{request.url.query}" if request.url.query else "")
                return RedirectResponse(f"/login?next={quote(target, safe='')}", status_code=303)
            return JSONResponse({"error": refusal.detail}, status_code=refusal.status_code)
        port = self._require_ui()
        if self._client is None:
            self._client = httpx.AsyncClient(timeout=30.0)
        headers = {k: v for k, v in request.headers.items() if k.lower() in FORWARDED_REQUEST_HEADERS}
        url = f"http://127.0.0.1:{port}/{path}"
        try:
            # viser's HTTP side parses GET only; a HEAD is answered from a GET (the server drops the body).
            upstream = await self._client.get(url, params=request.url.query, headers=headers)
        except httpx.HTTPError:
            return JSONResponse({"error": "the labelling UI is not answering; restart `doorqual serve`"}, status_code=502)
        out_headers = {k: v for k, v in upstream.headers.items() if k.lower() not in HOP_BY_HOP}
        # httpx decodes gzip; hand the client the bytes as they are now.
        out_headers.pop("content-encoding", None)
        return Response(upstream.content, status_code=upstream.status_code, headers=out_headers)

    async def websocket(self, websocket: WebSocket, path: str) -> None:
        try:
            require_technician(caller(websocket))
            _check_origin(websocket)
        except HTTPException:
            await websocket.close(code=1008)  # before accept: the handshake is refused with 403
            return
        if self.port is None:
            await websocket.close(code=1011)
            return
        subprotocols = websocket.scope.get("subprotocols") or []
        url = f"ws://127.0.0.1:{self.port}/{path}"
        try:
            upstream = await websockets.connect(
                url, subprotocols=subprotocols or None, max_size=50 * 1024 * 1024, compression=None,
                open_timeout=10,
            )
        except (OSError, websockets.WebSocketException, asyncio.TimeoutError):
            await websocket.close(code=1011)
            return
        await websocket.accept(subprotocol=upstream.subprotocol)
        try:
            await _pump(websocket, upstream, self)
        finally:
            await upstream.close()


def _check_origin(websocket: WebSocket) -> None:
    """A browser on another site must not ride on the technician's cookie (CSWSH)."""
    origin = websocket.headers.get("origin")
    if origin is None:
        return
    if urlsplit(origin).netloc != websocket.headers.get("host"):
        raise HTTPException(403, "websocket from another origin")


async def _pump(client: WebSocket, upstream, proxy: ViserProxy) -> None:
    async def client_to_upstream() -> None:
        while True:
            message = await client.receive()
            if message["type"] == "websocket.disconnect":
                return
            data = message.get("bytes")
            if data is None:
                text = message.get("text")
                if text is not None:
                    await upstream.send(text)
                continue
            if message_type(data) in DROPPED_MESSAGES:
                proxy.dropped += 1
                continue
            await upstream.send(data)

    async def upstream_to_client() -> None:
        async for data in upstream:
            if isinstance(data, bytes):
                await client.send_bytes(data)
            else:
                await client.send_text(data)

    tasks = [asyncio.ensure_future(client_to_upstream()), asyncio.ensure_future(upstream_to_client())]
    try:
        done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for task in pending:
            task.cancel()
        for task in done:
            error = task.exception()
            if error is not None and not isinstance(error, (WebSocketDisconnect, websockets.ConnectionClosed)):
                raise error
    finally:
        for task in tasks:
            task.cancel()
        try:
            await client.close()
        except RuntimeError:
            pass  # already closed by the browser
