"""Pseudo-labels: which detections become training boxes, and fine-tuning with them beside the
labelled captures."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from models import Detector
from models.detector import Detection
from models.protocol import fine_tune
from models.pseudo_labels import DOUBT_SCORE, pseudo_sample, pseudo_samples
from tests.test_protocol import TINY, tiny_general, weights
from tests.test_train import scene

torch.set_num_threads(1)

IMAGE = np.zeros((96, 128, 3), np.uint8)


def door(score: float, status: int = 0, x1: float = 10, x2: float = 40) -> Detection:
    return Detection(x1, 5, x2, 90, status, score)


def test_confident_detections_become_boxes_with_their_status_clipped_to_the_image():
    made = pseudo_sample(IMAGE, (96, 128), [door(0.95, 1, x1=-6, x2=30), door(0.8, 0, x1=60, x2=140),
                                            door(0.1)], 0.7, "c7")
    assert made.image_id == "c7" and made.image is IMAGE
    assert made.boxes.tolist() == [[0, 5, 30, 90], [60, 5, 128, 90]]
    assert made.labels.tolist() == [1, 0]            # each box keeps the status the model gave it


def test_a_capture_with_a_doubtful_detection_is_left_out():
    assert pseudo_sample(IMAGE, (96, 128), [door(0.95), door(DOUBT_SCORE)], 0.7) is None
    assert pseudo_sample(IMAGE, (96, 128), [door(0.69)], 0.7) is None
    # Below the doubt band a detection is noise: the capture is a door-free sample.
    empty = pseudo_sample(IMAGE, (96, 128), [door(DOUBT_SCORE - 0.01)], 0.7)
    assert empty.boxes.shape == (0, 4) and empty.labels.shape == (0,)


def test_a_box_thinner_than_two_pixels_after_clipping_is_dropped():
    made = pseudo_sample(IMAGE, (96, 128), [door(0.9, x1=127, x2=200), door(0.9)], 0.7)
    assert made.boxes.tolist() == [[10, 5, 40, 90]]


@pytest.mark.parametrize("min_score", [0.0, 0.45, 1.01])
def test_pseudo_samples_are_the_rule_applied_to_the_detectors_own_predictions(min_score):
    detector, images = tiny_general(seed=3), [scene(40 + i) for i in range(5)]
    predicted = detector.predict_batch([s.rgb() for s in images], DOUBT_SCORE)
    expected = [pseudo_sample(s.image, s.rgb().shape[:2], found, min_score, s.image_id)
                for s, found in zip(images, predicted)]
    expected = [e for e in expected if e is not None]
    made = pseudo_samples(detector, images, min_score=min_score)
    assert [m.image_id for m in made] == [e.image_id for e in expected]
    assert all(np.array_equal(m.boxes, e.boxes) and np.array_equal(m.labels, e.labels)
               for m, e in zip(made, expected))
    # The labelled boxes of the input play no part: only the model's detections do.
    assert all(not np.array_equal(m.boxes, s.boxes) for m, s in zip(made, images) if len(s.boxes))


def test_fine_tuning_takes_the_pseudo_labels_at_their_share_of_every_batch(tmp_path):
    general, labelled = tiny_general(), [scene(i) for i in range(4)]
    pseudo = [scene(20 + i) for i in range(3)]
    recipe = TINY.with_(batch_size=4, pseudo_share=0.5)
    steps = []
    with_pseudo = fine_tune(general, labelled, recipe, tmp_path / "a", pseudo=pseudo,
                            callback=lambda p: steps.append(p.step) if not p.epoch_done else None)
    assert steps == [1, 2]                       # two labelled captures a batch: still one pass over them
    assert with_pseudo.meta["pseudo_images"] == 3 and with_pseudo.meta["recipe"]["real_share"] == 0.5
    assert "real_images" not in with_pseudo.meta
    alone = fine_tune(general, labelled, recipe, tmp_path / "b")
    assert not all(torch.equal(a, b) for a, b in zip(weights(with_pseudo), weights(alone)))
    # With pseudo_share 0 pseudo-labels given are not used.
    off = fine_tune(general, labelled, TINY.with_(batch_size=4, pseudo_share=0.0), tmp_path / "c", pseudo=pseudo)
    plain = fine_tune(general, labelled, TINY.with_(batch_size=4), tmp_path / "d")
    assert all(torch.equal(a, b) for a, b in zip(weights(off), weights(plain)))


@pytest.mark.parametrize("rounds, ends", [
    (1, [("teacher", 0.167), ("teacher", 0.333), ("student", 0.667), ("student", 1.0)]),
    (2, [("teacher", 0.1), ("teacher", 0.2), ("student", 0.4), ("student", 0.6), ("student2", 0.8),
         ("student2", 1.0)]),
])
def test_self_training_reports_one_progress_bar_over_teacher_and_students(tmp_path, rounds, ends):
    from app.job_compute import TRAINING_SHARE, qualify_samples

    labelled, others, test = [scene(i) for i in range(4)], [scene(20 + i) for i in range(4)], [scene(30)]
    recipe = TINY.with_(epochs=2, batch_size=2, pseudo_share=0.5, pseudo_min_score=0.0, pseudo_rounds=rounds)
    steps = []
    detector, evaluation = qualify_samples(tiny_general(), labelled, test, recipe, tmp_path, seed=0, threads=1,
                                           report=steps.append, unlabelled=others)
    training = [s for s in steps if s.epoch is not None]
    fractions = [s.fraction for s in training]
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(TRAINING_SHARE)
    # The teacher's 2 epochs take 2 steps each, every student's 4 (half of each batch is pseudo-labels).
    assert [(s.checkpoint, round(s.fraction / TRAINING_SHARE, 3)) for s in training if s.checkpointed] == [
        (f"{folder}/last.pt", at) for folder, at in ends]
    assert all((tmp_path / folder / "last.pt").is_file() for folder, _ in ends)
    assert detector.meta["pseudo_images"] == detector.meta["unlabelled_images"] == 4
    assert evaluation["images"] == 1
