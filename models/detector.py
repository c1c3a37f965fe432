"""`Detector`: a DETR with its configuration, pre/post-processing and checkpoint files.

    det = Detector.load("gd.pt")                  # or .build("small"), .from_official(path)
    det.predict(rgb)                              # -> list[Detection], one per query, by score
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from models import checkpoint
from models.backbone import load_pretrained
from models.config import DetrConfig, ModelError, get_config
from models.data import collate, normalise, resize_to
from models.detr import DETR, build, postprocess, reset_heads

# Heads the paper re-initialises on top of the COCO weights (3 classes, 10 queries).
OFFICIAL_HEADS = ("class_embed.weight", "class_embed.bias", "query_embed.weight")


@dataclass(frozen=True)
class Detection:
    """A detected door: pixel box of the original image, status (0 closed, 1 open), score."""

    x1: float
    y1: float
    x2: float
    y2: float
    status: int
    score: float

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class Detector:
    def __init__(self, model: DETR, meta: dict[str, Any] | None = None):
        self.model = model.eval()
        self.meta = dict(meta or {})

    @property
    def config(self) -> DetrConfig:
        return self.model.config

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    def to(self, device: "str | torch.device") -> "Detector":
        """Move the network to `device` (models.device: auto, cpu, cuda, cuda:N, mps); returns self."""
        from models.device import resolve_device

        self.model.to(resolve_device(device))
        return self

    # --- construction ---------------------------------------------------------------------
    @classmethod
    def build(cls, config: "str | DetrConfig" = "small", seed: int | None = 0) -> "Detector":
        """A fresh model: random weights (seeded, so two builds with one seed are equal), and the
        backbone's pretrained weights from their package where the config asks for them."""
        if seed is not None:
            torch.manual_seed(seed)
        config = get_config(config)
        model = build(config)
        meta = {}
        if config.pretrained_backbone:
            meta["init"] = load_pretrained(model.backbone[0].body, config.backbone)
        return cls(model, meta)

    @classmethod
    def load(cls, path: "str | Path") -> "Detector":
        payload = checkpoint.load_file(path)
        config = DetrConfig.from_dict(payload["config"])
        model = build(config)
        try:
            model.load_state_dict(payload["model"])
        except RuntimeError as error:
            raise ModelError(f"{path}: its weights do not fit its config ({str(error).splitlines()[0]})")
        return cls(model, payload.get("meta"))

    @classmethod
    def from_official(cls, path: "str | Path", keep_heads: bool = False) -> "Detector":
        """Load facebookresearch/detr's `detr-r50-e632da11.pth` into our `r50`.

        keep_heads=False (the paper's recipe): every tensor but the class head and the query
        embedding is used, those two are fresh for 2 classes + no-object and 10 queries.
        keep_heads=True: the full 91-class, 100-query COCO model, comparable with the original.
        """
        coco = get_config("r50").with_(num_classes=91, num_queries=100)
        expected = {k: v.shape for k, v in build(coco).state_dict().items()}
        state = checkpoint.load_official(path, expected)
        model = build(coco if keep_heads else get_config("r50"))
        if not keep_heads:
            state = {k: v for k, v in state.items() if k not in OFFICIAL_HEADS}
        missing, unexpected = model.load_state_dict(state, strict=False)
        assert not unexpected and set(missing) <= set(OFFICIAL_HEADS), (missing, unexpected)
        if not keep_heads:
            reset_heads(model)
        return cls(model, {"init": f"official:{Path(path).name}", "keep_heads": keep_heads})

    def take_transformer(self, donor: "Detector", name: str = "") -> list[str]:
        """Copy `donor`'s transformer, queries and heads into this detector, whose backbone
        stays: a new backbone then starts under a decoder that already finds doors (DETR's
        transformer is what converges slowly). Everything outside `backbone` and `input_proj`
        (which reads the backbone's channels) must match in name and shape; returns the names
        copied. `name` is recorded in the meta's "init"."""
        own, given = self.model.state_dict(), donor.model.state_dict()
        wanted = [k for k in own if not k.startswith(("backbone.", "input_proj."))]
        misfit = [k for k in wanted if k not in given or given[k].shape != own[k].shape]
        if misfit:
            raise ModelError(f"the donor's transformer does not fit this {self.config.name} model ({misfit[0]} "
                             f"differs): give a checkpoint with the same hidden size, layers and queries")
        self.model.load_state_dict({**own, **{k: given[k] for k in wanted}})
        self.meta["init"] = "; ".join(filter(None, [self.meta.get("init"), f"transformer: {name or 'donor'}"]))
        return wanted

    def save(self, path: "str | Path", meta: dict[str, Any] | None = None) -> Path:
        self.meta.update(meta or {})
        return checkpoint.save_file(path, checkpoint.checkpoint_payload(
            self.model.state_dict(), self.config.to_dict(), self.meta))

    # --- inference ------------------------------------------------------------------------
    def preprocess(self, rgb: np.ndarray) -> torch.Tensor:
        """RGB uint8 [H, W, 3] -> normalised [3, h, w] at the config's input size."""
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ModelError(f"predict takes an RGB uint8 array [H, W, 3], got {rgb.dtype} {rgb.shape}")
        image, _ = resize_to(rgb, np.zeros((0, 4), np.float32), self.config.input_short, self.config.input_max)
        return normalise(image, self.config.pixel_mean_std)

    @torch.no_grad()
    def predict_batch(self, images: list[np.ndarray], min_score: float = 0.0) -> list[list[Detection]]:
        """Per image, one detection per query (score = best door-class probability), best first.

        Each image's detections are those `predict` gives it alone: images are batched only
        with others of the same network-input size, since padding an image to a larger
        batch-mate moves its scores (the convolutions see the padding at its edges) and the
        robot never pads a frame."""
        if not images:
            return []
        self.model.eval()
        from models.device import autocast

        tensors = [self.preprocess(rgb) for rgb in images]
        sizes = [np.asarray(rgb).shape[:2] for rgb in images]
        by_size: dict[tuple[int, ...], list[int]] = {}
        for index, tensor in enumerate(tensors):
            by_size.setdefault(tuple(tensor.shape), []).append(index)
        results: list[list[Detection]] = [[] for _ in images]
        for indices in by_size.values():
            x, mask = collate([tensors[i] for i in indices])
            with autocast(self.device):
                outputs = self.model(x.to(self.device), mask.to(self.device))
            for i, found in zip(indices, self.detections(outputs, [sizes[i] for i in indices], min_score)):
                results[i] = found
        return results

    @staticmethod
    def detections(outputs: dict, sizes: list[tuple[int, int]], min_score: float = 0.0) -> list[list[Detection]]:
        """DETR outputs of a batch -> per image its detections in pixels of (height, width).

        Boxes come out relative to each unpadded image (as the targets were), so scaling by the
        original size undoes the resize too.
        """
        results = []
        outputs = {k: outputs[k].float().cpu() for k in ("pred_logits", "pred_boxes")}
        for found, (h, w) in zip(postprocess(outputs, torch.tensor(sizes)), sizes):
            boxes = found["boxes"].clone()
            boxes[:, 0::2] = boxes[:, 0::2].clamp(0, w)
            boxes[:, 1::2] = boxes[:, 1::2].clamp(0, h)
            detections = [Detection(*map(float, b.tolist()), int(l), float(s))
                          for b, l, s in zip(boxes, found["labels"], found["scores"]) if s >= min_score]
            results.append(sorted(detections, key=lambda d: -d.score))
        return results

    def predict(self, rgb: np.ndarray, min_score: float = 0.0) -> list[Detection]:
        return self.predict_batch([rgb], min_score)[0]
