"""Pseudo-labels: a model's confident detections on captures nobody has labelled yet, trained on
beside the labelled captures (self-training).

    pseudo = pseudo_samples(qualified, unlabelled, min_score=recipe.pseudo_min_score)
    student = fine_tune(general, labelled, recipe, workdir, pseudo=pseudo)

A capture becomes a pseudo-labelled sample only when the model is sure of everything it sees
there: every detection scoring at least DOUBT_SCORE scores at least `min_score` as well. A
capture with a detection in between (a door the model half sees) is left out, because training
on it would teach that door as background or as a box the model guessed.

Their statuses are the model's; a recipe with `pseudo_statuses` False (the small one's) trains
the boxes as doors of no status instead (models/classes.py), the statuses left to the labels.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from models.config import ModelError
from models.data import Sample
from models.detector import Detection, Detector

# What a student starts from: the general detector's weights, as its teacher did, or the teacher's.
PSEUDO_STUDENTS = ("general", "teacher")
DOUBT_SCORE = 0.3
PREDICT_BATCH = 8


def check_student(student: str) -> None:
    """ModelError unless `student` (a recipe's `pseudo_student`) is one of PSEUDO_STUDENTS."""
    if student not in PSEUDO_STUDENTS:
        raise ModelError(f"unknown pseudo_student {student!r}; use one of {', '.join(PSEUDO_STUDENTS)}")


def student_start(student: str, general: Detector, teacher: Detector) -> Detector:
    """The detector a student is fine-tuned from, by a recipe's `pseudo_student`: `general`
    (the GD, as its teacher was) or its `teacher`."""
    check_student(student)
    return teacher if student == "teacher" else general


def pseudo_sample(image: "np.ndarray | str", size: tuple[int, int], detections: Sequence[Detection],
                  min_score: float, image_id: "int | str" = 0) -> Sample | None:
    """The sample `detections` make of `image` (`size` = (height, width); boxes clipped to it),
    or None when one of them scores in the doubt band [DOUBT_SCORE, min_score). No detection at
    all makes a door-free sample."""
    if any(DOUBT_SCORE <= d.score < min_score for d in detections):
        return None
    kept = [d for d in detections if d.score >= min_score]
    height, width = size
    boxes = np.array([[np.clip(d.x1, 0, width), np.clip(d.y1, 0, height), np.clip(d.x2, 0, width),
                       np.clip(d.y2, 0, height)] for d in kept], dtype=np.float32).reshape(-1, 4)
    valid = (boxes[:, 2] - boxes[:, 0] >= 2) & (boxes[:, 3] - boxes[:, 1] >= 2)
    labels = np.array([int(d.status) for d in kept], dtype=np.int64)
    return Sample(image, boxes[valid], labels[valid], image_id)


def pseudo_samples(detector: Detector, unlabelled: Sequence[Sample], *, min_score: float) -> list[Sample]:
    """The pseudo-labelled samples `detector` makes of `unlabelled` (their boxes are ignored),
    in their order; the captures it is unsure of are left out (`pseudo_sample`)."""
    out = []
    for start in range(0, len(unlabelled), PREDICT_BATCH):
        chunk = list(unlabelled[start:start + PREDICT_BATCH])
        pixels = [s.rgb() for s in chunk]
        for sample, rgb, doors in zip(chunk, pixels, detector.predict_batch(pixels, DOUBT_SCORE)):
            made = pseudo_sample(sample.image, rgb.shape[:2], doors, min_score, sample.image_id)
            if made is not None:
                out.append(made)
    return out
