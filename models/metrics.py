"""Door-status evaluation: AP per status and the paper's robot metrics TP / FP / BFD.

Two AP modes, both named in every report:

- ``paper``: what the authors' released evaluator does. Boxes are rounded to integer pixels and
  IoU uses the +1-pixel convention, area = (x2 - x1 + 1)(y2 - y1 + 1). Only detections with
  score >= rho_c enter the curve, and only those of images that hold at least one door
  ("negative" images are left out of the curves). Detections are stable-sorted by score; each
  is matched to the same-class ground-truth box of largest IoU (first one wins ties): a true
  positive when IoU >= `iou` and that box is still unmatched, else a false positive (no
  fallback to the second-best box). AP is every-point interpolated.
- ``standard``: Pascal VOC 2010+ every-point AP over all detections of all images (no
  confidence cut; a detection in an image without a door of its class is a false positive),
  with the same greedy matching on the boxes as given (continuous IoU, no rounding).

The robot metrics are the same in both modes (the paper's, Section V-B and its released code):
detections with score >= rho_c, by score, each matched to the ground-truth box of largest IoU of
*any* status (paper IoU convention); IoU > `iou` strictly: the first detection on that door is a
TP when its status is right and an FP when wrong (the door is used up either way), later ones
are duplicates and left out; IoU <= `iou`, or no door in the image: a background false
detection (BFD). Percentages are of the number of ground-truth doors, as in the paper.

Inputs are plain Python:
    predictions:  {image_id: [(x1, y1, x2, y2, label, score), ...]}
    ground_truth: {image_id: [(x1, y1, x2, y2, label), ...]}   (every evaluated image, [] if none)
with label 0 = closed, 1 = open. Ties in score keep the order of `predictions` (dict order, then
list order), as the released code's stable sort does.

Everything is computed with numpy over all detections at once; a confidence sweep reuses one
matching, because the detections with score >= t are a prefix of the score order and greedy
matching of a prefix is the prefix of the matching.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from models.classes import STATUSES
from models.config import ModelError
from vocabulary import IOU, MODES, RHO_C  # noqa: F401  (the two AP modes above; the defaults)

SWEEP_THRESHOLDS = tuple(round(0.05 * k, 2) for k in range(1, 20))  # 0.05 ... 0.95


# ---------------------------------------------------------------------------------------------
# Input: dicts of tuples -> flat arrays


@dataclass(frozen=True)
class _Flat:
    """All detections and ground truth as arrays (D detections, I images, G = most doors per image).

    det_image [D] int index into images; det_box [D, 4] float64 xyxy; det_label [D] int;
    det_score [D] float64, all in the stable score order (highest first).
    gt_box [I, G, 4] float64; gt_label [I, G] int, -1 for padding; gt_count [I].
    """

    det_image: np.ndarray
    det_box: np.ndarray
    det_label: np.ndarray
    det_score: np.ndarray
    gt_box: np.ndarray
    gt_label: np.ndarray
    gt_count: np.ndarray

    @property
    def positive(self) -> np.ndarray:
        """[D] bool: the detection's image holds at least one door."""
        return self.gt_count[self.det_image] > 0


_SHAPES = {6: "(x1, y1, x2, y2, label, score)", 5: "(x1, y1, x2, y2, label)"}


def _table(mapping: Mapping[Any, Any], images: Sequence[Any], width: int,
           name: str) -> tuple[np.ndarray, np.ndarray]:
    """{image: [tuple of `width` numbers]} -> ([N, width] float64, [N] image index), validated.

    One numpy conversion for everything; only when it fails (or a value is out of range) do we
    walk the rows, to name the first bad one.
    """
    lists = [mapping[image] for image in images]
    for image, entries in zip(images, lists):
        if not isinstance(entries, (list, tuple, np.ndarray)):
            raise ModelError(f"{name}[{image!r}] must be a list of tuples, got {type(entries).__name__}")
    lengths = np.array([len(entries) for entries in lists], dtype=np.int64)
    rows = [row for entries in lists for row in entries]
    try:
        table = np.asarray(rows, dtype=np.float64).reshape(len(rows), width)
    except (TypeError, ValueError):
        table = None
    if table is None or (len(rows) and table.shape[1] != width):
        for image, entries in zip(images, lists):
            for k, row in enumerate(entries):
                try:
                    ok = len(row) == width and bool([float(v) for v in row])
                except (TypeError, ValueError):
                    ok = False
                if not ok:
                    raise ModelError(f"{name}[{image!r}][{k}] is {row!r}; "
                                     f"each entry is {_SHAPES[width]} of numbers")
        raise ModelError(f"{name} holds entries that are not {_SHAPES[width]} of numbers")
    return table, np.repeat(np.arange(len(images)), lengths)


def _first_bad(bad: np.ndarray, image_index: np.ndarray, images: Sequence[Any],
               mapping: Mapping[Any, Any], name: str) -> str:
    """Name the first row flagged in `bad`: "name[image][k] is (...)"."""
    row = int(np.flatnonzero(bad)[0])
    image = images[image_index[row]]
    k = row - int(np.flatnonzero(image_index == image_index[row])[0])
    return f"{name}[{image!r}][{k}] is {tuple(mapping[image][k])!r}"


def _check_rows(table: np.ndarray, image_index: np.ndarray, images: Sequence[Any],
                mapping: Mapping[Any, Any], name: str, strict_box: bool) -> None:
    """Refuse non-finite values, inverted boxes, labels other than 0 / 1, scores outside [0, 1]."""
    def fail(bad: np.ndarray, why: str) -> None:
        if bad.any():
            raise ModelError(f"{_first_bad(bad, image_index, images, mapping, name)}; {why}")

    fail(~np.isfinite(table).all(axis=1), "boxes, labels and scores must be finite numbers")
    x1, y1, x2, y2, label = table[:, :5].T
    if strict_box:
        fail((x1 >= x2) | (y1 >= y2), "a door box needs x1 < x2 and y1 < y2")
    else:
        fail((x1 > x2) | (y1 > y2), "a detected box needs x1 <= x2 and y1 <= y2")
    fail((label != 0) & (label != 1), "labels are 0 (closed) or 1 (open)")
    if table.shape[1] == 6:
        fail((table[:, 5] < 0) | (table[:, 5] > 1), "scores are probabilities in [0, 1]")


def _flatten(predictions: Mapping[Any, Any], ground_truth: Mapping[Any, Any]) -> _Flat:
    if not isinstance(predictions, Mapping) or not isinstance(ground_truth, Mapping):
        raise ModelError("predictions and ground_truth must be dicts {image_id: [boxes]}")
    unknown = [image for image in predictions if image not in ground_truth]
    if unknown:
        raise ModelError(
            f"predictions for image {unknown[0]!r} which has no ground-truth entry; "
            "give every evaluated image a ground_truth entry ([] for an image without doors)"
        )
    images = list(ground_truth)
    gt, gt_image = _table(ground_truth, images, 5, "ground_truth")
    _check_rows(gt, gt_image, images, ground_truth, "ground_truth", strict_box=True)
    counts = np.bincount(gt_image, minlength=len(images))
    most = int(counts.max(initial=0))
    # Slot of each door within its image: its position in that image's list.
    starts = np.concatenate(([0], np.cumsum(counts)[:-1])) if len(images) else np.zeros(0, np.int64)
    slot = np.arange(len(gt)) - starts[gt_image]
    gt_box = np.zeros((len(images), most, 4))
    gt_label = np.full((len(images), most), -1, dtype=np.int64)
    gt_box[gt_image, slot] = gt[:, :4]
    gt_label[gt_image, slot] = gt[:, 4].astype(np.int64)

    # Predictions in their own dict order: that order breaks score ties.
    predicted = list(predictions)
    det, det_predicted = _table(predictions, predicted, 6, "predictions")
    _check_rows(det, det_predicted, predicted, predictions, "predictions", strict_box=False)
    index = {image: i for i, image in enumerate(images)}
    to_image = np.array([index[image] for image in predicted], dtype=np.int64)
    det_image = to_image[det_predicted] if len(det) else np.zeros(0, dtype=np.int64)
    order = np.argsort(-det[:, 5], kind="stable")
    return _Flat(
        det_image=det_image[order],
        det_box=det[order, :4],
        det_label=det[order, 4].astype(np.int64),
        det_score=det[order, 5],
        gt_box=gt_box,
        gt_label=gt_label,
        gt_count=counts,
    )


# ---------------------------------------------------------------------------------------------
# IoU and greedy matching


def box_iou(boxes1: np.ndarray, boxes2: np.ndarray, *, paper: bool) -> np.ndarray:
    """IoU of broadcastable [..., 4] xyxy boxes -> [...].

    paper=True: integer-rounded boxes (round half to even, as Python's round) and the +1-pixel
    convention of the released code; paper=False: continuous boxes, area = (x2 - x1)(y2 - y1).
    """
    if paper:
        boxes1, boxes2 = np.rint(boxes1), np.rint(boxes2)
    pad = 1.0 if paper else 0.0
    width = np.minimum(boxes1[..., 2], boxes2[..., 2]) - np.maximum(boxes1[..., 0], boxes2[..., 0]) + pad
    height = np.minimum(boxes1[..., 3], boxes2[..., 3]) - np.maximum(boxes1[..., 1], boxes2[..., 1]) + pad
    inter = np.clip(width, 0, None) * np.clip(height, 0, None)
    area1 = (boxes1[..., 2] - boxes1[..., 0] + pad) * (boxes1[..., 3] - boxes1[..., 1] + pad)
    area2 = (boxes2[..., 2] - boxes2[..., 0] + pad) * (boxes2[..., 3] - boxes2[..., 1] + pad)
    union = area1 + area2 - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        # A zero-area detection on a zero-area door cannot happen (doors have x1 < x2), but a
        # zero union would be 0/0: count it as no overlap rather than NaN.
        return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


@dataclass(frozen=True)
class _Match:
    """Greedy matching of score-ordered detections. All [D].

    door: index of the door each detection is matched to (into gt_box[image]), -1 if none;
    hit: its IoU passed the threshold; first: it is the first hit on that door.
    """

    door: np.ndarray
    hit: np.ndarray
    first: np.ndarray


def _match(flat: _Flat, *, same_status: bool, paper: bool, iou: float, strict: bool) -> _Match:
    """Each detection takes the door of largest IoU (first on ties) and keeps it only if it is the
    first to reach the threshold there; later ones lose it (no fallback to another door)."""
    count = len(flat.det_score)
    if count == 0 or flat.gt_box.shape[1] == 0:
        nothing = np.zeros(count, dtype=bool)
        return _Match(np.full(count, -1, dtype=np.int64), nothing, nothing.copy())
    doors = flat.gt_box[flat.det_image]                       # [D, G, 4]
    labels = flat.gt_label[flat.det_image]                    # [D, G]
    allowed = labels == flat.det_label[:, None] if same_status else labels >= 0
    overlap = np.where(allowed, box_iou(flat.det_box[:, None, :], doors, paper=paper), -np.inf)
    door = overlap.argmax(axis=1)                             # first maximum wins ties
    best = overlap[np.arange(count), door]
    hit = best > iou if strict else best >= iou
    door = np.where(np.isfinite(best), door, -1)
    first = np.zeros(count, dtype=bool)
    hits = np.flatnonzero(hit)
    key = flat.det_image[hits] * flat.gt_box.shape[1] + door[hits]
    _, first_of_key = np.unique(key, return_index=True)      # index of each door's first hit
    first[hits[first_of_key]] = True
    return _Match(door, hit, first)


# ---------------------------------------------------------------------------------------------
# AP


def average_precision(tp: np.ndarray, n_gt: int) -> float | None:
    """Every-point interpolated AP of score-ordered [N] TP flags (else FP) against n_gt doors.

    Sentinels recall 0 / 1 with precision 0 / 0, the precision envelope made monotone from the
    right, AP = sum of recall steps times the envelope (Pascal VOC 2010+, the released code).
    None when there is no door of the class (AP is undefined).
    """
    if n_gt == 0:
        return None
    tp = np.asarray(tp, dtype=bool)
    if tp.size == 0:
        return 0.0
    true = np.cumsum(tp)
    recall = true / n_gt
    precision = true / np.arange(1, tp.size + 1)
    recall = np.concatenate(([0.0], recall, [1.0]))
    precision = np.concatenate(([0.0], precision, [0.0]))
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    steps = np.flatnonzero(recall[1:] != recall[:-1]) + 1
    return float(np.sum((recall[steps] - recall[steps - 1]) * envelope[steps]))


class _Curves:
    """One matching for the AP of every status, and the AP at any confidence cut from it."""

    def __init__(self, flat: _Flat, mode: str, iou: float):
        self.flat = flat
        # Paper mode leaves negative images out of the curves; standard mode keeps them.
        self.kept = flat.positive if mode == "paper" else np.ones(len(flat.det_score), dtype=bool)
        match = _match(flat, same_status=True, paper=(mode == "paper"), iou=iou, strict=False)
        self.tp = match.hit & match.first
        self.gt = [int((flat.gt_label == label).sum()) for label in range(len(STATUSES))]

    def at(self, rho_c: float | None) -> dict[str, dict[str, Any]]:
        """Per status: AP, doors, detections in the curve, TP, FP; rho_c None = no cut."""
        cut = self.kept if rho_c is None else self.kept & (self.flat.det_score >= rho_c)
        out = {}
        for label, name in enumerate(STATUSES):
            chosen = cut & (self.flat.det_label == label)
            tp = self.tp[chosen]
            out[name] = {
                "ap": average_precision(tp, self.gt[label]),
                "gt": self.gt[label],
                "detections": int(chosen.sum()),
                "tp": int(tp.sum()),
                "fp": int((~tp).sum()),
            }
        return out

    def curve(self, label: int, rho_c: float | None) -> dict[str, list[float]]:
        """Raw precision / recall after each detection of `label` in score order, and its score."""
        cut = self.kept if rho_c is None else self.kept & (self.flat.det_score >= rho_c)
        chosen = cut & (self.flat.det_label == label)
        true = np.cumsum(self.tp[chosen])
        total = self.gt[label]
        return {
            "score": self.flat.det_score[chosen].tolist(),
            "precision": (true / np.arange(1, len(true) + 1)).tolist(),
            "recall": (true / total).tolist() if total else [],
        }


# ---------------------------------------------------------------------------------------------
# TP / FP / BFD


class _RobotCounts:
    """The paper's TP / FP / BFD for every confidence cut, as prefix sums over the score order."""

    def __init__(self, flat: _Flat, iou: float):
        self.flat = flat
        match = _match(flat, same_status=False, paper=True, iou=iou, strict=True)
        right = np.zeros(len(flat.det_score), dtype=bool)
        matched = match.door >= 0
        right[matched] = (
            flat.gt_label[flat.det_image[matched], match.door[matched]] == flat.det_label[matched]
        )
        self.kinds = {
            "tp": match.hit & match.first & right,
            "fp": match.hit & match.first & ~right,
            "duplicates": match.hit & ~match.first,
            "bfd": ~match.hit,
        }
        self.gt = int(flat.gt_count.sum())
        # Detections are in descending score order, so "score >= t" is a prefix.
        self.ascending = flat.det_score[::-1]

    def at(self, rho_c: float) -> dict[str, Any]:
        n = len(self.ascending) - int(np.searchsorted(self.ascending, rho_c, side="left"))
        counts: dict[str, Any] = {kind: int(flags[:n].sum()) for kind, flags in self.kinds.items()}
        counts["gt"] = self.gt
        counts["detections"] = n
        for kind in ("tp", "fp", "bfd"):
            counts[f"{kind}_pct"] = 100.0 * counts[kind] / self.gt if self.gt else None
        return counts


# ---------------------------------------------------------------------------------------------
# Public API


def _check(mode: str, iou: float, rho_c: float) -> None:
    if mode not in MODES:
        raise ModelError(f"unknown evaluation mode {mode!r}; use 'paper' or 'standard'")
    if not (isinstance(iou, (int, float)) and 0.0 < iou <= 1.0):
        raise ModelError(f"iou threshold {iou!r} is outside (0, 1]; the paper uses 0.5")
    if not (isinstance(rho_c, (int, float)) and 0.0 <= rho_c <= 1.0):
        raise ModelError(f"confidence threshold rho_c {rho_c!r} is outside [0, 1]; the paper uses {RHO_C}")


def _mean(values: Iterable[float | None]) -> float | None:
    defined = [v for v in values if v is not None]
    return sum(defined) / len(defined) if defined else None


def evaluate(
    predictions: Mapping[Any, Any],
    ground_truth: Mapping[Any, Any],
    mode: str = "paper",
    iou: float = IOU,
    rho_c: float = RHO_C,
) -> dict[str, Any]:
    """AP per status in `mode` plus the robot metrics at rho_c (see the module docstring).

    Returns {"mode", "iou", "rho_c", "ap": {"closed", "open"} (0..1, None for a status with no
    door), "map", "classes": {status: {"ap", "gt", "detections", "tp", "fp"}} (the curve's
    counts), "gt", "tp", "fp", "bfd", "duplicates", "detections" (score >= rho_c), "tp_pct",
    "fp_pct", "bfd_pct" (0..100 of gt), "images", "negative_images"}.
    """
    _check(mode, iou, rho_c)
    flat = _flatten(predictions, ground_truth)
    classes = _Curves(flat, mode, iou).at(rho_c if mode == "paper" else None)
    ap = {name: classes[name]["ap"] for name in STATUSES}
    return {
        "mode": mode,
        "iou": float(iou),
        "rho_c": float(rho_c),
        "ap": ap,
        "map": _mean(ap.values()),
        "classes": classes,
        **_RobotCounts(flat, iou).at(rho_c),
        "images": int(len(flat.gt_count)),
        "negative_images": int((flat.gt_count == 0).sum()),
    }


def curves(
    predictions: Mapping[Any, Any],
    ground_truth: Mapping[Any, Any],
    mode: str = "paper",
    iou: float = IOU,
    rho_c: float = RHO_C,
) -> dict[str, dict[str, list[float]]]:
    """The precision / recall curve behind each status's AP, for plots and other interpolations.

    {status: {"score", "precision", "recall"}}: one point per detection of the curve, in score
    order, before interpolation ("recall" is [] for a status without doors).
    """
    _check(mode, iou, rho_c)
    found = _Curves(_flatten(predictions, ground_truth), mode, iou)
    return {name: found.curve(label, rho_c if mode == "paper" else None) for label, name in enumerate(STATUSES)}


def sweep(
    predictions: Mapping[Any, Any],
    ground_truth: Mapping[Any, Any],
    iou: float = IOU,
    thresholds: Sequence[float] = SWEEP_THRESHOLDS,
) -> list[dict[str, Any]]:
    """TP / FP / BFD (counts and % of GT) and the paper-mode AP per status at each rho_c.

    The paper's Fig. 7 (TP%, FP%, BFD% of QD25 for rising rho_c). One matching serves all
    thresholds. Returns [{"rho_c", "ap": {"closed", "open"}, "tp", "fp", "bfd", "duplicates",
    "gt", "detections", "tp_pct", "fp_pct", "bfd_pct"}, ...] in the order of `thresholds`.
    """
    for rho_c in thresholds:
        _check("paper", iou, rho_c)
    flat = _flatten(predictions, ground_truth)
    curves, counts = _Curves(flat, "paper", iou), _RobotCounts(flat, iou)
    rows = []
    for rho_c in thresholds:
        classes = curves.at(rho_c)
        rows.append({
            "rho_c": float(rho_c),
            "ap": {name: classes[name]["ap"] for name in STATUSES},
            **counts.at(rho_c),
        })
    return rows
