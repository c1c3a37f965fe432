"""Helpers shared by the server, auth and upload tests: real images and a snapshot of the store."""
from __future__ import annotations

import io
import json
import socket
import threading
import time

import numpy as np
import uvicorn
from PIL import Image

# Tables whose contents a refused request must leave as they were.
DATA_TABLES = ("environments", "captures", "boxes", "label_history", "models", "evaluations", "jobs",
               "users", "token_environments")


def jpeg(seed: int, size=(64, 48)) -> bytes:
    """A small real JPEG, different for every seed."""
    rng = np.random.default_rng(seed)
    pixels = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, "JPEG", quality=90)
    return buffer.getvalue()


def png(seed: int, size=(40, 30)) -> bytes:
    rng = np.random.default_rng(seed)
    pixels = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(pixels).save(buffer, "PNG")
    return buffer.getvalue()


def snapshot(store) -> dict:
    """Every row of the data tables and every file under the data directory."""
    rows = {table: store.db.execute(f"SELECT * FROM {table} ORDER BY rowid").fetchall() for table in DATA_TABLES}
    files = sorted(
        (str(p.relative_to(store.data_dir)), p.stat().st_size)
        for p in store.data_dir.rglob("*")
        if p.is_file() and not p.name.startswith("doorqual.db")
    )
    tokens = store.db.execute("SELECT id, robot, salt, hash, revoked FROM tokens ORDER BY id").fetchall()
    return {"rows": rows, "files": files, "tokens": tokens}


def upload(client, env: str, data: bytes, *, token: str | None = None, metadata=None, filename="img.jpg",
           content_type="image/jpeg"):
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    files = {"image": (filename, data, content_type)}
    form = {}
    if metadata is not None:
        form["metadata"] = metadata if isinstance(metadata, str) else json.dumps(metadata)
    return client.post(f"/api/v1/environments/{env}/captures", headers=headers, files=files, data=form)


class LiveServer:
    """uvicorn in a thread on a fixed loopback port, stoppable and restartable (a lost network)."""

    def __init__(self, app, port: int = 0, **config) -> None:
        self.app = app
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.port = self.sock.getsockname()[1]
        scheme = "https" if config.get("ssl_certfile") else "http"
        self.url = f"{scheme}://127.0.0.1:{self.port}"
        self.server = uvicorn.Server(uvicorn.Config(app, log_level="error", lifespan="off", **config))
        self.thread: threading.Thread | None = None

    def start(self, delay_s: float = 0.0) -> LiveServer:
        def run():
            time.sleep(delay_s)
            self.server.run(sockets=[self.sock])

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()
        if delay_s == 0:
            deadline = time.monotonic() + 10
            while not self.server.started and time.monotonic() < deadline:
                time.sleep(0.01)
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(10)
        self.sock.close()
