"""YOLO txt labels in the Roboflow / Ultralytics layout.

`data.yaml` names the classes (`names:` a list or {id: name}); each split folder
(`train/`, `valid/`, `test/`) holds `images/` and `labels/`, a label file per image with the
same stem: one row per object, `class cx cy w h` as fractions of the image size. A row with
more numbers is a polygon (segmentation export): its bounding box is used. An empty label file
is an image with no doors; an image without one is imported unlabelled.
"""
from __future__ import annotations

import math
from pathlib import Path

import yaml

from labeling.dataset import (
    DatasetRead, ExportItem, LabelledImage, RawBox, add_unlabelled, collect_images, files_under,
)
from labeling.errors import LabelError

YAML_NAMES = ("data.yaml", "data.yml")
# Text files exports put beside the labels that are not labels.
NOT_LABELS = {"classes.txt", "readme.txt", "readme.roboflow.txt", "readme.dataset.txt",
              "train.txt", "val.txt", "valid.txt", "test.txt"}
DEFAULT_NAMES = ["closed", "open"]  # our ids, when there is no data.yaml


def find_yaml(root: Path) -> Path | None:
    for name in YAML_NAMES:
        if (root / name).is_file():
            return root / name
    return None


def read_names(yaml_path: Path) -> dict[int, str]:
    """{class id: name} from `names:` — a list (ids 0, 1, ...) or a mapping (ids as written)."""
    try:
        document = yaml.safe_load(yaml_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as error:
        raise LabelError(f"{yaml_path}: not readable YAML ({str(error).splitlines()[0]})") from None
    names = document.get("names") if isinstance(document, dict) else None
    if isinstance(names, list):
        names = dict(enumerate(names))
    try:
        if isinstance(names, dict) and names:
            return {int(k): str(v) for k, v in names.items()}
    except (TypeError, ValueError):
        pass
    raise LabelError(f"{yaml_path}: needs `names:` (a list of class names, or {{id: name}})")


def label_path_for(image: Path, root: Path) -> list[Path]:
    """Where an image's label file may be: `.../labels/...` for `.../images/...`, or beside it."""
    parts = list(image.relative_to(root).parts)
    candidates = []
    for i in range(len(parts) - 1, -1, -1):
        if parts[i] == "images":
            swapped = parts[:i] + ["labels"] + parts[i + 1:]
            candidates.append((root / Path(*swapped)).with_suffix(".txt"))
            break
    candidates.append(image.with_suffix(".txt"))
    return candidates


def read_yolo(root: Path) -> DatasetRead:
    if not root.is_dir():
        raise LabelError(f"{root}: a YOLO export is a folder (with data.yaml); pass the folder")
    read = DatasetRead(root)
    yaml_path = find_yaml(root)
    classes_txt = root / "classes.txt"  # LabelImg writes the names there, one a line
    if yaml_path:
        names = read_names(yaml_path)
    elif classes_txt.is_file():
        lines = classes_txt.read_text(encoding="utf-8").splitlines()
        names = dict(enumerate(line.strip() for line in lines if line.strip()))
        read.notes["class names from classes.txt"] += 1
    else:
        names = dict(enumerate(DEFAULT_NAMES))
        read.notes["no data.yaml: class ids 0=closed, 1=open"] += 1
    files = files_under(root)
    texts = {p for p in files if p.suffix.lower() == ".txt" and p.name.lower() not in NOT_LABELS}
    used: set[Path] = set()
    unlabelled = []
    for image in collect_images(read, files):
        label = next((p for p in label_path_for(image, root) if p in texts), None)
        if label is None:
            unlabelled.append(image)
            continue
        used.add(label)
        item = LabelledImage(image, [], label_file=label)
        try:
            item.boxes = _rows(label, names, read)
        except ValueError as error:
            item.problem = str(error)
        if item.boxes == [] and item.problem is None:
            read.notes["empty label files (no doors)"] += 1
        read.items.append(item)
    add_unlabelled(read, unlabelled)
    for label in sorted(texts - used):
        if "labels" in label.relative_to(root).parts:
            read.skip(label, "label file with no image of the same name", "labels without images")
    return read


def _rows(label: Path, names: dict[int, str], read: DatasetRead) -> list[RawBox]:
    try:
        text = label.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ValueError(f"cannot be read ({error})") from None
    boxes = []
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields:
            continue
        where = f"line {number}"
        try:
            values = [float(v) for v in fields]
        except ValueError:
            raise ValueError(f"{where}: {line.strip()!r} is not numbers") from None
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"{where}: has a value that is not a finite number")
        cls, coords = values[0], values[1:]
        if not cls.is_integer() or int(cls) not in names:
            raise ValueError(f"{where}: class {fields[0]} is not an id of data.yaml `names` ({sorted(names)})")
        label_name = names[int(cls)]
        if len(coords) == 4:
            cx, cy, w, h = coords
            if w < 0 or h < 0:
                raise ValueError(f"{where}: negative {'width' if w < 0 else 'height'}")
            boxes.append(RawBox(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, label_name, where, True))
        elif len(coords) >= 6 and len(coords) % 2 == 0:
            xs, ys = coords[0::2], coords[1::2]
            boxes.append(RawBox(min(xs), min(ys), max(xs), max(ys), label_name, where, True))
            read.notes["polygons converted to boxes"] += 1
        else:
            raise ValueError(
                f"{where}: {len(values)} numbers; a row is `class cx cy w h` (5 numbers) "
                "or a polygon `class x1 y1 x2 y2 x3 y3 ...`"
            )
    return boxes


def write_yolo(out: Path, items: list[ExportItem]) -> None:
    """`data.yaml` + `train/` (quarters 1-3) and `test/` (quarter 4), each `images/` + `labels/`
    (images copied by the exporter); unlabelled captures get no label file."""
    splits = sorted({item.split for item in items}) or ["train"]
    for split in splits:
        (out / split / "labels").mkdir(parents=True, exist_ok=True)
    for item in items:
        if item.boxes is None:
            continue
        rows = []
        for box in item.boxes:
            cx, cy = (box.x1 + box.x2) / 2 / item.width, (box.y1 + box.y2) / 2 / item.height
            w, h = (box.x2 - box.x1) / item.width, (box.y2 - box.y1) / item.height
            rows.append(f"{int(box.status)} {cx:.12g} {cy:.12g} {w:.12g} {h:.12g}\n")
        (out / item.split / "labels" / f"{Path(item.file_name).stem}.txt").write_text("".join(rows))
    # Ultralytics needs a `val` split: the test quarter is the honest one to validate on.
    val = "test" if "test" in splits else splits[0]
    document = {"names": DEFAULT_NAMES, "nc": len(DEFAULT_NAMES),
                "train": f"{'train' if 'train' in splits else val}/images", "val": f"{val}/images"}
    if "test" in splits:
        document["test"] = "test/images"
    (out / "data.yaml").write_text(yaml.safe_dump(document, sort_keys=False))
