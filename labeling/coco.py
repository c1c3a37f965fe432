"""COCO JSON: read (as `doorqual simulate`, Roboflow and CVAT write it) and write.

Boxes are `bbox: [x, y, width, height]` in pixels; a `segmentation` polygon stands in for a
missing bbox. Category names closed/open are matched whatever their ids; a file without
categories uses the paper's ids (0 closed, 1 open). An image listed with no annotations is
labelled "no doors"; our own export marks unlabelled captures with `"doorqual_state":
"unlabelled"` so they come back unlabelled. Per-image `robot`, `pose` [x, y, yaw],
`camera_height`, `lighting` and `captured_at` (as `doorqual simulate` writes them) are kept.
"""
from __future__ import annotations

import json
import math
from datetime import datetime, timezone
from pathlib import Path

from labeling.dataset import (
    METADATA_KEYS, DatasetRead, ExportItem, LabelledImage, RawBox, add_unlabelled, collect_images,
    files_under,
)
from labeling.errors import LabelError

CATEGORIES = [{"id": 0, "name": "closed", "supercategory": "door"},
              {"id": 1, "name": "open", "supercategory": "door"}]
UNLABELLED = "unlabelled"


def is_coco(path: Path) -> bool:
    """A .json file with `images` and `annotations` lists."""
    if path.suffix.lower() != ".json" or not path.is_file():
        return False
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(document, dict) and isinstance(document.get("images"), list) and (
        isinstance(document.get("annotations"), list))


def read_coco(path: Path) -> DatasetRead:
    """Read one COCO JSON, or every COCO JSON under a folder (Roboflow: one per split)."""
    root = path if path.is_dir() else path.parent
    read = DatasetRead(root)
    files = files_under(root)
    documents = [path] if path.is_file() else [p for p in files if is_coco(p)]
    if not documents:
        raise LabelError(f"{path}: no COCO JSON (with `images` and `annotations`) found; "
                         "pass the annotation file or pick another --format")
    listed: set[Path] = set()
    for document in documents:
        listed |= _read_document(document, read)
    add_unlabelled(read, [image for image in collect_images(read, files) if image.resolve() not in listed])
    return read


def _read_document(json_path: Path, read: DatasetRead) -> set[Path]:
    try:
        document = json.loads(json_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise LabelError(f"{json_path}: not valid JSON ({error}); re-export it") from None
    if not (isinstance(document, dict) and isinstance(document.get("images"), list)):
        raise LabelError(f"{json_path}: not a COCO file (no `images` list); pick another --format")
    categories = {_id(c.get("id")): str(c.get("name", c.get("id"))) for c in document.get("categories") or []
                  if isinstance(c, dict) and _id(c.get("id")) is not None} or {0: "closed", 1: "open"}
    by_image: dict[object, list[dict]] = {}
    for annotation in document.get("annotations") or []:
        if isinstance(annotation, dict):
            by_image.setdefault(_id(annotation.get("image_id")), []).append(annotation)
    listed: set[Path] = set()
    image_ids = set()
    for entry in document["images"]:
        if not isinstance(entry, dict) or not isinstance(entry.get("file_name"), str):
            read.skip(json_path, f"an `images` entry without a file_name: {str(entry)[:80]}")
            continue
        image_ids.add(_id(entry.get("id")))
        image = _find_image(json_path.parent, entry["file_name"])
        if image is None:
            read.skip(json_path, f"lists {entry['file_name']} but that file is not there",
                      "listed images missing")
            continue
        listed.add(image.resolve())
        item = LabelledImage(image, [], label_file=json_path, declared_size=_size(entry),
                             metadata={k: entry[k] for k in METADATA_KEYS if entry.get(k) is not None})
        if entry.get("doorqual_state") == UNLABELLED:
            item.boxes = None
        else:
            for annotation in by_image.get(_id(entry.get("id")), []):
                try:
                    item.boxes.append(_box(annotation, categories, read))
                except ValueError as error:
                    item.problem = f"annotation {annotation.get('id', '?')} of {entry['file_name']} {error}"
                    break
        read.items.append(item)
    for image_id in set(by_image) - image_ids:
        read.skip(json_path, f"{len(by_image[image_id])} annotation(s) refer to image id {image_id!r}, "
                  "which `images` does not list", "labels without images")
    return listed


def _find_image(json_dir: Path, file_name: str) -> Path | None:
    """The file a `file_name` means: tools write it relative to the JSON, to `images/` or to the
    folder above. Absolute names and `..` are refused: a label file names files of its dataset."""
    name = Path(file_name)
    if name.is_absolute() or ".." in name.parts:
        return None
    for candidate in (json_dir / name, json_dir / "images" / name, json_dir.parent / name,
                      json_dir.parent / "images" / name, json_dir / "images" / name.name):
        if candidate.is_file():
            return candidate
    return None


def _id(value: object) -> int | str | None:
    """An id as a dictionary key: ints and strings only (a list there is a broken file)."""
    return value if isinstance(value, (int, str)) and not isinstance(value, bool) else None


def _size(entry: dict) -> tuple[int, int] | None:
    width, height = entry.get("width"), entry.get("height")
    if all(isinstance(v, (int, float)) and math.isfinite(v) for v in (width, height)):
        return int(width), int(height)
    return None


def _box(annotation: dict, categories: dict, read: DatasetRead) -> RawBox:
    where = f"annotation {annotation.get('id', '?')}"
    if _id(annotation.get("category_id")) not in categories:
        raise ValueError(f"has category_id {annotation.get('category_id')!r}, not in `categories`")
    label = categories[_id(annotation["category_id"])]
    bbox = annotation.get("bbox")
    if not bbox and annotation.get("segmentation"):
        points = [v for polygon in annotation["segmentation"] if isinstance(polygon, list) for v in polygon]
        if len(points) >= 6 and all(isinstance(v, (int, float)) for v in points):
            read.notes["polygons converted to boxes"] += 1
            xs, ys = points[0::2], points[1::2]
            return RawBox(min(xs), min(ys), max(xs), max(ys), label, where)
    if (not isinstance(bbox, list) or len(bbox) != 4
            or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in bbox)):
        raise ValueError(f"has bbox {bbox!r}; it needs four finite numbers [x, y, width, height]")
    x, y, width, height = (float(v) for v in bbox)
    if width < 0 or height < 0:
        raise ValueError(f"has a negative {'width' if width < 0 else 'height'} in bbox {bbox}")
    return RawBox(x, y, x + width, y + height, label, where)


def write_coco(out: Path, items: list[ExportItem]) -> None:
    """`out/annotations.json` and `out/images/` (the layout `doorqual simulate` writes)."""
    images, annotations = [], []
    for image_id, item in enumerate(items, start=1):
        entry = {"id": image_id, "file_name": item.file_name, "width": item.width, "height": item.height}
        entry.update({k: v for k, v in item.metadata.items() if v is not None})
        if item.boxes is None:
            entry["doorqual_state"] = UNLABELLED
        images.append(entry)
        for box in item.boxes or []:
            width, height = round(box.x2 - box.x1, 4), round(box.y2 - box.y1, 4)
            annotations.append({
                "id": len(annotations) + 1, "image_id": image_id, "category_id": int(box.status),
                "bbox": [round(box.x1, 4), round(box.y1, 4), width, height],
                "area": round(width * height, 4), "iscrowd": 0,
            })
    document = {
        "info": {"description": "doorqual export", "date_created": datetime.now(timezone.utc).isoformat()},
        "images": images, "annotations": annotations, "categories": CATEGORIES,
    }
    (out / "annotations.json").write_text(json.dumps(document, indent=1), encoding="utf-8")
