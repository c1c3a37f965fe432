"""Benchmark: `doorqual import` of a Roboflow-sized YOLO export, against copying its files.

Run: .venv/bin/python -m bench.importer [--images 3700] [--dir DIR]

The export is written here the way Roboflow writes them: `data.yaml`, `train/ valid/ test/`
with `images/` and `labels/`, 320x240 JPEGs, and the same image bytes in two splits for one
image in eight (equal boxes), one in forty with different boxes (conflicts). Timed, on the same
disk in the same run:
- ours: `labeling.importer.import_path` into a fresh store (hash, class mapping, duplicate
  merge, header and full decode, fsync'd files, SQLite rows, quarters, labels);
- the peer: `shutil.copytree` of the export followed by an fsync of every file (what a user
  does to keep an export: the floor for anything that stores the images durably).
Printed: images/s of each, ratio ours / peer, the duplicates and conflicts found, the machine.
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import yaml

from bench._common import jpegs, machine
from labeling.importer import import_path
from storage import Store

SPLITS = ("train", "valid", "test")


def write_export(root: Path, count: int) -> int:
    """A YOLO export of `count` image files; returns how many distinct images it holds."""
    (root).mkdir(parents=True)
    (root / "data.yaml").write_text(yaml.safe_dump({"names": ["closed", "open", "semi"], "nc": 3}))
    distinct = jpegs(count, seed=7)
    files = 0
    for k, data in enumerate(distinct):
        if files >= count:
            break
        split = SPLITS[k % 10 % 3]
        rows = f"{k % 3} 0.5 0.5 0.2 0.6\n"
        copies = [(split, rows)]
        if k % 8 == 0:
            copies.append((SPLITS[(SPLITS.index(split) + 1) % 3], rows))
        if k % 40 == 0:
            copies.append((SPLITS[(SPLITS.index(split) + 2) % 3], f"{(k + 1) % 3} 0.4 0.5 0.2 0.6\n"))
        for where, text in copies:
            (root / where / "images").mkdir(parents=True, exist_ok=True)
            (root / where / "labels").mkdir(parents=True, exist_ok=True)
            (root / where / "images" / f"img{k:05d}.jpg").write_bytes(data)
            (root / where / "labels" / f"img{k:05d}.txt").write_text(text)
            files += 1
    return files


def copy_durably(source: Path, target: Path) -> None:
    shutil.copytree(source, target)
    for path in target.rglob("*"):
        if path.is_file():
            with open(path, "rb+") as handle:
                os.fsync(handle.fileno())


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--images", type=int, default=3700, help="image files in the export (3700)")
    parser.add_argument("--dir", default=None, help="where to write (default: a temporary folder)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        root = Path(tmp)
        files = write_export(root / "export", args.images)
        started = time.perf_counter()
        copy_durably(root / "export", root / "copy")
        peer_s = time.perf_counter() - started
        store = Store.open(root / "data")
        store.create_environment("real")
        started = time.perf_counter()
        summary = import_path(store, root / "export", "real", classes="closed=closed,open=open,semi=closed")
        ours_s = time.perf_counter() - started
        store.close()
    ours, peer = files / ours_s, files / peer_s
    print(f"import of a YOLO export, {files} image files ({summary.added} distinct images stored, "
          f"{summary.duplicates} duplicates merged, {len(summary.conflicts)} conflicts kept first):")
    print(f"  ours (doorqual import):      {ours:7.1f} images/s ({ours_s:.1f} s)")
    print(f"  peer (copy + fsync):         {peer:7.1f} images/s ({peer_s:.1f} s)")
    print(f"  ratio ours / peer:           {ours / peer:.2f}")
    print(f"machine: {machine(f'export and store in {args.dir or tempfile.gettempdir()}')}")


if __name__ == "__main__":
    main()
