"""Experiment: of a detector's confident boxes of each status, which find a door of that status.

    .venv/bin/python docs/experiments/status_found.py DIR MODEL... [--min-score 0.5]

For every status (closed, open) and model, the boxes of that status scoring at least
--min-score on a COCO folder, sorted by score, counted as: `tp` (IoU ≥ 0.5 with a door of that
status not yet found), `dup` (only such doors already found), `other_status` (IoU ≥ 0.5 with a
door of the other status only), `loose` (IoU 0.1–0.5 with some door) or `background`. A low
`tp` with doors reached as often says the model does not yet tell the status with confidence.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from models import Detector  # noqa: E402
from models.data import load_coco_folder  # noqa: E402
from models.metrics import box_iou  # noqa: E402

STATUSES = ("closed", "open")


def counts(detector: Detector, samples, status: int, min_score: float) -> dict[str, int]:
    found = dict(tp=0, dup=0, other_status=0, loose=0, background=0)
    for sample in samples:
        boxes = sorted((d for d in detector.predict(sample.rgb()) if d.status == status and d.score >= min_score),
                       key=lambda d: -d.score)
        taken: set[int] = set()
        for d in boxes:
            ious = [float(box_iou(np.array([d.x1, d.y1, d.x2, d.y2]), door, paper=False)) for door in sample.boxes]
            same = [i for i, v in enumerate(ious) if v >= 0.5 and sample.labels[i] == status]
            free = [i for i in same if i not in taken]
            if free:
                taken.add(free[0])
                found["tp"] += 1
            elif same:
                found["dup"] += 1
            elif any(v >= 0.5 for v in ious):
                found["other_status"] += 1
            elif any(v >= 0.1 for v in ious):
                found["loose"] += 1
            else:
                found["background"] += 1
    return found


def main() -> None:
    import torch

    parser = argparse.ArgumentParser()
    parser.add_argument("folder")
    parser.add_argument("models", nargs="+")
    parser.add_argument("--min-score", type=float, default=0.5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    samples = load_coco_folder(args.folder)
    for model in args.models:
        detector = Detector.load(model)
        for status, name in enumerate(STATUSES):
            doors = sum(int((s.labels == status).sum()) for s in samples)
            print(model, name, f"{doors} doors", counts(detector, samples, status, args.min_score), flush=True)


if __name__ == "__main__":
    main()
