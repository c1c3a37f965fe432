"""models.metrics against a second implementation written here from the definitions.

The reference below is deliberately naive: Python loops over images and boxes, written from
the rules in models/metrics.py's docstring and the paper's Section V-B, the way the authors' evaluator is
written (sort, then walk the detections one by one). It shares no code with models.metrics.
Hypothesis draws many small random cases built to hit the edge cases: detections copied from
doors with small offsets (so IoU lands near the threshold), repeated scores (ties), duplicates,
images without doors, wrong statuses, integer and fractional coordinates.
"""
from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from models import metrics

LABELS = (0, 1)


# ---------------------------------------------------------------------------------------------
# The reference, from the definitions


def ref_iou(a, b, paper):
    if paper:
        a = [round(v) for v in a[:4]]
        b = [round(v) for v in b[:4]]
        extra = 1
    else:
        extra = 0
    left, top = max(a[0], b[0]), max(a[1], b[1])
    right, bottom = min(a[2], b[2]), min(a[3], b[3])
    iw, ih = right - left + extra, bottom - top + extra
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    area_a = (a[2] - a[0] + extra) * (a[3] - a[1] + extra)
    area_b = (b[2] - b[0] + extra) * (b[3] - b[1] + extra)
    union = area_a + area_b - inter
    return inter / union if union > 0 else 0.0


def ref_ap(flags, total):
    """Every-point AP, as in Pascal VOC's VOCap and the released code."""
    if total == 0:
        return None
    tp = fp = 0
    recall, precision = [], []
    for flag in flags:
        tp += flag
        fp += not flag
        recall.append(tp / total)
        precision.append(tp / (tp + fp))
    mrec = [0.0] + recall + [1.0]
    mpre = [0.0] + precision + [0.0]
    for i in range(len(mpre) - 1, 0, -1):
        mpre[i - 1] = max(mpre[i - 1], mpre[i])
    ap = 0.0
    for i in range(1, len(mrec)):
        if mrec[i] != mrec[i - 1]:
            ap += (mrec[i] - mrec[i - 1]) * mpre[i]
    return ap


def ref_sorted(predictions):
    """All detections as (image, box) in descending score; Python's sort is stable."""
    flat = [(image, det) for image, dets in predictions.items() for det in dets]
    return sorted(flat, key=lambda item: item[1][5], reverse=True)


def ref_ap_per_label(predictions, ground_truth, mode, iou, rho_c):
    paper = mode == "paper"
    result = {}
    for label in LABELS:
        total = sum(1 for doors in ground_truth.values() for door in doors if door[4] == label)
        used = {image: [False] * len(doors) for image, doors in ground_truth.items()}
        flags = []
        for image, det in ref_sorted(predictions):
            if det[4] != label:
                continue
            doors = ground_truth[image]
            if paper and (det[5] < rho_c or len(doors) == 0):
                continue
            best, best_iou = -1, -math.inf
            for k, door in enumerate(doors):
                if door[4] != label:
                    continue
                value = ref_iou(det, door, paper)
                if value > best_iou:
                    best, best_iou = k, value
            if best >= 0 and best_iou >= iou and not used[image][best]:
                used[image][best] = True
                flags.append(True)
            else:
                flags.append(False)
        result[label] = ref_ap(flags, total)
    return result


def ref_robot(predictions, ground_truth, iou, rho_c):
    gt = sum(len(doors) for doors in ground_truth.values())
    counts = {"tp": 0, "fp": 0, "bfd": 0, "duplicates": 0}
    used = {image: [False] * len(doors) for image, doors in ground_truth.items()}
    for image, det in ref_sorted(predictions):
        if det[5] < rho_c:
            continue
        best, best_iou = -1, -math.inf
        for k, door in enumerate(ground_truth[image]):
            value = ref_iou(det, door, True)
            if value > best_iou:
                best, best_iou = k, value
        if best >= 0 and best_iou > iou:
            if used[image][best]:
                counts["duplicates"] += 1
            else:
                used[image][best] = True
                counts["tp" if ground_truth[image][best][4] == det[4] else "fp"] += 1
        else:
            counts["bfd"] += 1
    counts["gt"] = gt
    return counts


# ---------------------------------------------------------------------------------------------
# Random cases


@st.composite
def boxes(draw):
    integral = draw(st.booleans())
    if integral:
        x1, y1 = draw(st.integers(0, 60)), draw(st.integers(0, 60))
        w, h = draw(st.integers(1, 30)), draw(st.integers(1, 30))
    else:
        x1, y1 = draw(st.floats(0, 60)), draw(st.floats(0, 60))
        w, h = draw(st.floats(0.5, 30)), draw(st.floats(0.5, 30))
    return [x1, y1, x1 + w, y1 + h]


scores = st.sampled_from([0.3, 0.5, 0.74, 0.75, 0.8, 0.9, 1.0]) | st.floats(0.0, 1.0)


@st.composite
def cases(draw):
    ground_truth, predictions = {}, {}
    for image in range(draw(st.integers(1, 5))):
        doors = [tuple(draw(boxes())) + (draw(st.sampled_from(LABELS)),) for _ in range(draw(st.integers(0, 4)))]
        dets = []
        for _ in range(draw(st.integers(0, 7))):
            if doors and draw(st.booleans()):
                # Near a door: a few pixels off, so IoU lands on both sides of the threshold.
                door = doors[draw(st.integers(0, len(doors) - 1))]
                jitter = [draw(st.integers(-5, 5)) for _ in range(4)]
                x1, y1 = door[0] + jitter[0], door[1] + jitter[1]
                x2, y2 = max(x1, door[2] + jitter[2]), max(y1, door[3] + jitter[3])
                box = [x1, y1, x2, y2]
            else:
                box = draw(boxes())
            dets.append(tuple(box) + (draw(st.sampled_from(LABELS)), draw(scores)))
        ground_truth[f"img{image}"] = doors
        if dets or draw(st.booleans()):
            predictions[f"img{image}"] = dets
    return predictions, ground_truth


def close(a, b):
    if a is None or b is None:
        return a is b
    return abs(a - b) <= 1e-9


SETTINGS = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(case=cases(), mode=st.sampled_from(metrics.MODES), iou=st.sampled_from([0.3, 0.5, 0.7]),
       rho_c=st.sampled_from([0.0, 0.5, 0.75, 0.9]))
def test_evaluate_equals_the_reference(case, mode, iou, rho_c):
    predictions, ground_truth = case
    got = metrics.evaluate(predictions, ground_truth, mode=mode, iou=iou, rho_c=rho_c)
    want = ref_ap_per_label(predictions, ground_truth, mode, iou, rho_c)
    assert close(got["ap"]["closed"], want[0]), (got["ap"], want)
    assert close(got["ap"]["open"], want[1]), (got["ap"], want)
    robot = ref_robot(predictions, ground_truth, iou, rho_c)
    for kind in ("tp", "fp", "bfd", "duplicates", "gt"):
        assert got[kind] == robot[kind], (kind, got, robot)
    if robot["gt"]:
        assert close(got["tp_pct"], 100.0 * robot["tp"] / robot["gt"])
        assert close(got["bfd_pct"], 100.0 * robot["bfd"] / robot["gt"])


@SETTINGS
@given(case=cases())
def test_sweep_equals_the_reference_at_every_threshold(case):
    predictions, ground_truth = case
    rows = metrics.sweep(predictions, ground_truth)
    assert [row["rho_c"] for row in rows] == list(metrics.SWEEP_THRESHOLDS)
    for row in rows:
        want = ref_ap_per_label(predictions, ground_truth, "paper", 0.5, row["rho_c"])
        assert close(row["ap"]["closed"], want[0]) and close(row["ap"]["open"], want[1])
        robot = ref_robot(predictions, ground_truth, 0.5, row["rho_c"])
        assert {k: row[k] for k in robot} == robot


@pytest.mark.parametrize("paper", [True, False])
@SETTINGS
@given(a=boxes(), b=boxes())
def test_box_iou_equals_the_reference(paper, a, b):
    import numpy as np

    got = float(metrics.box_iou(np.array(a), np.array(b), paper=paper))
    assert abs(got - ref_iou(a, b, paper)) <= 1e-12
