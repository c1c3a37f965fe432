"""Real photo sets from the DoorDetect data set, with door statuses labelled by this project.

DoorDetect (Arduengo et al. 2019: Open Images V4 photos, CC BY 2.0, annotations CC BY 4.0; and
MCIndoor20000) is a flat YOLO folder — `images/NAME.jpg`, `labels/NAME.txt`, `classes.txt` —
with boxes of room doors, handles, cabinet doors and refrigerator doors, but no open/closed
status, and it boxes an open door by its leaf. `STATUS_FILE` holds the statuses this project
labelled for its room doors and `DOORWAY_FILE` the doorways of its open doors (how: see
docs/real-photos.md): an open door's box is its doorway, frame included, united with its leaf
(or the leaves of a double door, one box), as the simulator boxes it, so a detector trained on
renders and photos learns one rule. `write_real_sets` turns the folder into COCO folders:

    OUT/val/    room-door photos of the validation split whose every door has a status:
                categories closed and open
    OUT/val-a/, OUT/val-b/  its two halves (`half_of`), for two-fold estimates: a pass trained
                with one half is scored on the other
    OUT/train/  the other room-door photos (doors with a status as closed / open, the rest as
                `door`, a door of unknown status) and every photo with no room door (cabinets,
                refrigerators and handles only: hard negatives)
    OUT/backgrounds/  the photos with no room door, as plain files: door-free textures and
                backgrounds for `doorqual simulate --randomise --photos`

The split is a fixed rule on the file name (`split_of`, `half_of`), so it never depends on the
order or number of files; the photos of one MCIndoor series stay on one side.
"""
from __future__ import annotations

import csv
import hashlib
import json
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from labeling.errors import LabelError

STATUS_FILE = Path(__file__).with_name("real") / "doordetect-status.csv"
STATUS_COLUMNS = ("image", "door", "status", "first", "second")
STATUS_VALUES = ("closed", "open", "unsure", "not_door")
DOORWAY_FILE = Path(__file__).with_name("real") / "doordetect-doorways.csv"
# x1..y2: the doorway's frame in percent of the image's width and height, empty where the frame
# cannot be seen (the leaf's box stays); same_as: the door whose row holds a shared doorway.
DOORWAY_COLUMNS = ("image", "door", "x1", "y1", "x2", "y2", "same_as")
ROOM_DOOR = "door"           # DoorDetect's class name for a room door
UNKNOWN_NAME = "door"        # our COCO category for a door with no status
CATEGORIES = [{"id": 0, "name": "closed", "supercategory": "door"},
              {"id": 1, "name": "open", "supercategory": "door"},
              {"id": 2, "name": UNKNOWN_NAME, "supercategory": "door"}]
CATEGORY_ID = {"closed": 0, "open": 1, "unknown": 2}
OPEN_IMAGES_NAME = re.compile(r"[0-9a-f]{16}")
VALIDATION_SERIES = ("DOR_S3_",)   # MCIndoor series held out whole
HALVES = ("val-a", "val-b")


@dataclass(frozen=True)
class RealImage:
    """One photo: its room-door boxes (x1, y1, x2, y2 px) in label-file order."""

    name: str
    path: Path
    width: int
    height: int
    doors: tuple[tuple[float, float, float, float], ...]


def _name_hash(name: str) -> int:
    """The SHA-256 of an image name as a number: what the split and its halves are drawn by."""
    return int(hashlib.sha256(name.encode()).hexdigest(), 16)


def split_of(name: str) -> str:
    """"val" or "train" for an image name (its stem): half of the Open Images photos by the
    SHA-256 of the name, MCIndoor series S3 whole to validation, everything else to training."""
    if name.startswith(VALIDATION_SERIES):
        return "val"
    if not OPEN_IMAGES_NAME.fullmatch(name):
        return "train"
    return "val" if _name_hash(name) % 2 == 0 else "train"


def half_of(name: str) -> str:
    """"val-a" or "val-b" for the name of a validation photo: the Open Images photos by the
    SHA-256 of the name (0 mod 4 to val-a, 2 mod 4 to val-b: `split_of` sends the even ones to
    validation), the MCIndoor series whole to val-b."""
    if name.startswith(VALIDATION_SERIES):
        return HALVES[1]
    return HALVES[0] if _name_hash(name) % 4 == 0 else HALVES[1]


def read_doordetect(folder: "str | Path") -> list[RealImage]:
    """Every image of a DoorDetect folder with its room-door boxes (sorted by name)."""
    folder = Path(folder)
    classes_file, images_dir, labels_dir = folder / "classes.txt", folder / "images", folder / "labels"
    if not (classes_file.is_file() and images_dir.is_dir() and labels_dir.is_dir()):
        raise LabelError(f"{folder} is not a DoorDetect folder: it needs classes.txt, images/ and labels/")
    names = [line.strip() for line in classes_file.read_text().splitlines() if line.strip()]
    if ROOM_DOOR not in names:
        raise LabelError(f"{classes_file} has no class {ROOM_DOOR!r}; it lists {names}")
    door_id = names.index(ROOM_DOOR)
    images = []
    for path in sorted(images_dir.glob("*.jpg")):
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise LabelError(f"{path} does not decode as an image; restore it from the data set")
        height, width = image.shape[:2]
        label = labels_dir / f"{path.stem}.txt"
        rows = [line.split() for line in label.read_text().splitlines() if line.strip()] if label.is_file() else []
        doors = []
        for k, row in enumerate(rows):
            try:
                cls, cx, cy, w, h = int(row[0]), *map(float, row[1:5])
            except (ValueError, IndexError):
                raise LabelError(f"{label} row {k + 1} is {' '.join(row)!r}; rows are `class cx cy w h`") from None
            if cls == door_id:
                x1, y1 = max(0.0, (cx - w / 2) * width), max(0.0, (cy - h / 2) * height)
                x2, y2 = min(float(width), (cx + w / 2) * width), min(float(height), (cy + h / 2) * height)
                doors.append((round(x1, 2), round(y1, 2), round(x2, 2), round(y2, 2)))
        images.append(RealImage(path.stem, path, width, height, tuple(doors)))
    return images


def csv_rows(path: Path, columns: tuple[str, ...]):
    """(line number, row dict) of a label CSV whose header must be `columns`."""
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        if tuple(reader.fieldnames or ()) != columns:
            raise LabelError(f"{path}: columns must be {','.join(columns)}, got {reader.fieldnames}")
        yield from enumerate(reader, start=2)


def read_statuses(path: "str | Path" = STATUS_FILE) -> dict[tuple[str, int], str]:
    """{(image, door index): status} from a status CSV (`STATUS_COLUMNS`)."""
    path = Path(path)
    statuses = {}
    for line, row in csv_rows(path, STATUS_COLUMNS):
        if row["status"] not in STATUS_VALUES:
            raise LabelError(f"{path} line {line}: status {row['status']!r} is not one of {STATUS_VALUES}")
        statuses[(row["image"], int(row["door"]))] = row["status"]
    return statuses


@dataclass(frozen=True)
class Doorway:
    """One open door's row in a doorway file: its frame (fractions of the image, x1 y1 x2 y2) or
    the door it shares a doorway with; neither: the frame is not visible."""

    frame: "tuple[float, float, float, float] | None" = None
    same_as: "int | None" = None


def read_doorways(path: "str | Path" = DOORWAY_FILE) -> dict[tuple[str, int], Doorway]:
    """{(image, door index): Doorway} from a doorway CSV (`DOORWAY_COLUMNS`)."""
    path = Path(path)
    doorways = {}
    for line, row in csv_rows(path, DOORWAY_COLUMNS):
        corners = [row[c].strip() for c in ("x1", "y1", "x2", "y2")]
        try:
            frame = tuple(float(c) / 100 for c in corners) if all(corners) else None
            same_as = int(row["same_as"]) if row["same_as"].strip() else None
            door = int(row["door"])
        except ValueError:
            raise LabelError(f"{path} line {line}: door, x1..y2 and same_as must be numbers") from None
        if any(corners) and frame is None:
            raise LabelError(f"{path} line {line}: give all four of x1, y1, x2, y2 or none")
        if frame and not (0 <= frame[0] < frame[2] <= 1 and 0 <= frame[1] < frame[3] <= 1):
            raise LabelError(f"{path} line {line}: the frame must satisfy 0 <= x1 < x2 <= 100 "
                             f"and 0 <= y1 < y2 <= 100 (percent of the image)")
        if frame and same_as is not None:
            raise LabelError(f"{path} line {line}: a row has a frame or a same_as, not both")
        doorways[(row["image"], door)] = Doorway(frame, same_as)
    return doorways


def open_door_boxes(image: RealImage, labels: list, doorways: dict[tuple[str, int], Doorway]) -> list:
    """The image's [(box, label)] with each open door boxed by its doorway (module docstring):
    a door whose row names a frame gets the union of that frame, its leaf and the leaves that
    share it; a door that shares another's doorway is dropped into it; others keep their box."""
    rows = [doorways.get((image.name, k)) for k in range(len(image.doors))]
    shared: dict[int, list[int]] = {}   # door with the frame -> the doors that share its doorway
    for k, doorway in enumerate(rows):
        if doorway and labels[k] != "open":
            raise LabelError(f"{image.name} door {k} has a doorway row but its status is {labels[k]!r}; "
                             f"doorways are for open doors")
        if doorway and doorway.same_as is not None:
            host = doorway.same_as
            if not (0 <= host < len(rows) and rows[host] and rows[host].frame):
                raise LabelError(f"{image.name} door {k}: same_as {host} is not an open door with a frame")
            shared.setdefault(host, []).append(k)
    out = []
    for k, (leaf, label) in enumerate(zip(image.doors, labels)):
        doorway = rows[k]
        if doorway and doorway.same_as is not None:
            continue
        if doorway and doorway.frame:
            fx1, fy1, fx2, fy2 = doorway.frame
            parts = [leaf, (fx1 * image.width, fy1 * image.height, fx2 * image.width, fy2 * image.height)]
            parts += [image.doors[j] for j in shared.get(k, [])]
            leaf = tuple(round(f(p[i] for p in parts), 2) for i, f in ((0, min), (1, min), (2, max), (3, max)))
        out.append((leaf, label))
    return out


def write_coco(folder: Path, entries: list[tuple[RealImage, list[tuple[tuple[float, ...], str]]]],
               description: str) -> dict:
    """Write `folder/annotations.json` and copy the images to `folder/images/`.
    entries: (image, [(box, "closed" | "open" | "unknown")]) -> counts."""
    (folder / "images").mkdir(parents=True, exist_ok=True)
    images, annotations = [], []
    for image_id, (image, doors) in enumerate(entries):
        shutil.copyfile(image.path, folder / "images" / image.path.name)
        images.append({"id": image_id, "file_name": f"images/{image.path.name}", "width": image.width,
                       "height": image.height, "source": "DoorDetect"})
        for (x1, y1, x2, y2), status in doors:
            annotations.append({"id": len(annotations), "image_id": image_id, "category_id": CATEGORY_ID[status],
                                "bbox": [x1, y1, round(x2 - x1, 2), round(y2 - y1, 2)],
                                "area": round((x2 - x1) * (y2 - y1), 1), "iscrowd": 0})
    document = {"info": {"description": description, "real": True}, "images": images,
                "annotations": annotations, "categories": CATEGORIES}
    tmp = folder / "annotations.json.tmp"
    tmp.write_text(json.dumps(document))
    tmp.replace(folder / "annotations.json")
    counts = {"images": len(images), "doors": len(annotations)}
    for status, cid in CATEGORY_ID.items():
        counts[status] = sum(a["category_id"] == cid for a in annotations)
    return counts


def write_real_sets(source: "str | Path", out: "str | Path", status_file: "str | Path" = STATUS_FILE,
                    doorway_file: "str | Path | None" = DOORWAY_FILE) -> dict:
    """DoorDetect folder -> OUT/val (and its halves) and OUT/train COCO folders (module
    docstring); -> counts.
    doorway_file None: open doors keep DoorDetect's leaf boxes."""
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise LabelError(f"--out {out} is not empty; give a new folder")
    statuses = read_statuses(status_file)
    doorways = read_doorways(doorway_file) if doorway_file else {}
    val, train, left_out = [], [], 0
    (out / "backgrounds").mkdir(parents=True, exist_ok=True)
    for image in read_doordetect(source):
        if not image.doors:
            shutil.copyfile(image.path, out / "backgrounds" / image.path.name)
        labels = [statuses.get((image.name, k)) for k in range(len(image.doors))]
        doors = [(box, label) for box, label in open_door_boxes(image, labels, doorways) if label != "not_door"]
        if split_of(image.name) == "val" and image.doors:
            if all(label in ("closed", "open") for _, label in doors) and doors:
                val.append((image, doors))
            else:
                left_out += 1   # a door nobody could read: out of both sets
            continue
        train.append((image, [(box, label if label in ("closed", "open") else "unknown") for box, label in doors]))
    halves = {half: [] for half in HALVES}
    for entry in val:
        halves[half_of(entry[0].name)].append(entry)
    counts = {"val": write_coco(out / "val", val, "DoorDetect validation split, statuses labelled by doorqual")}
    for half, entries in halves.items():
        counts[half] = write_coco(out / half, entries, f"DoorDetect validation split, half {half[-1]}, "
                                                       "statuses labelled by doorqual")
    return {**counts,
            "train": write_coco(out / "train", train, "DoorDetect training split"),
            "val_images_left_out": left_out,
            "backgrounds": sum(1 for _ in (out / "backgrounds").iterdir())}


def status_sheet(folder: "str | Path", out: "str | Path", *, count: int = 48, columns: int = 8,
                 tile: int = 160, seed: int = 0) -> Path:
    """A PNG of `count` door crops drawn at random from a COCO folder, each framed in its
    status's colour (closed red, open green, unknown grey): what the labels look like."""
    folder = Path(folder)
    document = json.loads((folder / "annotations.json").read_text())
    files = {img["id"]: folder / img["file_name"] for img in document["images"]}
    annotations = document["annotations"]
    if not annotations:
        raise LabelError(f"{folder} has no door to show on a sheet")
    picked = np.random.default_rng(seed).choice(len(annotations), min(count, len(annotations)), replace=False)
    colours = {0: (40, 40, 220), 1: (40, 180, 40), 2: (150, 150, 150)}   # BGR
    rows = -(-len(picked) // columns)
    sheet = np.full((rows * tile, columns * tile, 3), 255, np.uint8)
    for n, k in enumerate(sorted(picked)):
        ann = annotations[k]
        image = cv2.imread(str(files[ann["image_id"]]))
        x, y, w, h = ann["bbox"]
        margin = 0.3 * max(w, h)
        x0, y0 = int(max(0, x - margin)), int(max(0, y - 0.15 * h))
        x1, y1 = int(min(image.shape[1], x + w + margin)), int(min(image.shape[0], y + 1.15 * h))
        crop = image[y0:y1, x0:x1]
        scale = (tile - 8) / max(crop.shape[:2])
        crop = cv2.resize(crop, (max(1, int(crop.shape[1] * scale)), max(1, int(crop.shape[0] * scale))))
        colour = colours[ann["category_id"]]
        cv2.rectangle(crop, (int((x - x0) * scale), int((y - y0) * scale)),
                      (int((x + w - x0) * scale) - 1, int((y + h - y0) * scale) - 1), colour, 2)
        r, c = divmod(n, columns)
        sheet[r * tile + 4:r * tile + 4 + crop.shape[0], c * tile + 4:c * tile + 4 + crop.shape[1]] = crop
    out = Path(out)
    cv2.imwrite(str(out), sheet)
    return out
