"""What a label-format reader hands the importer, and what an exporter hands a writer.

Readers only parse: they return every image they found with the raw boxes of its label file
(class names as written, pixel or normalised coordinates), and the files they could not pair or
parse, each with a reason. The importer maps classes, checks boxes against the decoded image and
stores what is sound; writers get finished `ExportItem`s.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from storage.records import Box

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
# Other image types people drop into dataset folders: refused with a reason, not ignored.
FOREIGN_IMAGE_SUFFIXES = (".bmp", ".gif", ".tif", ".tiff", ".webp", ".heic")
# Where exports keep their images (an unlabelled image elsewhere, like a map.png, is not data).
IMAGE_FOLDERS = ("images", "JPEGImages")
# What a label file may say about a capture besides its boxes (COCO image fields).
METADATA_KEYS = ("robot", "pose", "camera_height", "lighting", "captured_at")


@dataclass(frozen=True)
class RawBox:
    """A box as a label file states it; `normalized` ones are fractions of the image size."""

    x1: float
    y1: float
    x2: float
    y2: float
    label: str  # the class name as written (mapped to a DoorStatus by the importer)
    where: str  # e.g. "line 3", "annotation 17", "object 2": for messages
    normalized: bool = False


@dataclass
class LabelledImage:
    """An image found by a reader, with its labels: `boxes` None means it has no label file
    (import it unlabelled), [] means labelled with no doors."""

    image: Path
    boxes: list[RawBox] | None
    label_file: Path | None = None
    declared_size: tuple[int, int] | None = None  # (width, height) the label file claims
    problem: str | None = None  # the label file is unusable for this image: refuse the image
    # What the label file says about the capture: robot, pose (x, y, yaw), camera_height,
    # lighting, captured_at (COCO files from `doorqual simulate` and our export carry them).
    metadata: dict = field(default_factory=dict)


@dataclass
class DatasetRead:
    """Everything a reader found under one path."""

    root: Path
    items: list[LabelledImage] = field(default_factory=list)
    skipped: list[tuple[Path, str]] = field(default_factory=list)  # (file, why)
    notes: Counter = field(default_factory=Counter)  # messy cases handled: name -> count

    def skip(self, path: Path, reason: str, note: str | None = None) -> None:
        self.skipped.append((path, reason))
        if note:
            self.notes[note] += 1


@dataclass(frozen=True)
class ExportItem:
    """One capture for a writer: `boxes` None = unlabelled; `split` "train" or "test"."""

    file_name: str
    source: Path
    width: int
    height: int
    boxes: list[Box] | None
    split: str = "train"
    metadata: dict = field(default_factory=dict)  # robot, pose, camera_height, lighting, captured_at


def is_hidden(path: Path, root: Path) -> bool:
    """Dot files and folders (.DS_Store, macOS `._x.jpg` forks, .git) are never data."""
    return any(part.startswith(".") for part in path.relative_to(root).parts)


def files_under(root: Path) -> list[Path]:
    """Every visible regular file under `root` (or `root` itself when it is a file), sorted."""
    if root.is_file():
        return [root]
    return sorted(p for p in root.rglob("*") if p.is_file() and not is_hidden(p, root))


def collect_images(read: DatasetRead, files: list[Path]) -> list[Path]:
    """The JPEG/PNG files among `files`; other image types are recorded as skipped."""
    for path in files:
        if path.suffix.lower() in FOREIGN_IMAGE_SUFFIXES:
            read.skip(path, f"{path.suffix} images are not supported; convert to JPEG or PNG")
    return [p for p in files if p.suffix.lower() in IMAGE_SUFFIXES]


def add_unlabelled(read: DatasetRead, images: list[Path]) -> None:
    """Images no label file names: stored unlabelled when they sit among the dataset's images
    (beside labelled ones, or in `images/` / `JPEGImages/`); others (a map, a preview) are left
    out and counted in the notes."""
    folders = {item.image.parent for item in read.items}
    for image in images:
        if image.parent in folders or image.parent.name in IMAGE_FOLDERS:
            read.items.append(LabelledImage(image, None))
            read.notes["images without labels"] += 1
        else:
            read.notes["images outside the dataset's image folders (left out)"] += 1


def number(value: float) -> str:
    """A coordinate as text: integers without a fraction, else up to 4 decimals (what import keeps)."""
    value = round(float(value), 4)
    return str(int(value)) if value.is_integer() else repr(value)
