"""The robot-side client against a real uvicorn server on loopback: resume, retries, bags, CLI."""
from __future__ import annotations

import json

import pytest
from app.cli import main
from app.server import create_app
from app.upload import upload
from storage.accounts import Accounts
from tests.server_support import LiveServer, jpeg
from tests.test_bags import write_ros1


class FlakyUploads:
    """A real fault in front of the real app: every second upload POST answers 503 first."""

    def __init__(self, app) -> None:
        self.app, self.count = app, 0

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and scope["method"] == "POST" and scope["path"].endswith("/captures"):
            self.count += 1
            if self.count % 2 == 0:
                await send({"type": "http.response.start", "status": 503,
                            "headers": [(b"content-type", b"application/json")]})
                await send({"type": "http.response.body", "body": b'{"error": "busy"}'})
                return
        await self.app(scope, receive, send)


@pytest.fixture()
def world(tmp_path):
    app = create_app(tmp_path / "data")
    store = app.state.store
    store.create_environment("floor-1")
    _, token = Accounts(store).create_token("giraff-x", ["floor-1"])
    folder = tmp_path / "run"
    folder.mkdir()
    for i in range(12):
        (folder / f"img_{i:02d}.jpg").write_bytes(jpeg(100 + i))
    (folder / "img_03.json").write_text(json.dumps({"pose": [1.0, 2.0, 0.5], "lighting": "night"}))
    yield app, store, token, folder
    store.close()


def test_resumes_after_the_network_drops(world):
    app, store, token, folder = world
    env_id = store.environment("floor-1").id
    live = LiveServer(app).start()
    sent = []

    def cut_after_five(item):
        sent.append(item.name)
        if len(sent) == 5:
            live.stop()  # the link goes down mid-run

    first = upload(folder, live.url, token, "floor-1", workers=1, retries=1, backoff_s=0.01,
                   progress=False, on_sent=cut_after_five)
    assert first.uploaded == 5 and len(first.failed) == 7
    assert all(reason.startswith("network") for _, reason in first.failed)
    assert len(store.captures(env_id)) == 5

    again = LiveServer(app, port=live.port).start()
    try:
        second = upload(folder, again.url, token, "floor-1", workers=3, progress=False)
    finally:
        again.stop()
    assert (second.found, second.already, second.uploaded, second.failed) == (12, 5, 7, [])
    captures = store.captures(env_id)
    assert len(captures) == 12 and len({c.sha256 for c in captures}) == 12
    night = [c for c in captures if c.lighting == "night"]
    assert len(night) == 1 and night[0].pose == (1.0, 2.0, 0.5) and night[0].robot == "giraff-x"


def test_retries_a_server_that_is_not_up_yet_and_503s(world):
    app, store, token, folder = world
    flaky = FlakyUploads(app)
    live = LiveServer(flaky).start(delay_s=0.8)  # connection refused at first
    try:
        summary = upload(folder, live.url, token, "floor-1", workers=2, retries=6, backoff_s=0.1, progress=False)
    finally:
        live.stop()
    assert summary.uploaded == 12 and not summary.failed
    assert summary.retries >= 6 + 1  # one per 503'd upload, at least one for the refused connection
    assert len(store.captures(store.environment("floor-1").id)) == 12


def test_bag_upload_sends_one_frame_per_second_with_poses(world, tmp_path):
    app, store, token, _ = world
    bag = tmp_path / "drive.bag"
    write_ros1(bag)
    live = LiveServer(app).start()
    try:
        summary = upload(bag, live.url, token, "floor-1", fps=1.0, progress=False)
        repeat = upload(bag, live.url, token, "floor-1", fps=1.0, progress=False)
    finally:
        live.stop()
    assert summary.uploaded == 6 and repeat.already == 6 and repeat.uploaded == 0
    captures = store.captures(store.environment("floor-1").id)
    assert len(captures) == 6 and all(c.pose is not None and c.captured_at for c in captures)
    assert sorted(round(c.pose[0], 6) for c in captures) == [0.0, 0.5, 1.0, 1.5, 2.0, 2.5]


def test_cli_upload_summary_and_bad_token(world, capsys):
    app, store, token, folder = world
    live = LiveServer(app).start()
    try:
        status = main(["upload", str(folder), "--server", live.url, "--token", token, "--env", "floor-1", "--json"])
        document = json.loads(capsys.readouterr().out)
        assert status == 0 and document["uploaded"] == 12 and document["failed"] == []
        bad = main(["upload", str(folder), "--server", live.url, "--token", token + "x", "--env", "floor-1"])
        err = capsys.readouterr().err
        assert bad == 2 and "refused the token" in err and len(err.strip().splitlines()) == 1
        other = main(["upload", str(folder), "--server", live.url, "--token", token, "--env", "floor-9"])
        assert other == 2 and "may not use environment 'floor-9'" in capsys.readouterr().err
    finally:
        live.stop()
    missing = main(["upload", str(folder / "nope"), "--server", "http://127.0.0.1:9", "--token", token, "--env", "x"])
    assert missing == 2 and "neither a folder" in capsys.readouterr().err
