"""`export_env`: write an environment's captures and boxes as COCO, Pascal VOC or YOLO.

Labelled captures carry their boxes ("no doors" included), unlabelled ones are exported as
images without labels, skipped ones are left out. Quarter 4 (the test quarter) goes to the
`test` split, quarters 1-3 to `train`. The export is built in a temporary folder beside `out`
and renamed into place at the end, so a failed export leaves no half-written folder.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from storage import Store
from storage.quarters import TEST_QUARTER

from labeling.coco import write_coco
from labeling.dataset import ExportItem
from labeling.errors import LabelError
from labeling.voc import write_voc
from labeling.yolo import write_yolo

WRITERS = {"coco": write_coco, "voc": write_voc, "yolo": write_yolo}


def image_folder(fmt: str, split: str) -> str:
    """Where a format keeps its images, relative to the export folder."""
    return {"coco": "images", "voc": "JPEGImages", "yolo": f"{split}/images"}[fmt]


def export_env(store: Store, env_name: str, fmt: str, out_dir: str | Path) -> dict:
    """Export the environment `env_name` to the new or empty folder `out_dir`; returns counts."""
    if fmt not in WRITERS:
        raise LabelError(f"--format must be one of {', '.join(WRITERS)}, got {fmt!r}")
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise LabelError(f"{out} exists and is not an empty folder; export into a new folder")
    env = store.environment(env_name)
    items = []
    for capture in store.captures(env.id):
        if capture.state == "skipped":
            continue
        items.append(ExportItem(
            file_name=f"{capture.id:06d}-{capture.sha256[:12]}.{capture.ext}",
            source=store.image_path(capture.id), width=capture.width, height=capture.height,
            boxes=store.boxes(capture.id) if capture.labelled else None,
            split="test" if capture.quarter == TEST_QUARTER else "train",
            metadata={"robot": capture.robot, "pose": list(capture.pose) if capture.pose else None,
                      "camera_height": capture.camera_height, "lighting": capture.lighting,
                      "captured_at": capture.captured_at},
        ))
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        for item in items:
            folder = staging / image_folder(fmt, item.split)
            folder.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(item.source, folder / item.file_name)
        WRITERS[fmt](staging, items)
        if out.exists():
            out.rmdir()  # empty, checked above
        os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    labelled = [item for item in items if item.boxes is not None]
    return {
        "environment": env.name, "format": fmt, "out": str(out), "images": len(items),
        "labelled": len(labelled), "unlabelled": len(items) - len(labelled),
        "boxes": {"closed": sum(b.status == 0 for i in labelled for b in i.boxes),
                  "open": sum(b.status == 1 for i in labelled for b in i.boxes)},
        "skipped_captures": sum(c.state == "skipped" for c in store.captures(env.id)),
    }
