"""The shipped general detector scored two ways on the same predictions: each query's score the
probability of its best status (DETR's, what doorqual ships), or its door-ness (1 - the
no-object probability) with the status still the likelier of the two.

    .venv/bin/python docs/general-detector/2026-12-21-mnv2-oid/larger-input/door_score.py
"""
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[4]))

import models.detector  # noqa: E402
from models import Detector  # noqa: E402
from models.box_ops import box_cxcywh_to_xyxy  # noqa: E402
from models.data import load_coco_folder  # noqa: E402
from models.evaluation import evaluate_detector  # noqa: E402

SETS = {"real": "datasets/real/val", "b08": "datasets/sim-base/building_08", "b09": "datasets/sim-base/building_09"}
best_status = models.detector.postprocess


def door_ness(outputs: dict, sizes: torch.Tensor) -> list[dict]:
    """models.detr.postprocess with the score of a door of either status."""
    prob = outputs["pred_logits"].softmax(-1)
    boxes = box_cxcywh_to_xyxy(outputs["pred_boxes"])
    h, w = sizes.unbind(1)
    boxes = boxes * torch.stack([w, h, w, h], dim=1)[:, None, :].to(boxes.dtype)
    return [{"scores": s, "labels": l, "boxes": b}
            for s, l, b in zip(prob[..., :-1].sum(-1), prob[..., :-1].argmax(-1), boxes)]


torch.set_num_threads(1)
detector = Detector.load("models/weights/general-mnv2-oid.pt")
for name, folder in SETS.items():
    samples = load_coco_folder(folder)
    for rule, postprocess in (("best status", best_status), ("door-ness", door_ness)):
        models.detector.postprocess = postprocess  # what Detector.detections calls
        report = evaluate_detector(detector, samples, threads=1)
        print(name, rule, "standard", " / ".join(f"{report['standard']['ap'][k]:.3f}" for k in ("closed", "open")),
              "paper", " / ".join(f"{report['paper']['ap'][k]:.3f}" for k in ("closed", "open")), flush=True)
