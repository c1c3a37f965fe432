"""Contact sheets: sample images of a COCO folder with their boxes (open green, closed red)."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

COLOURS = {0: (220, 30, 30), 1: (30, 200, 30)}   # RGB: closed red, open green, as the paper


def annotated(folder: Path, image: dict, boxes: list[dict]) -> np.ndarray:
    """The image [H, W, 3] RGB with its boxes and a caption (height, lighting)."""
    bgr = cv2.imread(str(Path(folder) / "images" / image["file_name"]))
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    for a in boxes:
        x, y, w, h = a["bbox"]
        cv2.rectangle(rgb, (int(x), int(y)), (int(x + w) - 1, int(y + h) - 1),
                      COLOURS[a["category_id"]], 2)
    caption = f"h{image['camera_height']:.1f} {image['lighting']}"
    cv2.putText(rgb, caption, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 0), 1, cv2.LINE_AA)
    return rgb


def sample_sheet(folders: list[Path], count: int = 24, columns: int = 6, seed: int = 0) -> np.ndarray:
    """A grid of `count` images drawn across `folders`, mostly with doors, some without."""
    rng = np.random.default_rng(seed)
    tiles = []
    per = max(1, int(np.ceil(count / max(1, len(folders)))))
    for folder in folders:
        coco = json.loads((Path(folder) / "annotations.json").read_text())
        by_image: dict[int, list[dict]] = {}
        for a in coco["annotations"]:
            by_image.setdefault(a["image_id"], []).append(a)
        with_doors = [i for i in coco["images"] if i["id"] in by_image]
        without = [i for i in coco["images"] if i["id"] not in by_image]
        n_empty = min(len(without), max(0, per // 6))
        picks = [with_doors[k] for k in rng.permutation(len(with_doors))[: per - n_empty]]
        picks += [without[k] for k in rng.permutation(len(without))[:n_empty]]
        tiles += [annotated(folder, i, by_image.get(i["id"], [])) for i in picks]
    tiles = tiles[:count]
    if not tiles:
        return np.zeros((240, 320, 3), np.uint8)
    h, w = tiles[0].shape[:2]
    rows = int(np.ceil(len(tiles) / columns))
    sheet = np.full((rows * (h + 4), columns * (w + 4), 3), 255, np.uint8)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        sheet[r * (h + 4):r * (h + 4) + h, c * (w + 4):c * (w + 4) + w] = tile
    return sheet


def write_sheet(folders: list[Path], path: Path, **kw) -> Path:
    cv2.imwrite(str(path), cv2.cvtColor(sample_sheet(folders, **kw), cv2.COLOR_RGB2BGR))
    return Path(path)
