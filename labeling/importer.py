"""`import_path`: bring a folder of images, a COCO / Pascal VOC / YOLO export or a ROS bag into
an environment, reporting every messy case instead of failing on it.

Two passes. The first reads all label files and checks the class mapping, so an unmapped class
stops the import before anything is stored. The second adds the images in the environment's
quarter order (the same quarters whatever order the files are listed in), in batches: each
image's boxes are checked against its size (from the header) before anything is written, and
the store decodes every image fully before writing it, so a refused file leaves nothing behind
while the rest of the import goes on.

The same image bytes may come more than once (Roboflow puts copies in several splits). Copies
whose boxes agree, or that have no label file, are one capture ("duplicates merged"). Copies
whose boxes differ are a conflict, resolved by `on_conflict` before anything is stored:
`first` keeps the labels of the first copy in split order (train, valid, val, test, then the
rest by path), `skip` leaves the image out, `error` stops the import with nothing stored. Every
conflict is listed by file in the summary.
"""
from __future__ import annotations

import hashlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from storage import Box, DoorStatus, NewCapture, StaleVersion, Store, StoreError
from storage.images import probe
from storage.records import LIGHTING, box_problem

from labeling.classes import check_mapped, parse_classes, status_of
from labeling.coco import is_coco, read_coco
from labeling.dataset import IMAGE_SUFFIXES, DatasetRead, LabelledImage, collect_images, files_under
from labeling.errors import LabelError
from labeling.quarters import ingest_order
from labeling.validation import clamp_to_image
from labeling.voc import is_voc_layout, read_voc
from labeling.yolo import find_yaml, read_yolo

FORMATS = ("auto", "images", "coco", "voc", "yolo")
ON_CONFLICT = ("first", "skip", "error")
SPLIT_ORDER = ("train", "valid", "val", "test")  # whose labels `first` keeps
AUTHOR = "import"
BATCH = 32  # images added per store transaction (their files fsynced together)
DECIMALS = 4  # coordinates are kept to 1/10000 px: exports round-trip exactly


@dataclass
class ImportSummary:
    """What an import did; `to_dict()` is the `--json` document."""

    environment: str
    format: str
    path: str
    added: int = 0  # new captures
    existing: int = 0  # images the environment already had
    labelled: int = 0  # captures that got boxes (or "no doors") from this import
    unlabelled: int = 0  # images without labels, stored for the technician to label
    boxes: Counter = field(default_factory=lambda: Counter(closed=0, open=0))  # boxes stored
    ignored_boxes: int = 0  # boxes of classes mapped to `ignore`
    skipped: list[dict] = field(default_factory=list)  # {"file", "reason"}
    notes: Counter = field(default_factory=Counter)  # messy cases handled: name -> count
    quarters: dict = field(default_factory=dict)  # the environment's captures per quarter
    duplicates: int = 0  # copies of an image merged into its first copy (same bytes, same boxes)
    conflicts: list[dict] = field(default_factory=list)  # {"files", "kept", "resolution"}

    def to_dict(self) -> dict:
        return {
            "environment": self.environment, "format": self.format, "path": self.path,
            "images": self.added + self.existing, "added": self.added, "existing": self.existing,
            "labelled": self.labelled, "unlabelled": self.unlabelled,
            "boxes": {"closed": self.boxes["closed"], "open": self.boxes["open"]},
            "ignored_boxes": self.ignored_boxes, "skipped": self.skipped,
            "notes": dict(self.notes), "quarters": self.quarters,
            "duplicates": self.duplicates, "conflicts": self.conflicts,
        }

    def text(self) -> str:
        boxes = f"boxes: {self.boxes['closed']} closed, {self.boxes['open']} open"
        if self.ignored_boxes:
            boxes += f", {self.ignored_boxes} ignored"
        lines = [
            f"imported {self.path} ({self.format}) into {self.environment}: "
            f"{self.added} new image(s), {self.existing} already there; "
            f"{self.labelled} labelled, {self.unlabelled} unlabelled",
            boxes,
            "quarters: " + ", ".join(f"Q{q} {n}" for q, n in self.quarters.items()),
        ]
        lines += [f"note: {name}: {n}" for name, n in sorted(self.notes.items())]
        if self.duplicates:
            lines.append(f"duplicates merged: {self.duplicates} (the same image and boxes more than once)")
        if self.conflicts:
            lines.append(f"conflicts: {len(self.conflicts)} image(s) with different boxes in different copies:")
            lines += [f"  {', '.join(c['files'])}: {c['resolution']}" for c in self.conflicts]
        if self.skipped:
            lines.append(f"skipped {len(self.skipped)}:")
            lines += [f"  {s['file']}: {s['reason']}" for s in self.skipped]
        return "\n".join(lines)


def detect_format(path: Path) -> str:
    """auto: data.yaml -> yolo; a COCO .json -> coco; VOC folders or .xml files -> voc; labels/ or
    a .txt beside each image -> yolo; else a folder of images."""
    if path.is_file():
        if path.suffix.lower() == ".json":
            return "coco"
        return "images"
    if find_yaml(path):
        return "yolo"
    files = files_under(path)
    if any(is_coco(p) for p in files if p.suffix.lower() == ".json"):
        return "coco"
    if is_voc_layout(path) or any(p.suffix.lower() == ".xml" for p in files):
        return "voc"
    if any("labels" in p.relative_to(path).parts and p.suffix == ".txt" for p in files):
        return "yolo"
    images = {p.with_suffix("") for p in files if p.suffix.lower() in IMAGE_SUFFIXES}
    if any(p.suffix == ".txt" and p.with_suffix("") in images for p in files):
        return "yolo"  # LabelImg's YOLO mode: a .txt beside each image
    return "images"


def read_dataset(path: Path, fmt: str) -> DatasetRead:
    if fmt == "coco":
        return read_coco(path)
    if fmt == "voc":
        return read_voc(path)
    if fmt == "yolo":
        return read_yolo(path)
    read = DatasetRead(path if path.is_dir() else path.parent)
    read.items = [LabelledImage(image, None) for image in collect_images(read, files_under(path))]
    if not read.items and not read.skipped:
        raise LabelError(f"{path}: no JPEG or PNG images here (nor in its subfolders); check the path")
    return read


def import_path(
    store: Store,
    path: str | Path,
    env_name: str,
    *,
    fmt: str = "auto",
    classes: str | dict | None = None,
    topic: str | None = None,
    fps: float = 1.0,
    pose_topic: str | None = None,
    robot: str | None = None,
    on_conflict: str = "first",
) -> ImportSummary:
    """Import `path` into the environment `env_name` (which must exist); see the module doc."""
    if on_conflict not in ON_CONFLICT:
        raise LabelError(f"--on-conflict must be one of {', '.join(ON_CONFLICT)}, got {on_conflict!r}")
    path = Path(path)
    if not path.exists():
        raise LabelError(f"{path}: no such file or folder; check the path")
    if fmt not in FORMATS:
        raise LabelError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    env = store.environment(env_name)
    mapping = parse_classes(classes)
    bag = _bag_reader(path) if fmt == "auto" else None
    if bag is not None:
        return _import_bag(store, env, path, bag, topic=topic, fps=fps, pose_topic=pose_topic, robot=robot)
    fmt = detect_format(path) if fmt == "auto" else fmt
    read = read_dataset(path, fmt)
    check_mapped(Counter(b.label for item in read.items if item.boxes and not item.problem
                         for b in item.boxes), mapping)

    summary = ImportSummary(env.name, fmt, str(path), notes=read.notes)
    for file, reason in read.skipped:
        summary.skipped.append({"file": _rel(file, read.root), "reason": reason})
    hashed = []
    for item in read.items:
        try:
            hashed.append((item, hashlib.sha256(item.image.read_bytes()).hexdigest()))
        except OSError as error:
            summary.skipped.append({"file": _rel(item.image, read.root), "reason": f"cannot be read ({error.strerror})"})
    hashed = _one_copy_each(hashed, mapping, on_conflict, summary, read.root)
    order = [hashed[i][0] for i in ingest_order(env.seed, [sha for _, sha in hashed])]
    known = {c.id for c in store.captures(env.id)}  # grows as the batches add captures
    for start in range(0, len(order), BATCH):
        _import_batch(store, env.id, order[start:start + BATCH], mapping, summary, read.root, robot, known)
    summary.quarters = {q: c.total for q, c in store.quarter_counts(env.id).items()}
    return summary


def _split_rank(item: LabelledImage, root: Path) -> tuple[int, str]:
    parts = [part.lower() for part in _rel(item.image, root).split("/")]
    ranks = [SPLIT_ORDER.index(part) for part in parts[:-1] if part in SPLIT_ORDER]
    return (ranks[0] if ranks else len(SPLIT_ORDER), _rel(item.image, root))


def _label_key(item: LabelledImage, mapping: dict, root: Path):
    """What a copy says about its image, comparable between copies: None (no label file) or its
    boxes, sorted. Raises LabelError / StoreError / OSError for a copy that cannot be imported."""
    if item.problem:
        raise LabelError(f"{item.problem}; the image was not imported, fix the label file and import again")
    if item.boxes is None:
        return None
    info = probe(item.image.read_bytes(), decode=False)
    scratch = ImportSummary("", "", "")   # counts are made once, when the kept copy is stored
    return tuple(sorted((b.x1, b.y1, b.x2, b.y2, int(b.status))
                        for b in _boxes(item, info.width, info.height, mapping, scratch, root)))


def _one_copy_each(hashed: list[tuple[LabelledImage, str]], mapping: dict, on_conflict: str,
                   summary: ImportSummary, root: Path) -> list[tuple[LabelledImage, str]]:
    """One item per image bytes: copies merged, conflicts resolved (module docstring)."""
    groups: dict[str, list[LabelledImage]] = {}
    for item, sha in hashed:
        groups.setdefault(sha, []).append(item)
    kept = []
    for sha, copies in groups.items():
        if len(copies) == 1:
            kept.append((copies[0], sha))
            continue
        copies.sort(key=lambda item: _split_rank(item, root))
        readable = []
        for item in copies:
            try:
                readable.append((item, _label_key(item, mapping, root)))
            except (StoreError, LabelError, OSError) as error:
                blame = item.label_file if isinstance(error, LabelError) and item.label_file else item.image
                summary.skipped.append({"file": _rel(blame, root), "reason": str(error)})
        labelled = [(item, key) for item, key in readable if key is not None]
        if len({key for _, key in labelled}) > 1:
            files = [_rel(item.label_file or item.image, root) for item, _ in labelled]
            first = labelled[0][0]
            resolution = {"first": f"kept the boxes of {files[0]}", "skip": "image left out",
                          "error": "import stopped"}[on_conflict]
            summary.conflicts.append({"files": files, "kept": files[0] if on_conflict == "first" else None,
                                      "resolution": resolution})
            if on_conflict == "first":
                kept.append((first, sha))
            summary.duplicates += len(readable) - len(labelled)
            continue
        if readable:
            chosen = labelled[0][0] if labelled else readable[0][0]
            kept.append((chosen, sha))
            summary.duplicates += len(readable) - 1
    if on_conflict == "error" and summary.conflicts:
        first = summary.conflicts[0]["files"]
        raise LabelError(f"{len(summary.conflicts)} image(s) come more than once with different boxes "
                         f"(first: {' vs '.join(first)}); nothing was imported: choose "
                         "--on-conflict first (keep the first copy's boxes) or skip (leave such images out)")
    return kept


def _import_batch(store: Store, env_id: int, items: list[LabelledImage], mapping: dict,
                  summary: ImportSummary, root: Path, robot: str | None, known: set[int]) -> None:
    """Check each image and its labels completely, then store the sound ones (the rest: nothing)."""
    ready = []
    for item in items:
        try:
            data = item.image.read_bytes()
            info = probe(data, decode=False)  # the size, for the boxes; add_captures decodes
            if item.problem:
                raise LabelError(f"{item.problem}; the image was not imported, fix the label file and import again")
            boxes = None if item.boxes is None else _boxes(item, info.width, info.height, mapping, summary, root)
            ready.append((item, data, boxes))
        except (StoreError, LabelError, OSError) as error:
            # A label problem is the label file's; an unreadable image is the image's.
            blame = item.label_file if isinstance(error, LabelError) and item.label_file else item.image
            summary.skipped.append({"file": _rel(blame, root), "reason": str(error)})
    results = store.add_captures(env_id, [_new_capture(data, item.metadata, robot) for item, data, _ in ready])
    for (item, _, boxes), capture in zip(ready, results):
        if isinstance(capture, StoreError):
            summary.skipped.append({"file": _rel(item.image, root), "reason": str(capture)})
            continue
        if capture.id in known:
            summary.existing += 1
        else:
            summary.added += 1
            known.add(capture.id)
        _store_labels(store, capture, item, boxes, summary, root)


def _new_capture(data: bytes, metadata: dict, robot: str | None) -> NewCapture:
    """The capture with what its label file says about it (`--robot` wins)."""
    pose = metadata.get("pose")
    return NewCapture(
        data, robot=robot or _text(metadata.get("robot")),
        pose=tuple(pose) if isinstance(pose, (list, tuple)) else pose,
        camera_height=metadata.get("camera_height"),
        lighting=metadata.get("lighting") if metadata.get("lighting") in LIGHTING else "unknown",
        captured_at=_text(metadata.get("captured_at")),
    )


def _text(value) -> str | None:
    return None if value is None else str(value)


def _store_labels(store: Store, capture, item: LabelledImage, boxes: list[Box] | None,
                  summary: ImportSummary, root: Path) -> None:
    """Label an unlabelled capture; never overwrite what a technician saved."""
    if boxes is None:
        summary.unlabelled += capture.state == "unlabelled"
        return
    if capture.state != "unlabelled":
        if store.boxes(capture.id) != boxes:
            summary.skipped.append({"file": _rel(item.label_file or item.image, root),
                                    "reason": f"capture {capture.id} is already {capture.state} in the "
                                    "store with other boxes; kept the stored labels"})
        return
    try:
        capture = store.save_boxes(capture.id, boxes, author=AUTHOR, base_version=capture.version)
    except StaleVersion:   # a technician labelled it while the import ran: theirs stays
        summary.skipped.append({"file": _rel(item.label_file or item.image, root),
                                "reason": f"capture {capture.id} was labelled in the store while importing; "
                                          "kept the stored labels"})
        return
    summary.labelled += 1
    for box in boxes:
        summary.boxes[box.status.name.lower()] += 1


def _boxes(item: LabelledImage, width: int, height: int, mapping: dict,
           summary: ImportSummary, root: Path) -> list[Box]:
    """The item's boxes in pixels, mapped, clamped by at most half a pixel, and checked."""
    label_file = _rel(item.label_file or item.image, root)
    if item.declared_size and item.declared_size != (width, height):
        raise LabelError(
            f"{label_file}: says {item.image.name} is {item.declared_size[0]}x{item.declared_size[1]} "
            f"but the image is {width}x{height}; the labels belong to another version of the image"
        )
    boxes = []
    for raw in item.boxes:
        status = status_of(raw.label, mapping)
        if status is None:
            summary.ignored_boxes += 1
            continue
        sx, sy = (width, height) if raw.normalized else (1, 1)
        coords = (round(raw.x1 * sx, DECIMALS), round(raw.y1 * sy, DECIMALS),
                  round(raw.x2 * sx, DECIMALS), round(raw.y2 * sy, DECIMALS))
        box, clamped = clamp_to_image(Box(*coords, DoorStatus(status), "imported"), width, height)
        if clamped:
            summary.notes["boxes clamped into the image (< 0.5 px)"] += 1
        problem = box_problem(box, width, height)
        if problem:
            raise LabelError(f"{label_file}: {raw.where} ({raw.label}) of {item.image.name} {problem}; "
                             "the image was not imported, fix the label file and import again")
        boxes.append(box)
    return boxes


def _bag_reader(path: Path):
    """labeling.bags.read_bag when `path` is a ROS bag, else None."""
    from labeling import bags

    return bags.read_bag if bags.is_bag(path) else None


def _import_bag(store, env, path, read_bag, *, topic, fps, pose_topic, robot) -> ImportSummary:
    summary = ImportSummary(env.name, "bag", str(path))
    frames = list(read_bag(path, topic or "", fps=fps, pose_topic=pose_topic))
    order = ingest_order(env.seed, [hashlib.sha256(f.image_bytes).hexdigest() for f in frames])
    known = {c.id for c in store.captures(env.id)}  # grows as the batches add captures
    for start in range(0, len(order), BATCH):
        batch = [frames[i] for i in order[start:start + BATCH]]
        results = store.add_captures(env.id, [
            NewCapture(f.image_bytes, robot=robot, pose=f.pose, captured_at=f.captured_at) for f in batch])
        for frame, capture in zip(batch, results):
            if isinstance(capture, StoreError):
                summary.skipped.append({"file": f"{path} @ {frame.captured_at}", "reason": str(capture)})
                continue
            summary.existing += capture.id in known
            summary.added += capture.id not in known
            summary.unlabelled += capture.id not in known and capture.state == "unlabelled"
            known.add(capture.id)
    summary.notes["frames without a pose"] = sum(f.pose is None for f in frames)
    summary.quarters = {q: c.total for q, c in store.quarter_counts(env.id).items()}
    return summary


def _rel(path: Path, root: Path) -> str:
    try:
        return str(path.relative_to(root)) if path != root else path.name
    except ValueError:
        return str(path)
