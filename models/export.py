"""A detector as an ONNX file a robot can run (ONNX Runtime, TensorRT), and running such a file.

    info = export_onnx(Detector.load("QD.pt"), "model.onnx", check_images=[rgb, ...])
    OnnxDetector("model.onnx").predict(rgb)      # the same detections as the .pt gives

The file holds the network for the config's input size: an image resized keeping its aspect so
that its shorter side is `input_short` and its longer at most `input_max` (240 and 320 for
`small`: a 640 x 480 camera frame becomes 320 x 240, a portrait one 240 x 320). Height and width
are dynamic axes (MIN_SIDE to MAX_SIDE) so that every aspect runs exactly as the checkpoint
does; an engine that needs one shape (TensorRT) builds it for its camera's.

- input `image`, float32 [B, 3, H, W]: RGB in 0..1, the resized image; the backbone's own
  normalisation (the config's `pixel_norm`: ImageNet mean/std, or (pixel - 127) / 128) is inside
  the graph;
- input `mask`, bool [B, H, W]: True on padding (all False for one image; a batch of several
  pads each at the bottom and right);
- output `logits`, float32 [B, Q, 3]: closed, open, no-object;
- output `boxes`, float32 [B, Q, 4]: cx, cy, w, h as fractions of the unpadded image.

The same rules are written into the file's metadata (`doorqual.*` keys: class names, rho_c,
input size and resize rule, normalisation, postprocessing), so a robot's code needs nothing else.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from models.classes import STATUSES
from models.config import ModelError
from models.data import resize_to
from models.detector import Detection, Detector
from vocabulary import RHO_C  # the paper's confidence threshold, the default a robot applies

TOLERANCE = 1e-4        # ONNX Runtime against torch on logits and boxes
POSTPROCESS = ("softmax over logits; score = max(p_closed, p_open), status = its argmax (0 closed, "
               "1 open); keep score >= rho_c; box = (cx - w/2, cy - h/2, cx + w/2, cy + h/2) times the "
               "original image's (width, height, width, height); no NMS")
RESIZE = ("scale = min(input_short / min(h, w), input_max / max(h, w)); resize (area when shrinking, "
          "linear when enlarging) to (round(w * scale), round(h * scale)); mask all False")
MIN_SIDE, MAX_SIDE = 32, 2048   # the dynamic axes' bounds, pixels


class ExportedNetwork(nn.Module):
    """The DETR with its normalisation: (image 0..1 [B, 3, H, W], mask [B, H, W]) -> (logits, boxes)."""

    def __init__(self, detector: Detector):
        super().__init__()
        self.detr = detector.model
        mean, std = detector.config.pixel_mean_std
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1))

    def forward(self, image: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
        # Padding is zero after normalising, as in a torch batch (models.data.collate).
        x = (image - self.mean) / self.std * (~mask)[:, None].to(image.dtype)
        out = self.detr(x, mask)
        return out["pred_logits"], out["pred_boxes"]


def network_input(rgb: np.ndarray, short: int, longest: int) -> tuple[np.ndarray, np.ndarray]:
    """RGB uint8 [H, W, 3] -> (image float32 [1, 3, h, w] in 0..1, mask bool [1, h, w]) at the
    resized size (`RESIZE`)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ModelError(f"predict takes an RGB uint8 array [H, W, 3], got {rgb.dtype} {rgb.shape}")
    resized, _ = resize_to(rgb, np.zeros((0, 4), np.float32), short, longest)
    image = np.ascontiguousarray(resized.transpose(2, 0, 1)[None], dtype=np.float32) / 255.0
    return image, np.zeros((1, *resized.shape[:2]), bool)


def metadata(detector: Detector, source: str | None, rho_c: float) -> dict[str, str]:
    cfg = detector.config
    return {
        "doorqual.classes": json.dumps(list(STATUSES) + ["no-object"]),
        "doorqual.rho_c": str(rho_c),
        "doorqual.input_short": str(cfg.input_short),
        "doorqual.input_max": str(cfg.input_max),
        "doorqual.resize": RESIZE,
        "doorqual.normalisation": json.dumps({"range": [0, 1], "name": cfg.pixel_norm,
                                              "mean": list(cfg.pixel_mean_std[0]),
                                              "std": list(cfg.pixel_mean_std[1]), "inside_graph": True}),
        "doorqual.postprocess": POSTPROCESS,
        "doorqual.config": json.dumps(cfg.to_dict()),
        "doorqual.source": source or "",
    }


def export_onnx(detector: Detector, path: "str | Path", *, check_images: Sequence[np.ndarray] = (),
                source: str | None = None, rho_c: float = RHO_C) -> dict[str, Any]:
    """Write `detector` to `path` as ONNX and check it with ONNX Runtime against torch on
    `check_images` (RGB uint8; a few seeded noise images when none are given).

    Returns {"path", "images_checked", "max_abs_logits", "max_abs_boxes", "metadata"}; raises
    ModelError, leaving nothing at `path`, when the file disagrees with torch by more than
    TOLERANCE.
    """
    import onnx
    import onnxruntime
    from torch.export import Dim

    path = Path(path)
    cfg = detector.config
    network = ExportedNetwork(detector).eval()   # eval first: export restores the module's mode
    image, mask = network_input(np.zeros((480, 640, 3), np.uint8), cfg.input_short, cfg.input_max)
    height, width = Dim("height", min=MIN_SIDE, max=MAX_SIDE), Dim("width", min=MIN_SIDE, max=MAX_SIDE)
    tmp = path.with_name(path.name + ".tmp")
    torch.onnx.export(network, (torch.from_numpy(image), torch.from_numpy(mask)), str(tmp),
                      input_names=["image", "mask"], output_names=["logits", "boxes"], dynamo=True,
                      dynamic_shapes={"image": {2: height, 3: width}, "mask": {1: height, 2: width}},
                      verbose=False)
    model = onnx.load(str(tmp))
    for key, value in metadata(detector, source, rho_c).items():
        model.metadata_props.add(key=key, value=value)
    onnx.save(model, str(tmp))
    images = list(check_images) or [np.random.default_rng(k).integers(0, 256, shape, dtype=np.uint8)
                                    for k, shape in enumerate([(480, 640, 3), (640, 480, 3), (512, 512, 3)])]
    session = onnxruntime.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
    worst_logits = worst_boxes = 0.0
    with torch.no_grad():
        for rgb in images:
            image, mask = network_input(rgb, cfg.input_short, cfg.input_max)
            logits, boxes = session.run(None, {"image": image, "mask": mask})
            want_logits, want_boxes = network(torch.from_numpy(image), torch.from_numpy(mask))
            worst_logits = max(worst_logits, float(np.abs(logits - want_logits.numpy()).max()))
            worst_boxes = max(worst_boxes, float(np.abs(boxes - want_boxes.numpy()).max()))
    if max(worst_logits, worst_boxes) > TOLERANCE:
        tmp.unlink(missing_ok=True)
        raise ModelError(f"the ONNX file differs from torch by {max(worst_logits, worst_boxes):.2e} "
                         f"(allowed {TOLERANCE:g}); nothing was written")
    tmp.replace(path)
    return {"path": str(path), "images_checked": len(images),
            "max_abs_logits": worst_logits, "max_abs_boxes": worst_boxes,
            "metadata": metadata(detector, source, rho_c)}


@dataclass
class OnnxDetector:
    """An exported ONNX file run with ONNX Runtime, with `Detector`'s prediction API."""

    path: Path

    def __post_init__(self) -> None:
        import onnxruntime

        self.path = Path(self.path)
        try:
            self.session = onnxruntime.InferenceSession(str(self.path), providers=["CPUExecutionProvider"])
        except Exception as error:   # onnxruntime raises its own untyped errors for bad files
            raise ModelError(f"{self.path} is not an ONNX model doorqual can run ({str(error).splitlines()[0]}); "
                             "export one with doorqual export-model") from None
        meta = self.session.get_modelmeta().custom_metadata_map
        if "doorqual.input_short" not in meta:
            raise ModelError(f"{self.path} has no doorqual metadata; export it with doorqual export-model")
        self.meta = meta
        self.short, self.longest = int(meta["doorqual.input_short"]), int(meta["doorqual.input_max"])
        self.rho_c = float(meta["doorqual.rho_c"])

    def predict_batch(self, images: list[np.ndarray], min_score: float = 0.0) -> list[list[Detection]]:
        return [self.predict(rgb, min_score) for rgb in images]

    def predict(self, rgb: np.ndarray, min_score: float = 0.0) -> list[Detection]:
        """One detection per query (score = best door-class probability), best first."""
        image, mask = network_input(rgb, self.short, self.longest)
        logits, boxes = self.session.run(None, {"image": image, "mask": mask})
        shifted = np.exp(logits[0] - logits[0].max(-1, keepdims=True))
        prob = shifted / shifted.sum(-1, keepdims=True)
        scores, labels = prob[:, :-1].max(-1), prob[:, :-1].argmax(-1)
        h, w = np.asarray(rgb).shape[:2]
        cx, cy, bw, bh = boxes[0].T
        xyxy = np.stack([(cx - bw / 2) * w, (cy - bh / 2) * h, (cx + bw / 2) * w, (cy + bh / 2) * h], 1)
        xyxy[:, 0::2], xyxy[:, 1::2] = xyxy[:, 0::2].clip(0, w), xyxy[:, 1::2].clip(0, h)
        found = [Detection(*map(float, b), int(l), float(s)) for b, l, s in zip(xyxy, labels, scores) if s >= min_score]
        return sorted(found, key=lambda d: -d.score)

