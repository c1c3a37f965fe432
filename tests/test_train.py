"""The training loop: progress, seeds, resume after a stop, thread limit, schedules."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from models import Detector, ModelError, Sample
from models.recipes import Recipe, general_recipe, qualified_recipe
from models.train import Stop, lr_factor, train

torch.set_num_threads(1)


def scene(seed: int) -> Sample:
    """A small wall with one or two door-like panels (closed: light leaf, open: dark opening)."""
    rng = np.random.default_rng(seed)
    image = np.empty((96, 128, 3), np.uint8)
    image[:] = rng.integers(100, 220, 3)
    boxes, labels = [], []
    for k in range(int(rng.integers(1, 3))):
        w, h = int(rng.integers(16, 28)), int(rng.integers(40, 70))
        x, y = 10 + k * 60 + int(rng.integers(0, 20)), int(rng.integers(10, 96 - h))
        status = int(rng.integers(0, 2))
        image[y:y + h, x:x + w] = (20, 20, 20) if status else (180, 120, 60)
        boxes.append([x, y, x + w, y + h])
        labels.append(status)
    return Sample(image, boxes, labels, seed)


SAMPLES = [scene(s) for s in range(6)]
TINY = general_recipe("small").with_(epochs=2, batch_size=3, warmup_steps=2, scales=(96, 112), max_size=160)


def tiny_detector(seed: int = 0) -> Detector:
    return Detector.build(Detector.build("small").config.with_(input_short=96, input_max=128), seed=seed)


def weights(detector: Detector) -> list[torch.Tensor]:
    return [p.detach().clone() for p in detector.model.parameters()]


def test_progress_reports_every_step_and_epoch(tmp_path):
    seen = []
    train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path, callback=seen.append, val_samples=SAMPLES[:2])
    steps = [p for p in seen if not p.epoch_done]
    ends = [p for p in seen if p.epoch_done]
    assert [p.step for p in steps] == [1, 2, 3, 4] and steps[-1].steps == 4
    assert [p.epoch for p in ends] == [1, 2] and ends[-1].fraction == 1.0
    assert all(p.loss > 0 and p.eta_s >= 0 for p in seen)
    assert "loss" in ends[0].val and "ap50" in ends[0].val
    assert (tmp_path / "last.pt").exists() and len((tmp_path / "history.jsonl").read_text().splitlines()) == 2


def test_same_seed_same_weights_other_seed_differs(tmp_path):
    a = train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path / "a", seed=5)
    b = train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path / "b", seed=5)
    c = train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path / "c", seed=6)
    assert all(torch.equal(x, y) for x, y in zip(weights(a), weights(b)))
    assert not all(torch.equal(x, y) for x, y in zip(weights(a), weights(c)))


def test_stop_then_resume_equals_an_uninterrupted_run(tmp_path):
    whole = train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path / "whole")

    def stop_after_three(progress):
        if not progress.epoch_done and progress.step == 3:
            raise Stop

    train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path / "split", callback=stop_after_three)
    resumed_steps = []
    resumed = train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path / "split",
                    callback=lambda p: resumed_steps.append(p.step) if not p.epoch_done else None)
    assert resumed_steps == [4]  # it went on from the saved position, not from the start
    assert all(torch.allclose(x, y, atol=1e-6) for x, y in zip(weights(whole), weights(resumed)))
    assert len(resumed.meta["history"]) == 2


def test_stop_on_an_epochs_last_step_resumes_at_that_epochs_end(tmp_path):
    whole = train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path / "whole")

    def stop_at_two(progress):
        if not progress.epoch_done and progress.step == 2:  # the last step of epoch 1
            raise Stop

    train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path / "split", callback=stop_at_two)
    ends = []
    resumed = train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path / "split",
                    callback=lambda p: ends.append(p.epoch) if p.epoch_done else None)
    assert ends == [1, 2]
    assert all(torch.allclose(x, y, atol=1e-6) for x, y in zip(weights(whole), weights(resumed)))
    losses = [round(r["loss"], 4) for r in resumed.meta["history"]]
    assert losses == [round(r["loss"], 4) for r in whole.meta["history"]]


def test_resume_refuses_another_runs_workdir(tmp_path):
    train(tiny_detector(), SAMPLES, TINY.with_(epochs=1), workdir=tmp_path)
    with pytest.raises(ModelError, match="another run"):
        train(tiny_detector(), SAMPLES, TINY.with_(epochs=1, lr=1e-3), workdir=tmp_path)


@pytest.mark.parametrize("other", ["weights", "images"])
def test_resume_refuses_a_run_from_other_weights_or_images(tmp_path, other):
    """Same recipe, config and seed, but another start: e.g. qualifying again with a new GD."""
    finished = train(tiny_detector(), SAMPLES, TINY.with_(epochs=1), workdir=tmp_path)
    detector, samples = tiny_detector(), SAMPLES
    if other == "weights":
        detector = tiny_detector(seed=1)
    else:
        samples = SAMPLES[:5]
    with pytest.raises(ModelError, match="other weights or trained on other images"):
        train(detector, samples, TINY.with_(epochs=1), workdir=tmp_path)
    # the same start resumes: the finished run's weights come back untouched
    again = train(tiny_detector(), SAMPLES, TINY.with_(epochs=1), workdir=tmp_path)
    assert all(torch.equal(x, y) for x, y in zip(weights(finished), weights(again)))


def test_thread_limit_applies_during_training_only(tmp_path):
    before = torch.get_num_threads()
    seen = []
    train(tiny_detector(), SAMPLES[:3], TINY.with_(epochs=1), workdir=tmp_path, threads=1,
          callback=lambda p: seen.append(torch.get_num_threads()))
    assert set(seen) == {1} and torch.get_num_threads() == before


def test_frozen_stem_is_not_trained(tmp_path):
    detector = tiny_detector()
    stem = detector.model.backbone[0].body.conv1.weight.detach().clone()
    layer2 = detector.model.backbone[0].body.layer2[0].conv1.weight.detach().clone()
    train(detector, SAMPLES[:3], TINY.with_(epochs=1, frozen_stride=4), workdir=tmp_path)
    assert torch.equal(stem, detector.model.backbone[0].body.conv1.weight)
    assert not torch.equal(layer2, detector.model.backbone[0].body.layer2[0].conv1.weight)


def test_schedules():
    warm = Recipe(schedule="cosine", warmup_steps=10, min_lr_ratio=0.1)
    assert lr_factor(warm, 0, 100) == pytest.approx(0.1)
    assert lr_factor(warm, 10, 100) == pytest.approx(1.0)
    assert lr_factor(warm, 99, 100) == pytest.approx(0.1, abs=0.01)
    step = Recipe(schedule="step", lr_drop=0.5)
    assert lr_factor(step, 49, 100) == 1.0 and lr_factor(step, 50, 100) == pytest.approx(0.1)
    with pytest.raises(ModelError, match="schedule"):
        lr_factor(Recipe(schedule="linear"), 0, 10)


def test_recipes_are_plain_data_with_the_papers_defaults():
    paper = general_recipe("r50")
    assert (paper.lr, paper.lr_backbone, paper.weight_decay, paper.batch_size, paper.epochs) == (1e-5, 1e-6, 1e-4, 1, 60)
    assert paper.frozen_stride == 4 and not paper.aux_loss and paper.clip_max_norm == 0 and paper.schedule == "constant"
    assert qualified_recipe("r50").epochs == 40
    assert paper.scales == tuple(range(256, 577, 32)) and paper.max_size == 800
    small = general_recipe("small")
    assert Recipe.from_dict(small.to_dict()) == small
    with pytest.raises(ModelError, match="unknown recipe fields"):
        Recipe.from_dict({"learning_rate": 1})


def test_the_real_camera_stage_is_the_scratch_recipe_with_real_photos_for_three_passes():
    from models.recipes import NAMED, named_recipe

    scratch, real = general_recipe("small"), named_recipe("small-gd-real-finetune")
    assert scratch.mixed_share == 0 and scratch.p_crop == 0 and scratch.p_camera == 0
    assert (real.epochs, real.mixed_share, real.mixed_empty_share, real.p_crop, real.p_camera) == (3, 0.5, 0.25, 0.3, 0.5)
    assert real.with_(**{k: getattr(scratch, k) for k in ("name", "epochs", "warmup_steps", "mixed_share",
                                                          "mixed_empty_share", "p_crop", "p_camera")}) == scratch
    assert set(NAMED) >= {"paper-gd", "paper-qd", "small-gd-scratch", "small-gd-real-finetune", "small-qd"}
    with pytest.raises(ModelError, match="no recipe is called 'fast'"):
        named_recipe("fast")


def test_the_shipped_general_detectors_stages_are_named_recipes_equal_to_what_trained_it():
    """The card's five commands name these stages; the shipped checkpoint records the last one's
    fields (under the name its run had, a JSON override of mnv2-oid-gd) and the real photos it
    trained on: the training split alone, so that every validation photo is held out from it."""
    from models.recipes import MNV2_OID_STAGES
    from models.weights import shipped_general_path

    gd = general_recipe("mnv2-oid")
    renders, real, quarter, real_open, polish = MNV2_OID_STAGES
    assert [r.name for r in MNV2_OID_STAGES] == ["mnv2-oid-gd-renders", "mnv2-oid-gd-real", "mnv2-oid-gd-real-quarter",
                                                 "mnv2-oid-gd-real-open", "mnv2-oid-gd-real-open-polish"]
    assert (renders.epochs, renders.mixed_share) == (5, 0.0)
    assert real == gd.with_(name=real.name, epochs=2, lr_backbone=2e-4)
    assert quarter == real.with_(name=quarter.name, epochs=1, mixed_share=0.25)
    assert real_open == quarter.with_(name=real_open.name, mixed_open_share=0.5)
    assert polish == real_open.with_(name=polish.name, lr=5e-5, lr_backbone=5e-5)
    meta = torch.load(shipped_general_path(), map_location="cpu", weights_only=False)["meta"]
    assert Recipe.from_dict(meta["recipe"]).with_(name=polish.name) == polish
    assert [Path(folder).name for folder in meta["real"]] == ["train"]


def test_a_new_model_config_must_name_its_recipes():
    from models.config import get_config

    wide = get_config("small").with_(name="wide", hidden_dim=192)
    with pytest.raises(ModelError, match="has no recipes; add its"):
        general_recipe(wide)
    with pytest.raises(ModelError, match="has no recipes"):
        qualified_recipe(wide)


def test_no_samples_is_a_model_error(tmp_path):
    with pytest.raises(ModelError, match="no training samples"):
        train(tiny_detector(), [], TINY, workdir=tmp_path)


def test_best_epoch_is_kept_by_held_out_ap_and_survives_a_resume(tmp_path):
    from models import checkpoint
    from models.train import best_score

    recipe = TINY.with_(epochs=4)
    held_out = SAMPLES[:2]
    scores = []

    def stop_after_two(p):
        if p.epoch_done:
            scores.append(best_score(p.val))
            if p.epoch == 2:
                raise Stop()
    train(tiny_detector(), SAMPLES, recipe, workdir=tmp_path, callback=stop_after_two, val_samples=held_out)
    detector = train(tiny_detector(), SAMPLES, recipe, workdir=tmp_path, val_samples=held_out,
                     callback=lambda p: scores.append(best_score(p.val)) if p.epoch_done else None)
    assert len(scores) == 4
    want = int(np.argmax(scores)) + 1  # the first of equal scores: a later tie does not replace it
    best = checkpoint.load_file(tmp_path / "best.pt")
    assert detector.meta["best"]["epoch"] == best["meta"]["best"]["epoch"] == want
    assert best["meta"]["best"]["score"] == pytest.approx(max(scores))
    same = all(torch.equal(a, b) for a, b in zip(weights(Detector.load(tmp_path / "best.pt")), weights(detector)))
    assert same == (want == 4)  # kept weights are the last epoch's only when it was the best


def test_best_score_is_mean_standard_ap():
    from models.train import best_score

    assert best_score({"loss": 2.0, "ap50": {"closed": 0.6, "open": None}}) == pytest.approx(0.3)


def test_several_held_out_sets_are_each_a_curve_and_the_first_picks_best(tmp_path):
    import json

    held = {"real": SAMPLES[:2], "sim": SAMPLES[2:4]}
    train(tiny_detector(), SAMPLES, TINY, workdir=tmp_path, val_samples=held)
    history = [json.loads(line) for line in (tmp_path / "history.jsonl").read_text().splitlines()]
    assert all(set(r["val_sets"]) == {"real", "sim"} and r["val"] == r["val_sets"]["real"] for r in history)


def test_a_recipe_written_with_the_earlier_names_reads_the_same():
    from models.recipes import NAMED

    now = NAMED["small-gd-real-finetune"]
    earlier = {("real" + k[len("mixed"):] if k.startswith("mixed_") else k): v for k, v in now.to_dict().items()}
    earlier["freeze_stem"] = earlier.pop("frozen_stride") == 4
    assert "real_share" in earlier and Recipe.from_dict(earlier) == now
