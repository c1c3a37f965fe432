"""The proxy in front of a real viser server: page and websocket only with a session, and
viser's share-tunnel request never reaches viser."""
from __future__ import annotations

import asyncio
import threading

import msgspec
import pytest
import viser
import websockets

from app.server import create_app
from app.server.auth import SESSION_COOKIE
from storage.accounts import Accounts
from tests.server_support import LiveServer

SUBPROTOCOL = f"viser-v{viser.__version__}"
CAMERA = {"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [0.0, 0.0, 3.0],
          "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640,
          "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, -1.0, 0.0]}


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    ui = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    share_requests: list[int] = []
    ui.request_share_url = lambda *a, **k: share_requests.append(1)  # what viser would run
    camera_updates = threading.Event()

    @ui.on_client_connect
    def _(client):
        client.camera.on_update(lambda _: camera_updates.set())

    app = create_app(tmp_path_factory.mktemp("proxy") / "data", ui_port=ui.get_port())
    accounts = Accounts(app.state.store)
    user = accounts.add_user("ana", "correct horse")
    cookie = accounts.create_session(user)
    expired = Accounts(app.state.store, clock=lambda: 1_000_000.0).create_session(user)
    _, token = accounts.create_token("giraff-x", [app.state.store.create_environment("floor-1").name])
    live = LiveServer(app).start()
    yield {"ui": ui, "live": live, "cookie": cookie, "expired": expired, "token": token, "app": app,
           "share_requests": share_requests, "camera_updates": camera_updates}
    live.stop()
    ui.stop()
    app.state.store.close()


def test_http_reaches_viser_only_with_a_session(world):
    import httpx

    url = world["live"].url
    assert httpx.get(url + "/").status_code == 401
    assert httpx.get(url + "/", headers={"Accept": "text/html"}).headers["location"] == "/login?next=%2F"
    assert httpx.get(url + "/", cookies={SESSION_COOKIE: world["expired"]}).status_code == 401
    assert httpx.get(url + "/", headers={"Authorization": f"Bearer {world['token']}"}).status_code == 403
    page = httpx.get(url + "/", cookies={SESSION_COOKIE: world["cookie"]})
    assert page.status_code == 200 and "<title>Viser</title>" in page.text
    direct = httpx.get(f"http://127.0.0.1:{world['ui'].get_port()}/")
    assert page.content == direct.content
    assert httpx.get(url + "/no-such-file.js", cookies={SESSION_COOKIE: world["cookie"]}).status_code == 404
    head = httpx.head(url + "/", cookies={SESSION_COOKIE: world["cookie"]})
    assert head.status_code == 200 and head.content == b""
    assert httpx.post(url + "/", cookies={SESSION_COOKIE: world["cookie"]}).status_code == 405


async def _handshake(url, **kwargs):
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10, **kwargs) as ws:
        return ws.subprotocol


@pytest.mark.parametrize("cookie", [None, "expired", "bogus"])
def test_websocket_refused_without_a_live_session(world, cookie):
    value = {"expired": world["expired"], "bogus": "x" * 43}.get(cookie)
    headers = {"Cookie": f"{SESSION_COOKIE}={value}"} if value else {}
    with pytest.raises(websockets.InvalidStatus) as refused:
        asyncio.run(_handshake(world["live"].url.replace("http", "ws") + "/", additional_headers=headers))
    assert refused.value.response.status_code == 403


def test_websocket_from_another_origin_is_refused(world):
    headers = {"Cookie": f"{SESSION_COOKIE}={world['cookie']}", "Origin": "http://evil.example"}
    with pytest.raises(websockets.InvalidStatus):
        asyncio.run(_handshake(world["live"].url.replace("http", "ws") + "/", additional_headers=headers))


async def _session(url: str, cookie: str, messages: list[dict], settle_s: float = 1.0) -> int:
    """Open a viser session through `url`, send `messages`, return how many frames came back."""
    received = 0
    headers = {"Cookie": f"{SESSION_COOKIE}={cookie}"} if cookie else {}
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], additional_headers=headers,
                                  open_timeout=10, max_size=50 * 1024 * 1024) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        for message in messages:
            await ws.send(msgspec.msgpack.encode(message))
        loop = asyncio.get_running_loop()
        deadline = loop.time() + settle_s
        while loop.time() < deadline:
            try:
                await asyncio.wait_for(ws.recv(), timeout=max(0.01, deadline - loop.time()))
                received += 1
            except asyncio.TimeoutError:
                break
    return received


def test_websocket_works_with_a_session_and_share_request_is_dropped(world):
    proxy = world["app"].state.proxy
    url = world["live"].url.replace("http", "ws") + "/"
    world["camera_updates"].clear()
    frames = asyncio.run(_session(url, world["cookie"], [CAMERA, {"type": "ShareUrlRequest"}]))
    assert frames > 0  # viser's scene and GUI state came through the proxy
    assert world["camera_updates"].wait(5)  # and the client's camera message reached viser
    assert proxy.dropped == 1 and world["share_requests"] == []

    # The control: sent to viser directly, the same message does ask for a tunnel.
    direct = f"ws://127.0.0.1:{world['ui'].get_port()}/"
    asyncio.run(_session(direct, "", [{"type": "ShareUrlRequest"}], settle_s=0.5))
    for _ in range(50):
        if world["share_requests"]:
            break
        threading.Event().wait(0.05)
    assert world["share_requests"] == [1]
