"""Pseudo-labels: a model's confident detections on captures nobody has labelled yet, trained on
beside the labelled captures (self-training).

    pseudo = pseudo_samples(qualified, unlabelled, min_score=recipe.pseudo_min_score, rule=recipe.pseudo_rule)
    student = fine_tune(general, labelled, recipe, workdir, pseudo=pseudo)

A capture becomes a pseudo-labelled sample only when the model is sure of everything it sees
there: every detection scoring at least DOUBT_SCORE scores at least `min_score` as well. A
capture with a detection in between (a door the model half sees) is left out, because training
on it would teach that door as background or as a box the model guessed.

Their statuses are the model's; a recipe with `pseudo_statuses` False (the small one's) trains
the boxes as doors of no status instead (models/classes.py), the statuses left to the labels.

The recipe's `pseudo_rule` says what the model's detections of a capture are taken to be:
- "confident": as they are;
- "distinct": without DETR's duplicates (a second, weaker box on a door already found is
  dropped, whatever its status), which would otherwise be trained as a second door;
- "mirrored": the distinct doors the capture and its mirror image agree on: a door found in
  both (same status, IoU >= AGREE_IOU) gets the mean of its two boxes and scores; a door that
  one view misses is doubtful, whatever its score in the other.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from models.config import ModelError
from models.data import Sample
from models.detector import Detection, Detector
from models.metrics import box_iou

PSEUDO_RULES = ("confident", "distinct", "mirrored")
# What a student starts from: the general detector's weights, as its teacher did, or the teacher's.
PSEUDO_STUDENTS = ("general", "teacher")
DOUBT_SCORE = 0.3
DUPLICATE_IOU = 0.7  # a weaker box this far over a stronger one is the same door found twice
AGREE_IOU = 0.5      # a door's boxes in the capture and in its mirror image
PREDICT_BATCH = 8


def _ious(a: Sequence[Detection], b: Sequence[Detection]) -> np.ndarray:
    """[len(a), len(b)] IoU of two lists of detections (continuous boxes)."""
    def boxes(ds):
        return np.array([[d.x1, d.y1, d.x2, d.y2] for d in ds], dtype=np.float64).reshape(-1, 4)
    return box_iou(boxes(a)[:, None], boxes(b)[None], paper=False)


def distinct(detections: Sequence[Detection]) -> list[Detection]:
    """`detections` by score without the duplicates: a box overlapping a stronger kept one by
    DUPLICATE_IOU or more, whatever its status (one door has one status), is dropped."""
    ranked = sorted(detections, key=lambda d: -d.score)
    overlap = _ious(ranked, ranked)
    kept: list[int] = []
    for i in range(len(ranked)):
        if all(overlap[i, k] < DUPLICATE_IOU for k in kept):
            kept.append(i)
    return [ranked[i] for i in kept]


def unmirrored(detections: Sequence[Detection], width: int) -> list[Detection]:
    """Detections of the mirrored image, in the coordinates of the image itself."""
    return [replace(d, x1=width - d.x2, x2=width - d.x1) for d in detections]


def agreed(plain: Sequence[Detection], mirror: Sequence[Detection]) -> list[Detection]:
    """The doors of a capture as its two views see them (`mirror` already unmirrored): a door in
    both (same status, IoU >= AGREE_IOU, best pairs first) gets the mean box and score; a door in
    one view only scores DOUBT_SCORE at most (doubtful: one view missed it)."""
    plain, mirror = distinct(plain), distinct(mirror)
    overlap = _ious(plain, mirror)
    pairs = sorted(((overlap[i, j], i, j) for i in range(len(plain)) for j in range(len(mirror))
                    if overlap[i, j] >= AGREE_IOU and plain[i].status == mirror[j].status), reverse=True)
    out, used_plain, used_mirror = [], set(), set()
    for _, i, j in pairs:
        if i in used_plain or j in used_mirror:
            continue
        used_plain.add(i)
        used_mirror.add(j)
        a, b = plain[i], mirror[j]
        out.append(Detection((a.x1 + b.x1) / 2, (a.y1 + b.y1) / 2, (a.x2 + b.x2) / 2, (a.y2 + b.y2) / 2,
                             a.status, (a.score + b.score) / 2))
    alone = [d for i, d in enumerate(plain) if i not in used_plain] + \
            [d for j, d in enumerate(mirror) if j not in used_mirror]
    return out + [replace(d, score=min(d.score, DOUBT_SCORE)) for d in alone]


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


def pseudo_samples(detector: Detector, unlabelled: Sequence[Sample], *, min_score: float,
                   rule: str = "confident") -> list[Sample]:
    """The pseudo-labelled samples `detector` makes of `unlabelled` (their boxes are ignored),
    in their order, its detections taken by `rule` (one of PSEUDO_RULES); the captures it is
    unsure of are left out (`pseudo_sample`)."""
    if rule not in PSEUDO_RULES:
        raise ModelError(f"unknown pseudo_rule {rule!r}; use one of {', '.join(PSEUDO_RULES)}")
    out = []
    for start in range(0, len(unlabelled), PREDICT_BATCH):
        chunk = list(unlabelled[start:start + PREDICT_BATCH])
        pixels = [s.rgb() for s in chunk]
        found = detector.predict_batch(pixels, DOUBT_SCORE)
        if rule == "distinct":
            found = [distinct(f) for f in found]
        elif rule == "mirrored":
            flipped = detector.predict_batch([np.ascontiguousarray(p[:, ::-1]) for p in pixels], DOUBT_SCORE)
            found = [agreed(f, unmirrored(m, p.shape[1])) for f, m, p in zip(found, flipped, pixels)]
        for sample, rgb, doors in zip(chunk, pixels, found):
            made = pseudo_sample(sample.image, rgb.shape[:2], doors, min_score, sample.image_id)
            if made is not None:
                out.append(made)
    return out
