"""Run a detector over labelled samples and score it: both AP modes, TP / FP / BFD, the rho_c sweep.

    report = evaluate_detector(Detector.load("gd.pt"), load_coco_folder("building_03"))
    report["paper"]["ap"]      # {"closed": 0.41, "open": 0.55}
    report["standard"]["ap"]   # VOC every-point AP over all detections
    report["sweep"]            # TP / FP / BFD and paper AP at rho_c = 0.05 ... 0.95

    report = evaluate_detector(detector, samples, tags=["day", "night", ...])  # one tag a sample
    report["paper"]["by_tag"]["night"]["ap"]   # the same scores on the night images alone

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
from vocabulary import IOU, RHO_C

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


def score(predictions: Predictions, truth: Truth, *, iou: float = IOU, rho_c: float = RHO_C,
          thresholds: Sequence[float] = metrics.SWEEP_THRESHOLDS,
          tags: Sequence[str] | None = None) -> dict[str, Any]:
    """Both modes, the robot metrics at rho_c and the sweep, from predictions already made.

    tags: one per image, in the order of `truth` (e.g. each capture's lighting). With them,
    each mode's document also has "by_tag" (see scores_by_tag); without, it has no such key.
    """
    paper = metrics.evaluate(predictions, truth, mode="paper", iou=iou, rho_c=rho_c)
    standard = metrics.evaluate(predictions, truth, mode="standard", iou=iou, rho_c=rho_c)
    if tags is not None:
        for document in (paper, standard):
            document["by_tag"] = scores_by_tag(predictions, truth, tags, mode=document["mode"], iou=iou,
                                               rho_c=rho_c)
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


# What each tag's scores keep of metrics.evaluate: the AP and the robot counts (mode, iou and
# rho_c are the whole evaluation's; the curves' per-class counts would only repeat the AP).
TAG_SCORE_KEYS = ("images", "negative_images", "ap", "map", "gt", "tp", "fp", "bfd", "duplicates",
                  "detections", "tp_pct", "fp_pct", "bfd_pct")


def scores_by_tag(predictions: Predictions, truth: Truth, tags: Sequence[str], *, mode: str,
                  iou: float = IOU, rho_c: float = RHO_C) -> dict[str, dict[str, Any]]:
    """{tag: metrics.evaluate of the images with that tag alone, in `mode`}, tags sorted.

    Each value keeps TAG_SCORE_KEYS: "images", "negative_images", "ap" {"closed", "open"},
    "map", "gt", "tp", "fp", "bfd", "duplicates", "detections", "tp_pct", "fp_pct", "bfd_pct"
    (percentages of that tag's doors). tags[k] belongs to the k-th image of `truth`.
    """
    images = list(truth)
    if len(tags) != len(images):
        raise ModelError(f"{len(tags)} tags for {len(images)} images; give one tag per image")
    out: dict[str, dict[str, Any]] = {}
    for tag in sorted(set(map(str, tags))):
        chosen = [image for image, own in zip(images, tags) if str(own) == tag]
        found = metrics.evaluate({i: predictions.get(i, []) for i in chosen}, {i: truth[i] for i in chosen},
                                 mode=mode, iou=iou, rho_c=rho_c)
        out[tag] = {key: found[key] for key in TAG_SCORE_KEYS}
    return out


def door_ap(predictions: Predictions, truth: Truth, *, iou: float = IOU, rho_c: float = RHO_C) -> dict[str, float]:
    """AP of finding doors whatever their status, per mode: every box and detection counted as
    one class. What a detector knows of doors apart from telling open from closed."""
    as_door = {i: [(*d[:4], 0, d[5]) for d in found] for i, found in predictions.items()}
    doors = {i: [(*t[:4], 0) for t in boxes] for i, boxes in truth.items()}
    return {mode: float(metrics.evaluate(as_door, doors, mode=mode, iou=iou, rho_c=rho_c)["ap"]["closed"] or 0.0)
            for mode in metrics.MODES}


def evaluate_detector(detector: Detector, samples: Sequence[Sample], *, iou: float = IOU,
                      rho_c: float = RHO_C, batch_size: int = 8, threads: int | None = None,
                      thresholds: Sequence[float] = metrics.SWEEP_THRESHOLDS,
                      callback: Callable[[int, int], None] | None = None,
                      device: "str | torch.device | None" = None,
                      tags: Sequence[str] | None = None) -> dict[str, Any]:
    """Run `detector` over `samples` and score it.

    Returns {"iou", "rho_c", "images", "negative_images", "paper": metrics.evaluate(mode="paper"),
    "standard": metrics.evaluate(mode="standard"), "robot": {"gt", "tp", "fp", "bfd",
    "duplicates", "detections", "tp_pct", "fp_pct", "bfd_pct"} at rho_c, "sweep": metrics.sweep}.
    threads limits torch for the run (a UI may share the machine); device moves the detector
    there first (models.device). tags: one per sample (e.g. its lighting); each mode's document
    then also has "by_tag", the same scores per tag (see score).
    """
    if not samples:
        raise ModelError("no samples to evaluate on; give at least one labelled image")
    if tags is not None and len(tags) != len(samples):
        raise ModelError(f"{len(tags)} tags for {len(samples)} samples; give one tag per sample")
    if device is not None:
        detector.to(device)
    previous = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        predictions = predict_samples(detector, samples, batch_size=batch_size, callback=callback)
    finally:
        torch.set_num_threads(previous)
    return score(predictions, ground_truth(samples), iou=iou, rho_c=rho_c, thresholds=thresholds, tags=tags)
