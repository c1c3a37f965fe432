"""Training samples, COCO folders, augmentation and batching.

`Sample` is what the rest of the project hands to `models`: plain arrays, no SQLite.
Augmentation is the paper's (with p 0.5 nothing, else a horizontal flip with p 0.5 and a random
resize of the shorter side), with the scales as data in the recipe.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor

from models.box_ops import box_xyxy_to_cxcywh
from models.classes import STATUSES, UNKNOWN_NAME, UNKNOWN_STATUS
from models.config import ModelError


@dataclass
class Sample:
    """One labelled image. image: RGB uint8 [H, W, 3] or a file path; boxes: float32 [N, 4]
    (x1, y1, x2, y2, pixels); labels: int64 [N] (0 closed, 1 open, UNKNOWN_STATUS a door with no
    status)."""

    image: "np.ndarray | str | Path"
    boxes: np.ndarray
    labels: np.ndarray
    image_id: "int | str" = 0

    def __post_init__(self) -> None:
        self.boxes = np.asarray(self.boxes, dtype=np.float32).reshape(-1, 4)
        self.labels = np.asarray(self.labels, dtype=np.int64).reshape(-1)
        if len(self.boxes) != len(self.labels):
            raise ModelError(f"sample {self.image_id}: {len(self.boxes)} boxes but {len(self.labels)} labels; "
                             "give one label per box")

    def rgb(self) -> np.ndarray:
        """The image as RGB uint8 [H, W, 3]."""
        return self.image if isinstance(self.image, np.ndarray) else read_rgb(self.image)


def read_rgb(path: "str | Path") -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ModelError(f"cannot read image {path}; give a JPEG or PNG file")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def coco_image_path(folder: Path, file_name: str) -> Path:
    """The image an annotations.json in `folder` means by `file_name`: relative to the folder,
    else to its images/ (both layouts are common); the first when neither exists."""
    file = folder / str(file_name)
    if not file.is_file() and (folder / "images" / str(file_name)).is_file():
        return folder / "images" / str(file_name)
    return file


def load_coco_folder(folder: "str | Path") -> list[Sample]:
    """Read a COCO folder (`annotations.json` + images, what `doorqual simulate` writes).

    Categories are mapped by name (closed -> 0, open -> 1, door -> UNKNOWN_STATUS, a door box
    with no status) when named so, else by id.
    """
    folder = Path(folder)
    path = folder / "annotations.json"
    if not path.is_file():
        raise ModelError(f"{folder} has no annotations.json; give a COCO folder such as doorqual simulate writes")
    try:
        coco = json.loads(path.read_text())
        categories = {c["id"]: c.get("name", str(c["id"])) for c in coco.get("categories", [])}
        images = coco["images"]
        annotations = coco.get("annotations", [])
    except (ValueError, KeyError, TypeError) as error:
        raise ModelError(f"{path} is not COCO JSON ({error}); it needs images, annotations and categories")
    label_of = {}
    for cid, name in categories.items():
        lowered = str(name).lower()
        label_of[cid] = (STATUSES.index(lowered) if lowered in STATUSES else
                         UNKNOWN_STATUS if lowered == UNKNOWN_NAME else int(cid))
    per_image: dict[int, list[dict]] = {img["id"]: [] for img in images}
    for ann in annotations:
        per_image.setdefault(ann["image_id"], []).append(ann)
    samples = []
    for img in images:
        file = coco_image_path(folder, img["file_name"])
        if not file.is_file():
            raise ModelError(f"{path} lists {img['file_name']}, which is neither in {folder} nor in its images/; "
                             "restore the image or drop it from annotations.json")
        anns = [a for a in per_image[img["id"]] if not a.get("iscrowd", 0)]
        boxes = [[a["bbox"][0], a["bbox"][1], a["bbox"][0] + a["bbox"][2], a["bbox"][1] + a["bbox"][3]] for a in anns]
        labels = [label_of.get(a["category_id"], a["category_id"]) for a in anns]
        bad = [l for l in labels if l not in (0, 1, UNKNOWN_STATUS)]
        if bad:
            raise ModelError(f"{path}: category ids {sorted(set(bad))} are neither closed (0) nor open (1) "
                             f"nor a category named {UNKNOWN_NAME!r} (a door with no status)")
        samples.append(Sample(str(file), boxes, labels, img["id"]))
    return samples


def resize_to(image: np.ndarray, boxes: np.ndarray, short: int, max_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Resize so the shorter side is `short` (the longer at most `max_size`); boxes follow."""
    h, w = image.shape[:2]
    scale = min(short / min(h, w), max_size / max(h, w))
    if abs(scale - 1.0) < 1e-6:
        return image, boxes
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    image = cv2.resize(image, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    return image, boxes * np.array([size[0] / w, size[1] / h] * 2, dtype=np.float32)


@dataclass(frozen=True)
class View:
    """How the paper's augmentation shows one image: mirrored or not, and its shorter side
    (None: as the input size made it). A training image's pixels follow from its view alone."""

    flip: bool = False
    short: "int | None" = None


def draw_view(rng: np.random.Generator, scales: tuple[int, ...], p_augment: float = 0.5) -> View:
    """With p 1 - `p_augment` the image as it is, else a mirror with p 0.5 and a shorter side
    drawn from `scales`."""
    if rng.random() >= p_augment:
        return View()
    flip = bool(rng.random() < 0.5)
    return View(flip, int(rng.choice(scales)))


def apply_view(image: np.ndarray, boxes: np.ndarray, view: View, max_size: int) -> tuple[np.ndarray, np.ndarray]:
    """The image (RGB [H, W, 3]) and its boxes ([N, 4] xyxy pixels) as `view` shows them."""
    if view.short is None:
        return image, boxes
    if view.flip:
        w = image.shape[1]
        image = image[:, ::-1]
        boxes = np.stack([w - boxes[:, 2], boxes[:, 1], w - boxes[:, 0], boxes[:, 3]], axis=1) if len(boxes) else boxes
    return resize_to(np.ascontiguousarray(image), boxes, view.short, max_size)


def augment(image: np.ndarray, boxes: np.ndarray, rng: np.random.Generator, scales: tuple[int, ...],
            max_size: int, p_augment: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The paper's training augmentation (image RGB [H, W, 3], boxes [N, 4] xyxy pixels)."""
    return apply_view(image, boxes, draw_view(rng, scales, p_augment), max_size)


def random_crop(image: np.ndarray, boxes: np.ndarray, labels: np.ndarray, rng: np.random.Generator,
                min_side: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random window of at least `min_side` of each side (DETR's RandomSizeCrop); boxes are
    clipped to it. A door cut to under half of its area would be a box nobody could draw, so
    such windows are drawn again (10 tries, then the image stays whole); doors wholly outside
    the window go. image [H, W, 3], boxes [N, 4] xyxy px, labels [N]."""
    h, w = image.shape[:2]
    area = np.prod(np.clip(boxes[:, 2:] - boxes[:, :2], 0, None), axis=1) if len(boxes) else np.zeros(0)
    for _ in range(10):
        cw, ch = int(w * rng.uniform(min_side, 1.0)), int(h * rng.uniform(min_side, 1.0))
        x0, y0 = int(rng.integers(0, w - cw + 1)), int(rng.integers(0, h - ch + 1))
        clipped = np.clip(boxes - np.array([x0, y0, x0, y0], np.float32), 0, [cw, ch, cw, ch]).astype(np.float32)
        kept_area = np.prod(np.clip(clipped[:, 2:] - clipped[:, :2], 0, None), axis=1)
        inside = kept_area > 0
        if np.all(~inside | (kept_area >= 0.5 * area)):
            return (np.ascontiguousarray(image[y0:y0 + ch, x0:x0 + cw]), clipped[inside].reshape(-1, 4),
                    labels[inside])
    return image, boxes, labels


def camera_effects(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """What differs between real cameras and renders: exposure, white balance, contrast,
    saturation, gamma, then sometimes defocus or motion blur, sensor noise and JPEG artefacts.
    RGB uint8 [H, W, 3] -> the same shape."""
    img = image.astype(np.float32) / 255.0
    img = img * rng.uniform(0.6, 1.4) * rng.uniform(0.85, 1.15, 3).astype(np.float32)   # exposure, white balance
    mean = img.mean()
    img = (img - mean) * rng.uniform(0.7, 1.3) + mean                                    # contrast
    grey = img.mean(axis=2, keepdims=True)
    img = grey + (img - grey) * (0.0 if rng.random() < 0.05 else rng.uniform(0.5, 1.5))  # saturation
    img = np.power(np.clip(img, 0.0, 1.0), rng.uniform(0.7, 1.4)) * 255.0                # gamma
    kind = rng.random()
    if kind < 0.2:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.5, 1.5))
    elif kind < 0.35:  # motion blur along a random direction
        length = int(rng.integers(3, 8))
        kernel = np.zeros((length, length), np.float32)
        kernel[length // 2] = 1.0 / length
        rotation = cv2.getRotationMatrix2D(((length - 1) / 2, (length - 1) / 2), rng.uniform(0, 180), 1.0)
        kernel = cv2.warpAffine(kernel, rotation, (length, length))
        img = cv2.filter2D(img, -1, kernel / max(kernel.sum(), 1e-6))
    img = img + rng.standard_normal(img.shape, dtype=np.float32) * np.float32(rng.uniform(0, 6))
    out = np.clip(img, 0, 255).astype(np.uint8)
    if rng.random() < 0.3:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(30, 90))])
        out = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if ok else out
    return out


def normalise(image: np.ndarray, mean_std: tuple) -> Tensor:
    """RGB uint8 [H, W, 3] -> float [3, H, W]: (image / 255 - mean) / std per channel
    (`DetrConfig.pixel_mean_std`)."""
    mean, std = (np.asarray(v, dtype=np.float32) for v in mean_std)
    return torch.from_numpy((image.astype(np.float32) / 255.0 - mean) / std).permute(2, 0, 1)


def collate(images: list[Tensor]) -> tuple[Tensor, Tensor]:
    """Pad [C, H_i, W_i] images (or feature maps) to one batch -> x [B, C, H, W] (zero where
    padded), mask [B, H, W] (True = padding)."""
    h = max(i.shape[1] for i in images)
    w = max(i.shape[2] for i in images)
    x = torch.zeros(len(images), images[0].shape[0], h, w)
    mask = torch.ones(len(images), h, w, dtype=torch.bool)
    for b, image in enumerate(images):
        x[b, :, : image.shape[1], : image.shape[2]] = image
        mask[b, : image.shape[1], : image.shape[2]] = False
    return x, mask


def target(boxes: np.ndarray, labels: np.ndarray, height: int, width: int) -> dict[str, Tensor]:
    """Pixel xyxy boxes -> DETR targets: "boxes" [N, 4] (cx, cy, w, h in 0..1), "labels" [N]."""
    b = torch.as_tensor(boxes, dtype=torch.float32).reshape(-1, 4)
    b = b.clamp(min=0) / torch.tensor([width, height, width, height], dtype=torch.float32)
    b = b.clamp(max=1)
    cxcywh = box_xyxy_to_cxcywh(b)
    keep = (cxcywh[:, 2] > 0) & (cxcywh[:, 3] > 0)
    return {"boxes": cxcywh[keep], "labels": torch.as_tensor(labels, dtype=torch.int64)[keep]}
