"""Experiment: how near a detector's boxes come to each door, whatever their scores.

    .venv/bin/python docs/experiments/box_reach.py MODEL... --set NAME=DIR ... [--threads 1]

AP@0.5 counts a door only when a box with IoU ≥ 0.5 scores high enough; this asks the step
before: of every door of a held-out COCO folder, the share for which *any* of the model's
boxes (every query, any score) reaches IoU 0.3, 0.5 and 0.75, and, for those reaching 0.3,
how far the best box's sides are from the door's (suggested minus true, over the door's width
for left and right, its height for top and bottom; quartiles). A low share at 0.5 with a high
one at 0.3 says the model finds where the doors are but places their sides poorly; centred
quartiles say the error is spread, not a convention (say, the frame left out) it missed.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from models import Detector  # noqa: E402
from models.data import load_coco_folder  # noqa: E402
from models.metrics import box_iou  # noqa: E402

REACH = (0.3, 0.5, 0.75)
SIDES = ("left", "top", "right", "bottom")


def side_errors(box: np.ndarray, door: np.ndarray) -> np.ndarray:
    """Each side of `box` minus the door's (x1, y1, x2, y2), over the door's width for left and
    right, its height for top and bottom."""
    w, h = door[2] - door[0], door[3] - door[1]
    return (np.asarray(box, float) - door) / np.array([w, h, w, h])


def quartiles(values) -> list[float]:
    return [round(float(q), 3) for q in np.percentile(values, (25, 50, 75))]


def reach(detector: Detector, folder: str) -> dict:
    best, errors = [], []
    for sample in load_coco_folder(folder):
        found = [np.array([d.x1, d.y1, d.x2, d.y2]) for d in detector.predict(sample.rgb())]
        for door in sample.boxes:
            ious = [float(box_iou(box, door, paper=False)) for box in found]
            i = int(np.argmax(ious)) if ious else None
            best.append(ious[i] if ious else 0.0)
            if ious and ious[i] >= REACH[0]:
                errors.append(side_errors(found[i], door))
    best, errors = np.array(best), np.array(errors).reshape(-1, 4)
    return {"doors": len(best), "reach": {str(t): round(float(np.mean(best >= t)), 3) for t in REACH},
            "side_error_quartiles": {side: quartiles(errors[:, j]) for j, side in enumerate(SIDES)}
            if len(errors) else {}}


def main() -> None:
    import torch

    parser = argparse.ArgumentParser()
    parser.add_argument("models", nargs="+")
    parser.add_argument("--set", nargs="+", required=True, metavar="NAME=DIR")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    for model in args.models:
        detector = Detector.load(model)
        for name, folder in (item.split("=", 1) for item in args.set):
            print(json.dumps({"model": model, "set": name, **reach(detector, folder)}), flush=True)


if __name__ == "__main__":
    main()
