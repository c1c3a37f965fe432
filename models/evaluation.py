"""Run a detector over labelled samples and score it: both AP modes, TP / FP / BFD, the rho_c sweep.

    report = evaluate_detector(Detector.load("gd.pt"), load_coco_folder("building_03"))
    report["paper"]["ap"]      # {"closed": 0.41, "open": 0.55}
    report["standard"]["ap"]   # VOC every-point AP over all detections
    report["sweep"]            # TP / FP / BFD and paper AP at rho_c = 0.05 ... 0.95

Every query's detection is kept (no score cut here): paper mode applies rho_c itself and
standard mode needs the whole curve.
"""
from __future__ import annotations

from typing import Any, Callable, Sequence

import torch

from models import metrics
from models.config import ModelError
from models.data import Sample
from models.detector import Detector

Predictions = dict[int, list[tuple[float, float, float, float, int, float]]]
Truth = dict[int, list[tuple[float, float, float, float, int]]]


def ground_truth(samples: Sequence[Sample]) -> Truth:
    """Samples -> {index: [(x1, y1, x2, y2, label)]}, keyed by position (image ids may repeat
    across folders)."""
    return {
        i: [(*map(float, box), int(label)) for box, label in zip(sample.boxes, sample.labels)]
        for i, sample in enumerate(samples)
    }


@torch.no_grad()
def predict_samples(detector: Detector, samples: Sequence[Sample], *, batch_size: int = 8,
                    callback: Callable[[int, int], None] | None = None) -> Predictions:
    """{index: [(x1, y1, x2, y2, status, score)]} for every query of every sample.

    callback(done, total) after each batch, for progress bars and heartbeats.
    """
    if batch_size < 1:
        raise ModelError(f"batch_size must be at least 1, got {batch_size}")
    predictions: Predictions = {}
    for start in range(0, len(samples), batch_size):
        chunk = samples[start:start + batch_size]
        for offset, found in enumerate(detector.predict_batch([sample.rgb() for sample in chunk])):
            predictions[start + offset] = [(d.x1, d.y1, d.x2, d.y2, d.status, d.score) for d in found]
        if callback is not None:
            callback(min(start + batch_size, len(samples)), len(samples))
    return predictions


def score(predictions: Predictions, truth: Truth, *, iou: float = 0.5, rho_c: float = 0.75,
          thresholds: Sequence[float] = metrics.SWEEP_THRESHOLDS) -> dict[str, Any]:
    """Both modes, the robot metrics at rho_c and the sweep, from predictions already made."""
    paper = metrics.evaluate(predictions, truth, mode="paper", iou=iou, rho_c=rho_c)
    standard = metrics.evaluate(predictions, truth, mode="standard", iou=iou, rho_c=rho_c)
    robot = {key: paper[key] for key in ("gt", "tp", "fp", "bfd", "duplicates", "detections",
                                         "tp_pct", "fp_pct", "bfd_pct")}
    return {
        "iou": float(iou),
        "rho_c": float(rho_c),
        "door_ap": door_ap(predictions, truth, iou=iou, rho_c=rho_c),
        "images": paper["images"],
        "negative_images": paper["negative_images"],
        "paper": paper,
        "standard": standard,
        "robot": robot,
        "sweep": metrics.sweep(predictions, truth, iou=iou, thresholds=thresholds),
    }


def door_ap(predictions: Predictions, truth: Truth, *, iou: float = 0.5, rho_c: float = 0.75) -> dict[str, float]:
    """AP of finding doors whatever their status, per mode: every box and detection counted as
    one class. What a detector knows of doors apart from telling open from closed."""
    as_door = {i: [(*d[:4], 0, d[5]) for d in found] for i, found in predictions.items()}
    doors = {i: [(*t[:4], 0) for t in boxes] for i, boxes in truth.items()}
    return {mode: float(metrics.evaluate(as_door, doors, mode=mode, iou=iou, rho_c=rho_c)["ap"]["closed"] or 0.0)
            for mode in metrics.MODES}


def evaluate_detector(detector: Detector, samples: Sequence[Sample], *, iou: float = 0.5,
                      rho_c: float = 0.75, batch_size: int = 8, threads: int | None = None,
                      thresholds: Sequence[float] = metrics.SWEEP_THRESHOLDS,
                      callback: Callable[[int, int], None] | None = None,
                      device: "str | torch.device | None" = None) -> dict[str, Any]:
    """Run `detector` over `samples` and score it.

    Returns {"iou", "rho_c", "images", "negative_images", "paper": metrics.evaluate(mode="paper"),
    "standard": metrics.evaluate(mode="standard"), "robot": {"gt", "tp", "fp", "bfd",
    "duplicates", "detections", "tp_pct", "fp_pct", "bfd_pct"} at rho_c, "sweep": metrics.sweep}.
    threads limits torch for the run (a UI may share the machine); device moves the detector
    there first (models.device).
    """
    if not samples:
        raise ModelError("no samples to evaluate on; give at least one labelled image")
    if device is not None:
        detector.to(device)
    previous = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        predictions = predict_samples(detector, samples, batch_size=batch_size, callback=callback)
    finally:
        torch.set_num_threads(previous)
    return score(predictions, ground_truth(samples), iou=iou, rho_c=rho_c, thresholds=thresholds)
