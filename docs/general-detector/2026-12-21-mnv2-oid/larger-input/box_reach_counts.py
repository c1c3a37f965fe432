"""How many real validation doors the shipped general detector puts a box on, and how sure it is
of them: per door, its best box by IoU among all queries (any score); the door AP at several
IoU thresholds.

    .venv/bin/python docs/general-detector/2026-12-21-mnv2-oid/larger-input/box_reach_counts.py
"""
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[4]))

from models import Detector, evaluation  # noqa: E402
from models.box_ops import box_iou  # noqa: E402
from models.data import load_coco_folder  # noqa: E402

torch.set_num_threads(1)
samples = load_coco_folder("datasets/real/val")
predictions = evaluation.predict_samples(Detector.load("models/weights/general-mnv2-oid.pt"), samples)
truth = evaluation.ground_truth(samples)
for iou in (0.1, 0.3, 0.5, 0.7):
    report = evaluation.score(predictions, truth, iou=iou)
    print(f"IoU {iou}: door AP standard {report['door_ap']['standard']:.3f}, paper {report['door_ap']['paper']:.3f};"
          f" standard closed / open {report['standard']['ap']['closed']:.3f} / {report['standard']['ap']['open']:.3f}")
doors = reached_3 = reached_5 = sure = right_status = 0
for image, true_boxes in truth.items():
    found = predictions.get(image, [])
    for door in true_boxes:
        doors += 1
        if not found:
            continue
        ious = box_iou(torch.tensor([door[:4]]), torch.tensor([f[:4] for f in found]))[0][0]
        best = int(ious.argmax())
        reached_3 += bool(ious[best] >= 0.3)
        if ious[best] >= 0.5:
            reached_5 += 1
            sure += found[best][5] >= 0.5
            right_status += found[best][4] == door[4]
print(f"{doors} doors: a box at IoU >= 0.3 on {reached_3}, >= 0.5 on {reached_5}; of those, scored >= 0.5:"
      f" {sure}, right status: {right_status}")
