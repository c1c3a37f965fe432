"""Every route × every kind of bad credential → 401/403, and nothing stored changes.

Each request is one that would succeed (and write, where the route writes) with the right
credentials; the last test shows that, so the refusals below are the auth's doing.
"""
from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.server import create_app
from app.server.auth import SESSION_COOKIE
from storage.accounts import Accounts
from tests.server_support import jpeg, snapshot

IMAGE = jpeg(7)

# (name, method, path, request kwargs, who may call it: "robot" = a token for floor-1 or a technician)
ROUTES = [
    ("list environments", "GET", "/api/v1/environments", {}, "technician"),
    ("create environment", "POST", "/api/v1/environments", {"json": {"name": "intruder"}}, "technician"),
    ("list captures", "GET", "/api/v1/environments/floor-1/captures", {}, "robot"),
    ("upload", "POST", "/api/v1/environments/floor-1/captures",
     {"files": {"image": ("a.jpg", IMAGE, "image/jpeg")}, "data": {"metadata": '{"lighting": "day"}'}}, "robot"),
    ("check hashes", "POST", "/api/v1/environments/floor-1/captures/check", {"json": {"sha256": ["a" * 64]}}, "robot"),
    ("export", "GET", "/api/v1/environments/floor-1/export?format=coco", {}, "technician"),
    ("report", "GET", "/api/v1/environments/floor-1/report", {}, "technician"),
    ("model", "GET", "/api/v1/environments/floor-1/model", {}, "robot"),
    ("UI page", "GET", "/", {}, "technician"),
    ("UI asset", "GET", "/assets/index.js", {}, "technician"),
]
CREDENTIALS = ["none", "wrong token", "revoked token", "token of another environment", "expired session",
               "unknown session", "malformed header"]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    app = create_app(tmp_path_factory.mktemp("auth") / "data")
    store = app.state.store
    store.create_environment("floor-1")
    store.create_environment("floor-2")
    accounts = Accounts(store)
    user = accounts.add_user("ana", "correct horse")
    _, good = accounts.create_token("giraff-x", ["floor-1"])
    revoked_id, revoked = accounts.create_token("giraff-x", ["floor-1"])
    accounts.revoke_token(revoked_id)
    _, other = accounts.create_token("giraff-y", ["floor-2"])
    expired = Accounts(store, clock=lambda: 1_000_000.0).create_session(user)  # expired in 1970
    live = accounts.create_session(user)
    wrong = good[:-4] + ("AAAA" if not good.endswith("AAAA") else "BBBB")
    with TestClient(app) as client:
        yield {
            "client": client, "store": store, "good": good, "live": live,
            "headers": {
                "none": ({}, {}),
                "wrong token": ({"Authorization": f"Bearer {wrong}"}, {}),
                "revoked token": ({"Authorization": f"Bearer {revoked}"}, {}),
                "token of another environment": ({"Authorization": f"Bearer {other}"}, {}),
                "expired session": ({}, {SESSION_COOKIE: expired}),
                "unknown session": ({}, {SESSION_COOKIE: "x" * 43}),
                "malformed header": ({"Authorization": "Basic YW5hOmNvcnJlY3Q="}, {}),
            },
        }
    store.close()


@pytest.mark.parametrize("credential", CREDENTIALS)
@pytest.mark.parametrize("route", ROUTES, ids=[r[0] for r in ROUTES])
def test_refused_and_nothing_changed(world, route, credential):
    name, method, path, kwargs, _ = route
    client, store = world["client"], world["store"]
    headers, cookies = world["headers"][credential]
    client.cookies.clear()
    for key, value in cookies.items():
        client.cookies.set(key, value)
    before = snapshot(store)
    answer = client.request(method, path, headers=headers, follow_redirects=False, **kwargs)
    expected = {403} if credential == "token of another environment" else {401}
    assert answer.status_code in expected, (name, credential, answer.status_code, answer.text)
    assert answer.json()["error"]
    assert snapshot(store) == before
    client.cookies.clear()


@pytest.mark.parametrize("route", [r for r in ROUTES if r[4] == "technician"], ids=lambda r: r[0])
def test_robot_token_cannot_do_technician_work(world, route):
    name, method, path, kwargs, _ = route
    client, store = world["client"], world["store"]
    before = snapshot(store)
    answer = client.request(method, path, headers={"Authorization": f"Bearer {world['good']}"}, **kwargs)
    assert answer.status_code == 403, (name, answer.text)
    assert snapshot(store) == before


def test_browser_without_session_is_sent_to_login(world):
    answer = world["client"].get("/labels?capture=3", headers={"Accept": "text/html"}, follow_redirects=False)
    assert answer.status_code == 303 and answer.headers["location"] == "/login?next=%2Flabels%3Fcapture%3D3"


def test_right_credentials_get_through(world):
    """The control: the same requests with a valid token or session are not refused."""
    client, store = world["client"], world["store"]
    for name, method, path, kwargs, who in ROUTES:
        client.cookies.clear()
        if who == "robot":
            answer = client.request(method, path, headers={"Authorization": f"Bearer {world['good']}"}, **kwargs)
        else:
            client.cookies.set(SESSION_COOKIE, world["live"])
            answer = client.request(method, path, **kwargs)
        # 404 (no model yet), 503 (no UI behind this app, or a part not installed) are not auth refusals.
        assert answer.status_code not in (401, 403), (name, answer.status_code, answer.text)
    client.cookies.clear()
    assert store.environment("intruder").name == "intruder"
    assert len(store.captures(store.environment("floor-1").id)) == 1
