"""models.metrics on hand-made cases whose answers are worked out in the comments."""
from __future__ import annotations

import json

import numpy as np
import pytest

from models import metrics
from models.config import ModelError

CLOSED, OPEN = 0, 1
DOOR = (10, 10, 49, 89)           # 40 x 80 pixels with the +1 convention
OTHER = (100, 10, 139, 89)


def test_perfect_detections_give_ap_one_and_all_tp():
    gt = {"a": [DOOR + (CLOSED,), OTHER + (OPEN,)]}
    pred = {"a": [DOOR + (CLOSED, 0.9), OTHER + (OPEN, 0.8)]}
    for mode in metrics.MODES:
        out = metrics.evaluate(pred, gt, mode=mode)
        assert out["ap"] == {"closed": 1.0, "open": 1.0}
        assert (out["tp"], out["fp"], out["bfd"], out["gt"]) == (1 + 1, 0, 0, 2)
        assert out["tp_pct"] == 100.0
    json.dumps(out)  # the result is plain JSON


def test_score_ties_keep_the_given_order():
    # One door, two detections with the same score: a miss and a hit. Taken in the given
    # order the miss comes first: precision 0 then 1/2 at recall 1 -> AP 0.5. Swapped: 1.0.
    gt = {"a": [DOOR + (CLOSED,)]}
    miss, hit = OTHER + (CLOSED, 0.9), DOOR + (CLOSED, 0.9)
    assert metrics.evaluate({"a": [miss, hit]}, gt)["ap"]["closed"] == 0.5
    assert metrics.evaluate({"a": [hit, miss]}, gt)["ap"]["closed"] == 1.0
    # Across images the dict order decides.
    gt2 = {"a": [DOOR + (CLOSED,)], "b": [DOOR + (CLOSED,)]}
    first_miss = {"b": [miss], "a": [hit]}
    # b's miss first: P = 0 at R 0, then 1/2 at R 1/2 -> AP = 0.5 * 0.5.
    assert metrics.evaluate(first_miss, gt2)["ap"]["closed"] == 0.25


def test_duplicates_are_false_positives_for_ap_but_left_out_of_robot_metrics():
    gt = {"a": [DOOR + (OPEN,)]}
    pred = {"a": [DOOR + (OPEN, 0.95), (11, 10, 49, 89, OPEN, 0.9), (10, 11, 49, 89, OPEN, 0.85)]}
    out = metrics.evaluate(pred, gt)
    # TP, FP, FP: the envelope is 1 up to recall 1 -> AP 1 (late FPs do not lower it) ...
    assert out["ap"]["open"] == 1.0
    assert out["classes"]["open"]["fp"] == 2
    # ... and the robot metrics leave the two duplicates out.
    assert (out["tp"], out["fp"], out["bfd"], out["duplicates"]) == (1, 0, 0, 2)
    # A miss scoring above all of them: FP, TP, FP, FP.
    early_fp = {"a": [OTHER + (OPEN, 0.99)] + pred["a"]}
    # P = 1/2 at R = 1 -> AP 0.5; the robot sees one BFD.
    out = metrics.evaluate(early_fp, gt)
    assert out["ap"]["open"] == 0.5
    assert (out["tp"], out["bfd"], out["duplicates"]) == (1, 1, 2)


def test_negative_images_are_out_of_the_paper_curves_and_fp_in_standard():
    gt = {"doors": [DOOR + (CLOSED,)], "empty": []}
    pred = {"doors": [DOOR + (CLOSED, 0.8)], "empty": [DOOR + (CLOSED, 0.99)]}
    paper = metrics.evaluate(pred, gt, mode="paper")
    assert paper["ap"]["closed"] == 1.0
    assert paper["classes"]["closed"]["detections"] == 1
    # Standard: FP (0.99) first, then TP: P = 1/2 at R = 1 -> 0.5.
    standard = metrics.evaluate(pred, gt, mode="standard")
    assert standard["ap"]["closed"] == 0.5
    # A detection in an image without doors is a background false detection in both modes.
    assert paper["bfd"] == standard["bfd"] == 1
    assert paper["negative_images"] == 1 and paper["images"] == 2


def test_wrong_status_on_a_matched_door():
    # An "open" box exactly on a closed door: for AP it is an open FP (no open door there) and
    # the closed door is missed; for the robot it is an FP (the door is found, its status wrong).
    gt = {"a": [DOOR + (CLOSED,), OTHER + (OPEN,)]}
    pred = {"a": [DOOR + (OPEN, 0.9), OTHER + (OPEN, 0.8)]}
    out = metrics.evaluate(pred, gt)
    assert out["ap"]["closed"] == 0.0
    # Open: FP then TP -> P = 1/2 at R = 1 -> 0.5.
    assert out["ap"]["open"] == 0.5
    assert (out["tp"], out["fp"], out["bfd"]) == (1, 1, 0)
    assert out["fp_pct"] == 50.0


def test_no_fallback_to_the_second_best_door():
    # Two overlapping closed doors; both detections overlap door A most. The first takes A,
    # the second is an FP even though its IoU with B passes 0.5 (pycocotools would give it B).
    a, b = (0, 0, 99, 99), (20, 0, 119, 99)
    det = (10, 0, 104, 99)
    assert metrics.box_iou(np.array(det), np.array(a), paper=True) > metrics.box_iou(
        np.array(det), np.array(b), paper=True) > 0.5
    gt = {"x": [a + (CLOSED,), b + (CLOSED,)]}
    pred = {"x": [a + (CLOSED, 0.9), det + (CLOSED, 0.8)]}
    out = metrics.evaluate(pred, gt)
    assert out["classes"]["closed"]["tp"] == 1 and out["classes"]["closed"]["fp"] == 1
    assert out["ap"]["closed"] == 0.5
    assert out["duplicates"] == 1 and out["tp"] == 1


def test_iou_exactly_half_passes_for_ap_but_not_for_the_robot_metrics():
    # With +1 pixels: door 10 x 10 = 100, detection 10 x 5 = 50 inside it -> IoU 0.5 exactly.
    door, half = (0, 0, 9, 9), (0, 0, 9, 4)
    assert metrics.box_iou(np.array(half), np.array(door), paper=True) == 0.5
    gt = {"a": [door + (OPEN,)]}
    pred = {"a": [half + (OPEN, 0.9)]}
    out = metrics.evaluate(pred, gt)
    assert out["ap"]["open"] == 1.0        # IoU >= 0.5
    assert out["bfd"] == 1 and out["tp"] == 0   # IoU > 0.5 strictly
    # Continuous IoU (standard mode): 9 x 4 / 9 x 9 = 0.444 -> a miss.
    assert metrics.evaluate(pred, gt, mode="standard")["ap"]["open"] == 0.0


def test_boxes_are_rounded_half_to_even_in_paper_mode():
    # 4.5 rounds to 4 and 5.5 to 6 (Python's round, as the released code): the detection
    # becomes exactly the door.
    door = (4, 0, 6, 9)
    det = (4.5, 0.4, 5.5, 8.6)
    assert metrics.box_iou(np.array(det), np.array(door), paper=True) == 1.0
    assert metrics.box_iou(np.array(det), np.array(door), paper=False) < 0.5


def test_rho_c_cuts_the_paper_curve_but_not_the_standard_one():
    gt = {"a": [DOOR + (CLOSED,), OTHER + (CLOSED,)]}
    pred = {"a": [DOOR + (CLOSED, 0.9), OTHER + (CLOSED, 0.74)]}
    # Paper: only the 0.9 hit enters: recall 1/2 at precision 1 -> AP 0.5 (capped by recall).
    assert metrics.evaluate(pred, gt, mode="paper")["ap"]["closed"] == 0.5
    assert metrics.evaluate(pred, gt, mode="paper", rho_c=0.7)["ap"]["closed"] == 1.0
    assert metrics.evaluate(pred, gt, mode="standard")["ap"]["closed"] == 1.0
    # A score equal to rho_c is kept.
    assert metrics.evaluate(pred, gt, rho_c=0.74)["tp"] == 2


def test_ap_is_none_for_a_status_without_doors():
    gt = {"a": [DOOR + (CLOSED,)]}
    out = metrics.evaluate({"a": [DOOR + (OPEN, 0.9)]}, gt)
    assert out["ap"]["open"] is None
    assert out["ap"]["closed"] == 0.0
    assert out["map"] == 0.0
    empty = metrics.evaluate({}, {"a": []})
    assert empty["ap"] == {"closed": None, "open": None} and empty["tp_pct"] is None


def test_every_point_interpolation_by_hand():
    # Closed doors d1..d3; detections by score: TP, FP, TP, FP, TP.
    # precision 1, 1/2, 2/3, 2/4, 3/5 at recall 1/3, 1/3, 2/3, 2/3, 1.
    # envelope: 1 at 1/3, 2/3 at 2/3, 3/5 at 1 -> AP = (1 + 2/3 + 3/5) / 3.
    doors = [(0, 0, 9, 9), (20, 0, 29, 9), (40, 0, 49, 9)]
    gt = {"a": [d + (CLOSED,) for d in doors]}
    miss = (60, 0, 69, 9)
    pred = {"a": [doors[0] + (CLOSED, 0.99), miss + (CLOSED, 0.98), doors[1] + (CLOSED, 0.97),
                  miss + (CLOSED, 0.96), doors[2] + (CLOSED, 0.95)]}
    ap = metrics.evaluate(pred, gt)["ap"]["closed"]
    assert ap == pytest.approx((1 + 2 / 3 + 3 / 5) / 3, abs=1e-12)
    assert metrics.average_precision(np.array([], dtype=bool), 3) == 0.0


def test_sweep_is_monotone_and_matches_evaluate():
    rng = np.random.default_rng(0)
    gt, pred = {}, {}
    for i in range(30):
        doors = [(x, 10, x + 30, 90, int(rng.integers(2))) for x in rng.choice(300, 3, replace=False)]
        gt[i] = doors
        pred[i] = [(d[0] + rng.integers(-8, 9), 10, d[2], 90, int(rng.integers(2)), float(rng.random()))
                   for d in doors for _ in range(2)]
    rows = metrics.sweep(pred, gt)
    assert len(rows) == 19 and rows[0]["rho_c"] == 0.05 and rows[-1]["rho_c"] == 0.95
    detections = [row["detections"] for row in rows]
    assert detections == sorted(detections, reverse=True)
    at = next(row for row in rows if row["rho_c"] == 0.75)
    out = metrics.evaluate(pred, gt)
    assert {k: at[k] for k in ("tp", "fp", "bfd", "gt")} == {k: out[k] for k in ("tp", "fp", "bfd", "gt")}
    assert at["ap"] == out["ap"]


@pytest.mark.parametrize(
    "pred, gt, says",
    [
        ({"a": [(1, 2, 3)]}, {"a": []}, "each entry is (x1, y1, x2, y2, label, score)"),
        ({"b": []}, {"a": []}, "no ground-truth entry"),
        ({"a": [(10, 10, 5, 50, 0, 0.9)]}, {"a": []}, "x1 <= x2"),
        ({"a": [(10, 10, 50, 50, 2, 0.9)]}, {"a": []}, "labels are 0 (closed) or 1 (open)"),
        ({"a": [(10, 10, 50, 50, 1, 1.5)]}, {"a": []}, "scores are probabilities"),
        ({"a": [(10, float("nan"), 50, 50, 1, 0.5)]}, {"a": []}, "finite"),
        ({}, {"a": [(10, 10, 10, 50, 0)]}, "x1 < x2"),
        ({}, {"a": "boxes"}, "must be a list"),
        ({}, [], "must be dicts"),
    ],
)
def test_bad_input_is_one_clear_model_error(pred, gt, says):
    with pytest.raises(ModelError) as error:
        metrics.evaluate(pred, gt)
    assert says in str(error.value) and "\n" not in str(error.value)


@pytest.mark.parametrize("kwargs", [{"mode": "coco"}, {"iou": 0.0}, {"iou": 1.5}, {"rho_c": -0.1}])
def test_bad_settings_are_model_errors(kwargs):
    with pytest.raises(ModelError):
        metrics.evaluate({}, {"a": []}, **kwargs)


def test_curves_are_the_points_behind_the_ap():
    doors = [(0, 0, 9, 9), (20, 0, 29, 9)]
    gt = {"a": [d + (CLOSED,) for d in doors]}
    pred = {"a": [doors[0] + (CLOSED, 0.9), (60, 0, 69, 9, CLOSED, 0.8), doors[1] + (CLOSED, 0.7)]}
    paper = metrics.curves(pred, gt)
    assert paper["closed"] == {"score": [0.9, 0.8], "precision": [1.0, 0.5], "recall": [0.5, 0.5]}
    standard = metrics.curves(pred, gt, mode="standard")["closed"]
    assert standard["precision"] == [1.0, 0.5, 2 / 3] and standard["recall"] == [0.5, 0.5, 1.0]
    assert metrics.curves(pred, gt)["open"] == {"score": [], "precision": [], "recall": []}
