"""A short real training of the small from-scratch recipe leaves DETR's plateau.

On the plateau every query predicts the average box and the held-out loss stalls. Here the
default small recipe (at a reduced input size, so it takes a minute or two on 2 cores) must
make the held-out loss fall and put the top detections on the doors, far from the average box.
"""
from __future__ import annotations

import numpy as np
import pytest
import torch

from models import Detector
from models.box_ops import box_iou
from models.criterion import build_criterion
from models.recipes import general_recipe
from models.train import train, validate
from tests.test_train import scene

torch.set_num_threads(1)
pytestmark = pytest.mark.slow


def top_iou(detector: Detector, samples) -> float:
    """Mean over doors of the best IoU among the top-k detections (k = number of doors)."""
    ious = []
    for sample in samples:
        found = detector.predict(sample.image)[: len(sample.boxes)]
        predicted = torch.tensor([[d.x1, d.y1, d.x2, d.y2] for d in found])
        ious += box_iou(torch.as_tensor(sample.boxes), predicted)[0].max(1).values.tolist()
    return float(np.mean(ious))


def test_small_recipe_moves_detections_from_the_average_box_to_the_doors(tmp_path):
    train_set = [scene(s) for s in range(100, 104)]
    held_out = [scene(s) for s in range(200, 204)]
    detector = Detector.build(Detector.build("small").config.with_(input_short=96, input_max=128), seed=0)
    recipe = general_recipe("small").with_(epochs=10, batch_size=4, warmup_steps=10, p_augment=0.0,
                                           p_crop=0.0, p_camera=0.0,
                                           scales=(96,), max_size=128)
    criterion = build_criterion(2, detector.config.num_queries)
    before = validate(detector, held_out, criterion, 4)["loss"]

    train(detector, train_set * 10, recipe, workdir=tmp_path, seed=0)  # 100 optimizer steps

    after = validate(detector, held_out, criterion, 4)["loss"]
    assert after < 0.8 * before, (before, after)
    doors = np.concatenate([s.boxes for s in train_set])
    average_box = torch.tensor(doors.mean(0, keepdims=True))
    plateau = float(box_iou(torch.tensor(doors), average_box)[0].mean())
    reached = top_iou(detector, train_set)
    assert reached > 0.5 and reached > plateau + 0.3, (reached, plateau)
    found = [detector.predict(s.image)[: len(s.labels)] for s in train_set]
    statuses = np.mean([d.status == l for f, s in zip(found, train_set) for d, l in zip(f, s.labels)])
    assert statuses >= 0.5
