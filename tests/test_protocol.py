"""models.evaluation and models.protocol with the real small DETR and a tiny recipe on a few images."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch

from models import Detector, ModelError, Sample, metrics
from models import protocol
from models.evaluation import evaluate_detector, ground_truth, predict_samples, score
from models.recipes import qualified_recipe
from models.table import aggregate, format_aggregate, format_table, table, table_rows
from models.train import Stop

torch.set_num_threads(1)

from tests.test_train import scene  # the same small walls with doors
from vocabulary import ROW_ORDER


def tiny_general(seed: int = 0) -> Detector:
    return Detector.build(Detector.build("small").config.with_(input_short=96, input_max=128), seed=seed)


TINY = qualified_recipe("small").with_(epochs=1, batch_size=3, scales=(96,), max_size=128)
QUARTERS = {q: [scene(10 * q + i) for i in range(3)] for q in (1, 2, 3, 4)}


def weights(detector: Detector) -> list[torch.Tensor]:
    return [p.detach().clone() for p in detector.model.state_dict().values()]


# ---------------------------------------------------------------------------------------------
# The table, from evaluations with known answers


def found(doors: list[int]) -> dict:
    """An evaluation of a detector that finds closed doors `doors` of four (one image)."""
    truth = {0: [(10 + 30 * k, 10, 30 + 30 * k, 80, 0) for k in range(4)]}
    predictions = {0: [(10 + 30 * k, 10, 30 + 30 * k, 80, 0, 0.9) for k in doors]}
    return score(predictions, truth)


def test_table_rows_give_ap_increments_and_label_hours_as_the_paper():
    evaluations = {"QD50": found([0, 1, 2, 3]), "GD": found([0]), "QD25": found([0, 1]), "QD75": found([0, 1, 2, 3])}
    hours = {1: 1.0, 2: 0.5, 3: 0.25, 4: 2.0}
    rows = table_rows(evaluations, label_hours=hours, train_images={"QD25": 150})
    assert [r["name"] for r in rows] == ["GD", "QD25", "QD50", "QD75"]
    assert [r["ap"]["closed"] for r in rows] == [0.25, 0.5, 1.0, 1.0]
    # Relative to the row above, as in the paper's tables (34 -> 55 is reported as +62 %).
    assert [r["increment"]["closed"] for r in rows] == [None, 1.0, 1.0, 0.0]
    assert [r["increment_points"]["closed"] for r in rows] == [None, 0.25, 0.5, 0.0]
    assert all(r["ap"]["open"] is None and r["increment"]["open"] is None for r in rows)  # no open door
    assert [r["label_hours"] for r in rows] == [0.0, 1.0, 1.5, 1.75]
    assert [r["tp"] for r in rows] == [1, 2, 4, 4] and rows[0]["tp_pct"] == 25.0 and rows[0]["gt"] == 4
    assert rows[1]["train_images"] == 150 and rows[1]["training_quarters"] == [1]
    document = table(evaluations, label_hours=hours)
    assert document["mode"] == "paper" and document["test_images"] == 1 and document["gt"] == 4
    json.dumps(document)
    text = format_table(document)
    assert "QD25   Closed    50      +100%   +25" in text
    assert "GD         4      1 (25%)       0 (0%)       0 (0%)" in text


def test_increment_is_undefined_over_a_zero_row_and_qd100_says_it_is_not_tested():
    rows = table_rows({"GD": found([]), "QD25": found([0]), "QD100": found([0, 1, 2, 3])})
    assert rows[0]["ap"]["closed"] == 0.0 and rows[1]["increment"]["closed"] is None
    assert rows[1]["increment_points"]["closed"] == 0.25
    assert "not an honest test" in rows[2]["note"] and rows[2]["training_quarters"] == [1, 2, 3, 4]
    assert "note: QD100" in format_table(table({"QD100": found([0])}))
    with pytest.raises(ModelError, match="unknown table rows"):
        table_rows({"QD10": found([0])})
    with pytest.raises(ModelError, match="mode"):
        table_rows({"GD": found([0])}, mode="coco")


def test_ready_rows_need_every_training_quarter_labelled():
    assert protocol.ready_rows(QUARTERS) == ROW_ORDER
    assert protocol.ready_rows({1: QUARTERS[1], 2: QUARTERS[2], 4: QUARTERS[4]}) == ("GD", "QD25", "QD50")
    assert protocol.ready_rows({2: QUARTERS[2], 4: QUARTERS[4]}) == ("GD",)


def test_training_samples_are_quarters_one_to_k():
    assert protocol.training_samples(QUARTERS, "QD25") == QUARTERS[1]
    assert protocol.training_samples(QUARTERS, "QD75") == QUARTERS[1] + QUARTERS[2] + QUARTERS[3]
    assert len(protocol.training_samples(QUARTERS, "QD100")) == 12


# ---------------------------------------------------------------------------------------------
# Evaluation of a real detector


def test_evaluate_detector_scores_what_the_detector_predicts():
    detector, samples = tiny_general(), QUARTERS[4] + [Sample(np.full((96, 128, 3), 150, np.uint8), [], [], 99)]
    calls = []
    report = evaluate_detector(detector, samples, batch_size=2, callback=lambda d, t: calls.append((d, t)))
    assert calls == [(2, 4), (4, 4)]
    direct = {i: [(d.x1, d.y1, d.x2, d.y2, d.status, d.score) for d in detector.predict(s.rgb())]
              for i, s in enumerate(samples)}
    assert len(direct[0]) == detector.config.num_queries  # every query, no score cut
    truth = ground_truth(samples)
    for mode in metrics.MODES:
        want = metrics.evaluate(direct, truth, mode=mode)
        assert report[mode]["ap"] == pytest.approx(want["ap"])
        assert report[mode]["tp"] == want["tp"] and report[mode]["bfd"] == want["bfd"]
    assert report["negative_images"] == 1 and report["images"] == 4
    assert report["robot"]["gt"] == sum(len(s.boxes) for s in samples)
    assert [row["rho_c"] for row in report["sweep"]] == list(metrics.SWEEP_THRESHOLDS)
    assert predict_samples(detector, samples[:1]).keys() == {0}
    json.dumps(report)
    with pytest.raises(ModelError, match="no samples"):
        evaluate_detector(detector, [])


# ---------------------------------------------------------------------------------------------
# The protocol end to end


def test_qualify_fine_tunes_each_row_from_the_general_weights(tmp_path):
    general = tiny_general()
    before = weights(general)
    seen = []
    document = protocol.qualify(general, QUARTERS, recipe=TINY, workdir=tmp_path / "run",
                                callback=lambda row, p: seen.append((row, p is None)))
    assert [r["name"] for r in document["rows"]] == ["GD", "QD25", "QD50", "QD75"]
    assert [r["train_images"] for r in document["rows"]] == [None, 3, 6, 9]
    assert document["test_images"] == 3 and document["mode"] == "paper"
    # Training rows report progress, then every row reports its evaluation.
    assert [row for row, evaluating in seen if evaluating] == ["GD", "QD25", "QD50", "QD75"]
    assert all(torch.equal(a, b) for a, b in zip(before, weights(general)))  # GD untouched
    json.dumps(document)

    # QD50 is GD fine-tuned on quarters 1-2, not QD25 trained further: the same fine-tuning
    # run alone from GD gives the same weights.
    alone = protocol.fine_tune(general, QUARTERS[1] + QUARTERS[2], TINY, tmp_path / "alone")
    qd50 = Detector.load(document["checkpoints"]["QD50"])
    assert all(torch.equal(a, b) for a, b in zip(weights(alone), weights(qd50)))
    qd25 = Detector.load(document["checkpoints"]["QD25"])
    assert not all(torch.equal(a, b) for a, b in zip(weights(qd25), weights(qd50)))
    assert qd50.meta["kind"] == "qualified" and qd50.meta["row"] == "QD50"

    # Each row is the evaluation of that checkpoint on quarter 4.
    again = protocol.evaluate_on_test(qd25, QUARTERS[4])
    assert again["standard"]["ap"] == pytest.approx(document["evaluations"]["QD25"]["standard"]["ap"])
    assert document["rows"][1]["ap_standard"] == pytest.approx(again["standard"]["ap"])


def test_a_stopped_fine_tuning_raises_stop_and_resumes_in_its_workdir(tmp_path):
    recipe = TINY.with_(epochs=2, batch_size=1)
    quarters = {1: QUARTERS[1][:2], 4: QUARTERS[4][:1]}

    def stop_at_one(row, progress):
        if progress is not None and not progress.epoch_done and progress.step == 1:
            raise Stop

    with pytest.raises(Stop, match="resume"):
        protocol.qualify(tiny_general(), quarters, recipe=recipe, workdir=tmp_path, rows=("GD", "QD25"),
                         callback=stop_at_one)
    steps = []
    document = protocol.qualify(tiny_general(), quarters, recipe=recipe, workdir=tmp_path, rows=("GD", "QD25"),
                                callback=lambda row, p: steps.append(p.step) if p and not p.epoch_done else None)
    assert steps == [2, 3, 4]  # went on from where it stopped, not from the start
    assert [r["name"] for r in document["rows"]] == ["GD", "QD25"]


@pytest.mark.parametrize(
    "quarters, rows, says",
    [
        ({1: QUARTERS[1]}, ("GD", "QD25"), "test quarter (4) is empty"),
        ({1: QUARTERS[1], 4: [], 2: QUARTERS[2]}, ("GD",), "test quarter (4) is empty"),
        ({1: QUARTERS[1], 4: QUARTERS[4], 5: QUARTERS[2]}, ("GD",), "quarters [5] do not exist"),
        ({4: QUARTERS[4]}, ("GD", "QD25"), "QD25 trains on quarters 1 but quarter 1 has no labelled image"),
        ({1: QUARTERS[1], 2: [], 3: QUARTERS[3], 4: QUARTERS[4]}, ("GD", "QD75"), "quarter 2 has no labelled"),
        ({1: QUARTERS[1], 4: QUARTERS[4]}, ("GD", "QD30"), "unknown table rows"),
    ],
)
def test_bad_quarters_are_model_errors_before_any_training(tmp_path, quarters, rows, says):
    with pytest.raises(ModelError, match=re.escape(says)):
        protocol.qualify(tiny_general(), quarters, recipe=TINY, workdir=tmp_path, rows=rows)
    assert not any(tmp_path.iterdir())  # nothing trained, nothing written
    with pytest.raises(ModelError, match="no training samples"):
        protocol.fine_tune(tiny_general(), [], TINY, tmp_path / "ft")


@pytest.mark.slow
def test_qualification_raises_ap_when_the_building_is_the_training_data(tmp_path):
    # The test images themselves in quarter 1: 60 steps of fine-tuning must lift the AP of a
    # random general detector (0) clearly. Guards against a protocol that evaluates the wrong
    # weights or does not train at all.
    test = [scene(i) for i in range(4)]
    recipe = TINY.with_(epochs=60, batch_size=4, lr=3e-4, lr_backbone=3e-4, frozen_stride=0, p_augment=0.0)
    document = protocol.qualify(tiny_general(), {1: test, 4: test}, recipe=recipe, workdir=tmp_path,
                                rows=("GD", "QD25"), mode="standard")
    gd, qd25 = document["rows"]
    assert gd["ap"] == {"closed": 0.0, "open": 0.0}
    assert qd25["ap"]["closed"] + qd25["ap"]["open"] > 0.3, qd25["ap"]
    assert qd25["increment_points"]["closed"] > 0


def test_aggregate_is_the_papers_table_one():
    # Two environments: closed AP 0.25 -> 0.5 and 0.5 -> 1.0 (relative increments 1.0 and 1.0),
    # so GD 0.375 +- 0.125, QD25 0.75 +- 0.25, mean increment +100 % +- 0.
    one = table({"GD": found([0]), "QD25": found([0, 1])})
    two = table({"GD": found([0, 1]), "QD25": found([0, 1, 2, 3])})
    summary = aggregate([one, two])
    gd, qd25 = summary["rows"]
    assert summary["environments"] == 2 and summary["mode"] == "paper"
    assert gd["ap"]["closed"] == 0.375 and gd["ap_std"]["closed"] == 0.125
    assert qd25["ap"]["closed"] == 0.75 and qd25["ap_std"]["closed"] == 0.25
    assert qd25["increment"]["closed"] == 1.0 and qd25["increment_std"]["closed"] == 0.0
    assert gd["increment"]["closed"] is None and gd["ap"]["open"] is None and gd["ap_n"]["open"] == 0
    assert qd25["tp_pct"] == 75.0 and qd25["tp_pct_std"] == 25.0
    text = format_aggregate(summary)
    assert qd25["increment_points"]["closed"] == 0.375 and qd25["increment_points_std"]["closed"] == 0.125
    assert "QD25   Closed    75     25      +100%      0   +38     12" in text
    assert "mean over 2 environments" in text
    json.dumps(summary)
    with pytest.raises(ModelError, match="mix evaluation modes"):
        aggregate([one, table({"GD": found([0])}, mode="standard")])
    with pytest.raises(ModelError, match="no qualification results"):
        aggregate([])
