"""Pascal VOC XML: `Annotations/*.xml` + `JPEGImages/` (or XML files beside the images).

Each XML names its image (`filename`), its size and `object`s with a `name` and a `bndbox`
(xmin, ymin, xmax, ymax in pixels). Coordinates are taken as written, so an export imports
back unchanged. An image without an XML is imported unlabelled; an XML without `object`s is
"no doors".
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

from labeling.dataset import (
    DatasetRead, ExportItem, LabelledImage, RawBox, add_unlabelled, collect_images, files_under,
    number,
)
from labeling.errors import LabelError


def read_voc(root: Path) -> DatasetRead:
    read = DatasetRead(root if root.is_dir() else root.parent)
    files = files_under(root)
    xmls = [p for p in files if p.suffix.lower() == ".xml"]
    if not xmls and not is_voc_layout(root):
        raise LabelError(f"{root}: no Pascal VOC .xml files found; pick another --format")
    images = collect_images(read, files)
    by_name: dict[str, list[Path]] = {}
    for image in images:
        by_name.setdefault(image.name, []).append(image)
        by_name.setdefault(image.stem, []).append(image)
    paired: set[Path] = set()
    for xml_path in xmls:
        try:
            tree = ET.parse(xml_path).getroot()
        except (ET.ParseError, OSError) as error:
            read.skip(xml_path, f"not readable XML ({error}); re-export it", "unreadable label files")
            continue
        if tree.tag != "annotation":
            continue  # some other XML that happens to live here
        image = _find_image(xml_path, tree.findtext("filename") or "", by_name)
        if image is None:
            read.skip(xml_path, f"its image {tree.findtext('filename')!r} is not there",
                      "labels without images")
            continue
        paired.add(image)
        item = LabelledImage(image, [], label_file=xml_path, declared_size=_size(tree))
        for index, element in enumerate(tree.iter("object"), start=1):
            try:
                item.boxes.append(_box(element, index))
            except ValueError as error:
                item.problem = f"object {index} {error}"
                break
        read.items.append(item)
    add_unlabelled(read, [image for image in images if image not in paired])
    return read


def is_voc_layout(root: Path) -> bool:
    """The VOC folders (an export whose images are all unlabelled has no XML at all)."""
    return root.is_dir() and ((root / "Annotations").is_dir() or (root / "JPEGImages").is_dir())


def _find_image(xml_path: Path, filename: str, by_name: dict[str, list[Path]]) -> Path | None:
    name = Path(filename)
    if filename and not name.is_absolute() and ".." not in name.parts:  # files of this dataset only
        for candidate in (xml_path.parent.parent / "JPEGImages" / name, xml_path.parent / name):
            if candidate.is_file():
                return candidate
    # Tools disagree on folders: fall back to a unique file of that name, or the XML's stem.
    for key in (Path(filename).name, xml_path.stem):
        if key and len(by_name.get(key, [])) == 1:
            return by_name[key][0]
    return None


def _size(tree: ET.Element) -> tuple[int, int] | None:
    try:
        return int(float(tree.findtext("size/width"))), int(float(tree.findtext("size/height")))
    except (TypeError, ValueError, OverflowError):  # absent, not a number, infinite
        return None


def _box(element: ET.Element, index: int) -> RawBox:
    name = (element.findtext("name") or "").strip()
    if not name:
        raise ValueError("has no <name>")
    try:
        x1, y1, x2, y2 = (float(element.findtext(f"bndbox/{tag}"))
                          for tag in ("xmin", "ymin", "xmax", "ymax"))
    except (TypeError, ValueError):
        raise ValueError(f"({name}) needs a <bndbox> with numeric xmin, ymin, xmax, ymax") from None
    if not all(math.isfinite(v) for v in (x1, y1, x2, y2)):
        raise ValueError(f"({name}) has a coordinate that is not a finite number")
    if x2 < x1 or y2 < y1:
        side = "width" if x2 < x1 else "height"
        raise ValueError(f"({name}) has a negative {side}: xmin {x1:g} ymin {y1:g} xmax {x2:g} ymax {y2:g}")
    return RawBox(x1, y1, x2, y2, name, f"object {index}")


def write_voc(out: Path, items: list[ExportItem]) -> None:
    """`Annotations/`, `JPEGImages/` (copied by the exporter), `ImageSets/Main/{train,test}.txt`."""
    (out / "Annotations").mkdir(parents=True, exist_ok=True)
    (out / "ImageSets" / "Main").mkdir(parents=True, exist_ok=True)
    splits: dict[str, list[str]] = {}
    for item in items:
        stem = Path(item.file_name).stem
        splits.setdefault(item.split, []).append(stem)
        if item.boxes is None:
            continue  # unlabelled: an image without an XML
        root = ET.Element("annotation")
        ET.SubElement(root, "folder").text = "JPEGImages"
        ET.SubElement(root, "filename").text = item.file_name
        size = ET.SubElement(root, "size")
        for tag, value in (("width", item.width), ("height", item.height), ("depth", 3)):
            ET.SubElement(size, tag).text = str(value)
        ET.SubElement(root, "segmented").text = "0"
        for box in item.boxes:
            element = ET.SubElement(root, "object")
            ET.SubElement(element, "name").text = box.status.name.lower()
            ET.SubElement(element, "pose").text = "Unspecified"
            ET.SubElement(element, "truncated").text = "0"
            ET.SubElement(element, "difficult").text = "0"
            bndbox = ET.SubElement(element, "bndbox")
            for tag, value in (("xmin", box.x1), ("ymin", box.y1), ("xmax", box.x2), ("ymax", box.y2)):
                ET.SubElement(bndbox, tag).text = number(value)
        ET.indent(root)
        ET.ElementTree(root).write(out / "Annotations" / f"{stem}.xml", encoding="utf-8")
    for split, stems in splits.items():
        (out / "ImageSets" / "Main" / f"{split}.txt").write_text("".join(f"{s}\n" for s in stems))
