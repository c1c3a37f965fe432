"""Benchmark: label saves and JPEG ingests per second through `Store`, against plain sqlite3.

Run: .venv/bin/python -m bench.storage [--saves 1000] [--ingests 300] [--repeat 3] [--dir DIR]

- saves: `Store.save_boxes` of 3 boxes on one capture, each from the version the last returned
  (version check, previous set to label_history, boxes replaced, one transaction each);
- ingests: `Store.add_capture` of distinct 320x240 JPEGs (SHA-256, header check, full decode,
  temp file + fsync + rename, quarter assignment, one transaction each);
- batched ingests: `Store.add_captures` by 32 (what `doorqual import` does): the files are
  fsynced in parallel threads, which the filesystem commits together, and one transaction;
- the peer, in the same run on the same disk: plain `sqlite3` (WAL, synchronous=NORMAL, as ours)
  with the same durability — hash, write file, fsync, rename, INSERT, COMMIT — but no decoding,
  no checks and no quarter split (batched: the same parallel fsyncs); for saves, DELETE + INSERT + UPDATE in one transaction.
Printed: rate of each (best of --repeat), ratio ours / peer, and the machine. Targets: >= 500
saves/s, >= 200 ingests/s.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import sqlite3
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from bench._common import jpegs, machine
from storage import Box, NewCapture, Store

BOXES = [Box(10, 20, 110, 220, 1), Box(150, 30, 200, 200, 0), Box(210, 5, 300, 230, 1)]


def ours_ingest(root: Path, images: list[bytes]) -> float:
    with Store.open(root) as store:
        env = store.create_environment("bench")
        start = time.perf_counter()
        for data in images:
            store.add_capture(env.id, data)
        return len(images) / (time.perf_counter() - start)


def ours_ingest_batched(root: Path, images: list[bytes], batch: int = 32) -> float:
    """What `doorqual import` does: `add_captures` in batches (files fsynced together)."""
    with Store.open(root) as store:
        env = store.create_environment("bench")
        start = time.perf_counter()
        for i in range(0, len(images), batch):
            store.add_captures(env.id, [NewCapture(data) for data in images[i:i + batch]])
        return len(images) / (time.perf_counter() - start)


def ours_saves(root: Path, count: int, image: bytes) -> float:
    with Store.open(root) as store:
        env = store.create_environment("saves")
        capture = store.add_capture(env.id, image)
        version = capture.version
        start = time.perf_counter()
        for i in range(count):
            version = store.save_boxes(capture.id, BOXES, author="bench", base_version=version).version
        return count / (time.perf_counter() - start)


def plain_connect(root: Path) -> sqlite3.Connection:
    root.mkdir(parents=True)
    conn = sqlite3.connect(root / "plain.db", isolation_level=None)
    conn.execute("PRAGMA journal_mode = WAL")
    conn.execute("PRAGMA synchronous = NORMAL")
    conn.execute("CREATE TABLE captures (id INTEGER PRIMARY KEY, sha256 TEXT UNIQUE, version INTEGER)")
    conn.execute("CREATE TABLE boxes (capture_id INTEGER, x1 REAL, y1 REAL, x2 REAL, y2 REAL, status INTEGER)")
    return conn


def plain_write(root: Path, data: bytes) -> str:
    sha = hashlib.sha256(data).hexdigest()
    final = root / sha[:2] / f"{sha}.jpg"
    final.parent.mkdir(exist_ok=True)
    temp = final.with_suffix(f".tmp{threading.get_ident()}")
    with open(temp, "wb") as out:
        out.write(data)
        out.flush()
        os.fsync(out.fileno())
    os.replace(temp, final)
    return sha


def plain_ingest(root: Path, images: list[bytes]) -> float:
    conn = plain_connect(root)
    start = time.perf_counter()
    for data in images:
        sha = plain_write(root, data)
        conn.execute("BEGIN")
        conn.execute("INSERT INTO captures (sha256, version) VALUES (?, 0)", [sha])
        conn.execute("COMMIT")
    rate = len(images) / (time.perf_counter() - start)
    conn.close()
    return rate


def plain_ingest_batched(root: Path, images: list[bytes], batch: int = 32) -> float:
    """The peer with the same trick: parallel fsyncs, one transaction per batch."""
    conn = plain_connect(root)
    start = time.perf_counter()
    with ThreadPoolExecutor(16) as pool:
        for i in range(0, len(images), batch):
            shas = list(pool.map(lambda data: plain_write(root, data), images[i:i + batch]))
            conn.execute("BEGIN")
            conn.executemany("INSERT INTO captures (sha256, version) VALUES (?, 0)", [[s] for s in shas])
            conn.execute("COMMIT")
    rate = len(images) / (time.perf_counter() - start)
    conn.close()
    return rate


def plain_saves(root: Path, count: int) -> float:
    conn = plain_connect(root)
    conn.execute("INSERT INTO captures (sha256, version) VALUES ('x', 0)")
    rows = [(1, b.x1, b.y1, b.x2, b.y2, int(b.status)) for b in BOXES]
    start = time.perf_counter()
    for _ in range(count):
        conn.execute("BEGIN")
        conn.execute("DELETE FROM boxes WHERE capture_id = 1")
        conn.executemany("INSERT INTO boxes VALUES (?, ?, ?, ?, ?, ?)", rows)
        conn.execute("UPDATE captures SET version = version + 1 WHERE id = 1")
        conn.execute("COMMIT")
    rate = count / (time.perf_counter() - start)
    conn.close()
    return rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--saves", type=int, default=1000)
    parser.add_argument("--ingests", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--dir", type=Path, default=None, help="where to write (default: a temp dir)")
    args = parser.parse_args()
    base = Path(tempfile.mkdtemp(prefix="doorqual-bench-", dir=args.dir))
    try:
        print(f"machine: {machine(f'data in {base}')}")
        ingests = {"ours ingest": ours_ingest, "plain ingest": plain_ingest,
                   "ours batched": ours_ingest_batched, "plain batched": plain_ingest_batched}
        best = dict.fromkeys([*ingests, "ours saves", "plain saves"], 0.0)
        for run in range(args.repeat):
            images = jpegs(args.ingests, seed=run)  # fresh bytes per run: every ingest is new
            # Alternate who goes first so a warming disk cache favours neither.
            for name, fn in list(ingests.items())[:: 1 if run % 2 == 0 else -1]:
                best[name] = max(best[name], fn(base / f"{name.replace(' ', '-')}-{run}", images))
            best["ours saves"] = max(best["ours saves"], ours_saves(base / f"ours-saves-{run}", args.saves, images[0]))
            best["plain saves"] = max(best["plain saves"], plain_saves(base / f"plain-saves-{run}", args.saves))
        print(f"label saves/s:  ours {best['ours saves']:8.0f}   plain sqlite3 {best['plain saves']:8.0f}   "
              f"ratio ours/plain {best['ours saves'] / best['plain saves']:.2f}   (target >= 500)")
        print(f"ingests/s:      ours {best['ours ingest']:8.0f}   plain sqlite3 {best['plain ingest']:8.0f}   "
              f"ratio ours/plain {best['ours ingest'] / best['plain ingest']:.2f}   (add_capture, one by one)")
        print(f"batched ingests/s: ours {best['ours batched']:5.0f}   plain sqlite3 {best['plain batched']:8.0f}   "
              f"ratio ours/plain {best['ours batched'] / best['plain batched']:.2f}   "
              "(add_captures by 32, as `doorqual import` does; 320x240 JPEG, target >= 200)")
    finally:
        shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main()
