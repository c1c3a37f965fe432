"""The HTTP API on a real store: uploads (good, repeated and bad), hash checks, listings, logins."""
from __future__ import annotations

import struct
import zlib

import pytest
from fastapi.testclient import TestClient

from app.server import create_app
from storage.accounts import Accounts
from tests.server_support import jpeg, png, snapshot, upload


@pytest.fixture()
def server(tmp_path):
    app = create_app(tmp_path / "data")
    store = app.state.store
    store.create_environment("floor-1")
    store.create_environment("floor-2")
    accounts = Accounts(store)
    accounts.add_user("ana", "correct horse")
    _, token = accounts.create_token("giraff-x", ["floor-1"])
    with TestClient(app) as client:
        yield client, store, token
    store.close()


def _png_header(width: int, height: int) -> bytes:
    """A PNG that is only a signature and an IHDR claiming width x height (a decompression bomb)."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    idat = zlib.compress(b"\x00" * 1000)
    chunk2 = struct.pack(">I", len(idat)) + b"IDAT" + idat + struct.pack(">I", zlib.crc32(b"IDAT" + idat))
    return b"\x89PNG\r\n\x1a\n" + chunk + chunk2


def test_upload_is_stored_once_and_idempotent(server):
    client, store, token = server
    data = jpeg(1)
    meta = {"robot": "giraff-x", "captured_at": "2026-12-12T08:00:00+00:00", "pose": [1.5, -2, 0.25],
            "camera_height": 0.7, "lighting": "night", "filename": "frame_0001.jpg"}
    first = upload(client, "floor-1", data, token=token, metadata=meta)
    assert first.status_code == 201, first.text
    body = first.json()
    assert body["width"] == 64 and body["height"] == 48 and body["robot"] == "giraff-x"
    assert body["pose"] == [1.5, -2.0, 0.25] and body["lighting"] == "night" and body["quarter"] in (1, 2, 3, 4)
    again = upload(client, "floor-1", data, token=token, metadata=meta)
    assert again.status_code == 200 and again.json()["id"] == body["id"]
    assert len(store.captures(store.environment("floor-1").id)) == 1
    assert len(list((store.data_dir / "images").rglob("*.jpg"))) == 1
    assert upload(client, "floor-1", png(2), token=token, filename="b.png", content_type="image/png").status_code == 201

    check = client.post("/api/v1/environments/floor-1/captures/check", headers={"Authorization": f"Bearer {token}"},
                        json={"sha256": [body["sha256"], "0" * 64]})
    assert check.json() == {"present": [body["sha256"]], "missing": ["0" * 64]}
    listing = client.get("/api/v1/environments/floor-1/captures", headers={"Authorization": f"Bearer {token}"})
    assert listing.json()["count"] == 2 and {c["state"] for c in listing.json()["captures"]} == {"unlabelled"}
    page = client.get("/api/v1/environments/floor-1/captures?offset=1&limit=1",
                      headers={"Authorization": f"Bearer {token}"}).json()
    assert page["count"] == 2 and [c["id"] for c in page["captures"]] == [listing.json()["captures"][1]["id"]]
    client.post("/api/v1/login", json={"name": "ana", "password": "correct horse"})
    envs = client.get("/api/v1/environments").json()
    assert [(e["name"], e["captures"]) for e in envs] == [("floor-1", 2), ("floor-2", 0)]


TRUNCATED = jpeg(3)[:-400]
BAD_UPLOADS = {
    "truncated JPEG": (dict(data=TRUNCATED), 422, "truncated"),
    "PNG header claiming 50000x50000": (
        dict(data=_png_header(50000, 50000), filename="bomb.png", content_type="image/png"), 422, "megapixel"),
    "text sent as image/jpeg": (dict(data=b"hello, this is not an image\n" * 10), 415, "not a JPEG or PNG"),
    "0 bytes": (dict(data=b""), 422, "empty"),
    "21 MB": (dict(data=b"\xff\xd8\xff" + b"\0" * (21 * 1024 * 1024)), 413, "over 20 MB"),
    "pose of the wrong type": (dict(data=jpeg(4), metadata={"pose": "here"}), 422, "pose"),
    "camera height as a string": (dict(data=jpeg(4), metadata={"camera_height": "0.7"}), 422, "camera_height"),
    "unknown metadata field": (dict(data=jpeg(4), metadata={"speed": 3}), 422, "speed"),
    "metadata not JSON": (dict(data=jpeg(4), metadata="{pose: 1"), 422, "not valid JSON"),
    "lighting not in the list": (dict(data=jpeg(4), metadata={"lighting": "dusk"}), 422, "lighting"),
    "NaN in the pose": (dict(data=jpeg(4), metadata='{"pose": [NaN, 0, 0]}'), 422, "pose"),
    "unknown environment": (dict(data=jpeg(4), env="nowhere"), 403, "may not use"),
    "path separator in the file name": (dict(data=jpeg(4), filename="../../etc/passwd"), 422, "not allowed"),
    "backslash in the file name": (dict(data=jpeg(4), filename="dir\\img.jpg"), 422, "not allowed"),
    "'..' in the metadata file name": (dict(data=jpeg(4), metadata={"filename": ".."}), 422, "not allowed"),
    "robot not the token's": (dict(data=jpeg(4), metadata={"robot": "other-bot"}), 403, "giraff-x"),
}


@pytest.mark.parametrize("case", list(BAD_UPLOADS), ids=list(BAD_UPLOADS))
def test_bad_upload_is_refused_and_nothing_stored(server, case):
    client, store, token = server
    upload(client, "floor-1", jpeg(99), token=token)  # something already there that must stay
    before = snapshot(store)
    kwargs, status, reason = BAD_UPLOADS[case]
    kwargs = dict(kwargs)
    env = kwargs.pop("env", "floor-1")
    answer = upload(client, env, token=token, **kwargs)
    assert answer.status_code == status, answer.text
    assert reason in answer.json()["error"]
    assert "\n" not in answer.json()["error"]
    assert snapshot(store) == before


def test_unknown_environment_for_a_technician_is_404(server):
    client, store, _ = server
    assert client.post("/api/v1/login", json={"name": "ana", "password": "correct horse"}).status_code == 200
    before = snapshot(store)
    answer = upload(client, "nowhere", jpeg(5))
    assert answer.status_code == 404 and "env create" in answer.json()["error"]
    assert snapshot(store) == before


def test_technician_login_creates_environment_and_logout_ends_session(server):
    client, store, _ = server
    assert client.post("/api/v1/login", json={"name": "ana", "password": "nope"}).status_code == 401
    answer = client.post("/api/v1/login", json={"name": "ana", "password": "correct horse"})
    assert answer.status_code == 200
    cookie = answer.headers["set-cookie"]
    assert "HttpOnly" in cookie and "SameSite=lax" in cookie and "Secure" not in cookie  # plain HTTP here
    created = client.post("/api/v1/environments", json={"name": "floor-3"})
    assert created.status_code == 201 and created.json()["captures"] == 0
    duplicate = client.post("/api/v1/environments", json={"name": "floor-3"})
    assert duplicate.status_code == 409 and "exists already" in duplicate.json()["error"]
    assert client.get("/api/v1/environments/floor-3/model").status_code == 404
    assert client.post("/api/v1/logout").status_code == 204
    assert client.get("/api/v1/environments").status_code == 401


def test_session_cookie_is_secure_behind_tls(tmp_path):
    app = create_app(tmp_path / "data")
    Accounts(app.state.store).add_user("ana", "correct horse")
    with TestClient(app, base_url="https://doorqual.example") as client:
        answer = client.post("/api/v1/login", json={"name": "ana", "password": "correct horse"})
        assert "Secure" in answer.headers["set-cookie"]


def test_login_page_rate_limit_and_redirects(server):
    client, _, _ = server
    page = client.get("/login?next=//evil.example/x")
    assert page.status_code == 200 and 'value="/"' in page.text  # no open redirect
    for _ in range(5):
        client.post("/login", data={"name": "ana", "password": "guess", "next": "/"}, follow_redirects=False)
    limited = client.post("/login", data={"name": "ana", "password": "correct horse"}, follow_redirects=False)
    assert limited.status_code == 429 and "Retry-After" in limited.headers


def test_local_mode_needs_no_login_only_on_loopback_without_accounts(tmp_path):
    app = create_app(tmp_path / "data", local_mode=True)
    app.state.store.create_environment("lab")
    with TestClient(app, client=("127.0.0.1", 50000)) as local:
        assert local.get("/api/v1/environments").status_code == 200
        assert upload(local, "lab", jpeg(6)).status_code == 201
        assert local.get("/api/v1/health").json()["login_required"] is False
    with TestClient(app, client=("192.0.2.7", 50000)) as remote:
        assert remote.get("/api/v1/environments").status_code == 401
    Accounts(app.state.store).add_user("ana", "correct horse")
    with TestClient(app, client=("127.0.0.1", 50000)) as local:
        assert local.get("/api/v1/environments").status_code == 401


@pytest.mark.parametrize("header", [{"X-Real-IP": "203.0.113.9"}, {"X-Forwarded-For": "203.0.113.9"},
                                    {"X-Forwarded-Proto": "https"}, {"Forwarded": "for=203.0.113.9"},
                                    {"Via": "1.1 proxy"}])
def test_local_mode_refuses_requests_a_proxy_forwarded(tmp_path, header):
    """A same-host reverse proxy makes every request come from loopback: those that say they
    were forwarded must log in, even in local mode."""
    app = create_app(tmp_path / "data", local_mode=True)
    with TestClient(app, client=("127.0.0.1", 50000)) as local:
        answer = local.get("/api/v1/environments", headers=header)
        assert answer.status_code == 401 and "through a proxy" in answer.json()["error"]
        assert local.get("/", headers={**header, "Accept": "application/json"}).status_code == 401
        assert local.get("/api/v1/environments").status_code == 200


def test_without_local_mode_loopback_must_log_in_too(tmp_path):
    app = create_app(tmp_path / "data")
    with TestClient(app, client=("127.0.0.1", 50000)) as local:
        assert local.get("/api/v1/environments").status_code == 401
        assert local.get("/api/v1/health").json()["login_required"] is True


def test_unknown_api_path_and_openapi_document(server):
    client, _, _ = server
    assert client.get("/api/v1/nothing-here").status_code == 404
    document = client.get("/api/v1/openapi.json").json()
    upload_op = document["paths"]["/api/v1/environments/{env}/captures"]["post"]
    assert "multipart/form-data" in upload_op["requestBody"]["content"]
    assert {"200", "201", "401", "403", "413", "415", "422"} <= set(upload_op["responses"])


def test_report_model_download_and_export(server):
    import io
    import json
    import zipfile

    from labeling import Box, DoorStatus
    from storage.results import Results

    client, store, token = server
    env = store.environment("floor-1")
    capture = store.captures(env.id) or [store.add_capture(env.id, jpeg(11))]
    store.save_boxes(capture[0].id, [Box(5, 5, 30, 40, DoorStatus.OPEN)], author="ana", base_version=0)
    results = Results(store)
    (store.data_dir / "models").mkdir(exist_ok=True)
    (store.data_dir / "models" / "gd.pt").write_bytes(b"general weights")
    (store.data_dir / "models" / "qd25.pt").write_bytes(b"qualified weights")
    gd = results.add_model("general", store.data_dir / "models" / "gd.pt")
    qd = results.add_model("qualified", store.data_dir / "models" / "qd25.pt", environment_id=env.id, fraction=25)
    for model, ap in ((gd, {"closed": 0.5, "open": 0.4}), (qd, {"closed": 0.75, "open": 0.5})):
        for mode in ("paper", "standard"):  # the worker stores both modes of each evaluation
            results.add_evaluation(model.id, env.id, "quarter4", {
                "mode": mode, "ap": ap, "tp": 8, "fp": 1, "bfd": 2, "gt": 10, "tp_pct": 80.0, "fp_pct": 10.0,
                "bfd_pct": 20.0, "iou": 0.5, "rho_c": 0.75, "images": 1})

    assert client.get("/api/v1/environments/floor-1/report").status_code == 401
    client.post("/api/v1/login", json={"name": "ana", "password": "correct horse"})
    document = client.get("/api/v1/environments/floor-1/report").json()
    assert [row["name"] for row in document["rows"]] == ["GD", "QD25"] and document["mode"] == "paper"
    assert document["rows"][1]["ap"] == {"closed": 0.75, "open": 0.5}
    assert document["rows"][1]["increment"]["closed"] == pytest.approx(0.5)  # relative to GD's 0.5
    assert client.get("/api/v1/environments/floor-1/report?mode=standard").json()["mode"] == "standard"
    assert client.get("/api/v1/environments/floor-1/report?mode=best").status_code == 422

    model = client.get("/api/v1/environments/floor-1/model", headers={"Authorization": f"Bearer {token}"})
    assert model.status_code == 200 and model.content == b"qualified weights"
    assert model.headers["x-model-row"] == "QD25"

    exported = client.get("/api/v1/environments/floor-1/export?format=coco")
    assert exported.status_code == 200 and exported.headers["content-type"] == "application/zip"
    archive = zipfile.ZipFile(io.BytesIO(exported.content))
    coco = json.loads(archive.read(next(n for n in archive.namelist() if n.endswith(".json"))))
    assert len(coco["annotations"]) == 1 and coco["annotations"][0]["bbox"] == [5.0, 5.0, 25.0, 35.0]
    assert client.get("/api/v1/environments/floor-1/export?format=tiff").status_code == 422


def test_body_over_the_limit_without_content_length_is_cut_off(server):
    client, store, token = server
    before = snapshot(store)
    boundary = "b0undary"
    head = (f"--{boundary}\r\nContent-Disposition: form-data; name=\"image\"; filename=\"big.jpg\"\r\n"
            "Content-Type: image/jpeg\r\n\r\n").encode() + b"\xff\xd8\xff"

    def chunks():  # a generator body is sent chunked, with no Content-Length to check up front
        yield head
        for _ in range(22):
            yield b"\0" * (1024 * 1024)
        yield f"\r\n--{boundary}--\r\n".encode()

    answer = client.post("/api/v1/environments/floor-1/captures", content=chunks(),
                         headers={"Authorization": f"Bearer {token}",
                                  "Content-Type": f"multipart/form-data; boundary={boundary}"})
    assert answer.status_code == 413 and "over 20 MB" in answer.json()["error"]
    assert snapshot(store) == before
