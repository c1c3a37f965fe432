"""Benchmark: concurrent robot uploads to our server against a bare uvicorn+Starlette endpoint.

Run: .venv/bin/python -m bench.upload [--uploaders 8] [--images 250] [--dir DIR]

Each of --uploaders threads sends --images distinct 320x240 JPEGs (multipart: `image` + JSON
`metadata`, one HTTP/1.1 keep-alive connection per uploader) over loopback to:
- ours: `app.server.create_app` — bearer-token check, size/type/pixel-count checks, metadata
  schema, full decode, SHA-256 idempotency check, content-addressed file (temp, fsync, rename)
  and the capture row (WAL, synchronous=FULL, quarter assignment);
- the peer: a bare Starlette endpoint on the same uvicorn that parses the same multipart body
  and writes the file (SHA-256 name, temp, fsync, rename) — nothing else.
Both servers are single uvicorn processes started by this script, measured in the same run.
Then every uploader re-sends 25 of its neighbour's images at once (racing duplicates) and the
store is checked: every image stored exactly once (rows, distinct hashes, files).
Printed: images/s, p50 and p99 latency of each, the ratios ours/peer, and the machine.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing
import os
import socket
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from bench._common import jpegs, machine

DUPLICATES_PER_UPLOADER = 25


def _listen() -> socket.socket:
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    return sock


def serve_ours(data_dir: str, ports) -> None:
    import uvicorn

    from app.server import create_app

    app = create_app(data_dir)
    sock = _listen()
    ports.put(sock.getsockname()[1])
    uvicorn.Server(uvicorn.Config(app, log_level="warning")).run(sockets=[sock])


def serve_peer(out_dir: str, ports) -> None:
    import uvicorn
    from starlette.applications import Starlette
    from starlette.concurrency import run_in_threadpool
    from starlette.responses import JSONResponse
    from starlette.routing import Route

    root = Path(out_dir)

    def write(data: bytes) -> str:
        sha = hashlib.sha256(data).hexdigest()
        final = root / sha[:2] / f"{sha}.jpg"
        final.parent.mkdir(parents=True, exist_ok=True)
        fd, temp = tempfile.mkstemp(dir=final.parent, prefix=".tmp-")
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temp, final)
        return sha

    async def upload(request):
        form = await request.form()
        data = await form["image"].read()
        sha = await run_in_threadpool(write, data)
        return JSONResponse({"sha256": sha}, status_code=201)

    app = Starlette(routes=[Route("/api/v1/environments/{env}/captures", upload, methods=["POST"])])
    sock = _listen()
    ports.put(sock.getsockname()[1])
    uvicorn.Server(uvicorn.Config(app, log_level="warning")).run(sockets=[sock])


def run_uploaders(url: str, token: str, batches: list[list[bytes]], expect: set[int]) -> tuple[float, list[float]]:
    """Send each batch from its own thread; (wall seconds, per-request latencies in seconds)."""
    import httpx

    latencies: list[float] = []
    errors: list[str] = []
    lock = threading.Lock()
    barrier = threading.Barrier(len(batches) + 1)

    def uploader(index: int, batch: list[bytes]) -> None:
        mine = []
        with httpx.Client(headers={"Authorization": f"Bearer {token}"}, timeout=120) as client:
            barrier.wait()
            for i, data in enumerate(batch):
                meta = json.dumps({"filename": f"u{index}_{i:04d}.jpg", "lighting": "day", "pose": [i, index, 0.0]})
                start = time.perf_counter()
                answer = client.post(url, files={"image": (f"u{index}_{i:04d}.jpg", data, "image/jpeg")},
                                     data={"metadata": meta})
                mine.append(time.perf_counter() - start)
                if answer.status_code not in expect:
                    with lock:
                        errors.append(f"{answer.status_code}: {answer.text[:200]}")
        with lock:
            latencies.extend(mine)

    threads = [threading.Thread(target=uploader, args=(i, b)) for i, b in enumerate(batches)]
    for thread in threads:
        thread.start()
    barrier.wait()
    start = time.perf_counter()
    for thread in threads:
        thread.join()
    wall = time.perf_counter() - start
    if errors:
        raise SystemExit(f"{len(errors)} uploads failed, first: {errors[0]}")
    return wall, latencies


def _start(target, folder: str):
    context = multiprocessing.get_context("spawn")
    ports = context.Queue()
    process = context.Process(target=target, args=(folder, ports), daemon=True)
    process.start()
    port = ports.get(timeout=60)
    _wait_listening(port)
    return process, port


def _wait_listening(port: int) -> None:
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.05)
    raise SystemExit(f"server on port {port} did not start")


def _stats(wall: float, latencies: list[float]) -> tuple[float, float, float]:
    ordered = np.sort(np.asarray(latencies))
    return len(latencies) / wall, float(np.percentile(ordered, 50)) * 1000, float(np.percentile(ordered, 99)) * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--uploaders", type=int, default=8)
    parser.add_argument("--images", type=int, default=250, help="distinct images per uploader")
    parser.add_argument("--dir", default=None, help="where the two servers write (default: a temp folder)")
    args = parser.parse_args()

    from storage import Store
    from storage.accounts import Accounts

    images = jpegs(args.uploaders * args.images, seed=0)
    batches = [images[i * args.images:(i + 1) * args.images] for i in range(args.uploaders)]
    print(f"{args.uploaders} uploaders x {args.images} distinct JPEGs, "
          f"{sum(map(len, images)) / len(images) / 1024:.1f} kB each")
    with tempfile.TemporaryDirectory(prefix="doorqual-bench-upload-", dir=args.dir) as work:
        data_dir, peer_dir = Path(work) / "data", Path(work) / "peer"
        peer_dir.mkdir()
        with Store.open(data_dir) as store:
            store.create_environment("bench")
            _, token = Accounts(store).create_token("bench-bot", ["bench"])

        ours, ours_port = _start(serve_ours, str(data_dir))
        peer, peer_port = _start(serve_peer, str(peer_dir))
        try:
            path = "/api/v1/environments/bench/captures"
            # Peer first, then ours, then the racing duplicates against ours.
            peer_wall, peer_lat = run_uploaders(f"http://127.0.0.1:{peer_port}{path}", token, batches, {201})
            our_wall, our_lat = run_uploaders(f"http://127.0.0.1:{ours_port}{path}", token, batches, {201})
            neighbours = [batches[(i + 1) % len(batches)][:DUPLICATES_PER_UPLOADER] for i in range(len(batches))]
            run_uploaders(f"http://127.0.0.1:{ours_port}{path}", token, neighbours, {200})
        finally:
            for process in (ours, peer):
                process.terminate()
                process.join(10)

        with Store.open(data_dir) as store:
            captures = store.captures(store.environment("bench").id)
            hashes = {c.sha256 for c in captures}
        files = [p for p in (data_dir / "images").rglob("*.jpg")]
        expected = {hashlib.sha256(data).hexdigest() for data in images}
        exactly_once = len(captures) == len(images) and hashes == expected and len(files) == len(images)
        peer_files = len(list(peer_dir.rglob("*.jpg")))

    our_rate, our_p50, our_p99 = _stats(our_wall, our_lat)
    peer_rate, peer_p50, peer_p99 = _stats(peer_wall, peer_lat)
    print(f"ours : {our_rate:7.1f} images/s   p50 {our_p50:6.1f} ms   p99 {our_p99:6.1f} ms   "
          f"({len(our_lat)} uploads in {our_wall:.1f} s)")
    print(f"peer : {peer_rate:7.1f} images/s   p50 {peer_p50:6.1f} ms   p99 {peer_p99:6.1f} ms   "
          f"(bare uvicorn+Starlette, writes the file only; {peer_files} files)")
    print(f"ratio ours/peer: throughput {our_rate / peer_rate:.2f}x, p99 latency {our_p99 / peer_p99:.2f}x "
          f"(the cost of our checks)")
    print(f"stored exactly once: {'yes' if exactly_once else 'NO'} ({len(captures)} rows, {len(hashes)} distinct "
          f"hashes, {len(files)} files for {len(images)} images; {sum(map(len, neighbours))} racing "
          "duplicates answered 200)")
    print(f"machine: {machine('loopback')}")
    if not exactly_once:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
