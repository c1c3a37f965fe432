"""Training for real cameras: doors without a status, real photos in every batch, crops and
camera effects, and the door-only AP."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from models import ModelError, Sample
from models.classes import UNKNOWN_STATUS, class_loss, target_probability
from models.criterion import build_criterion
from models.data import camera_effects, load_coco_folder, random_crop
from models.evaluation import door_ap
from models.matcher import HungarianMatcher
from models.train import epoch_batches, train
from tests.test_train import SAMPLES, TINY, scene, tiny_detector, weights

torch.set_num_threads(1)


def test_class_loss_is_cross_entropy_when_every_status_is_known():
    torch.manual_seed(0)
    logits, classes = torch.randn(40, 3), torch.randint(0, 3, (40,))
    weight = torch.tensor([1.0, 1.0, 0.1])
    assert torch.allclose(class_loss(logits, classes, weight), F.cross_entropy(logits, classes, weight))


def test_a_door_without_status_scores_the_probability_of_any_door():
    logits = torch.tensor([[2.0, 0.0, -1.0], [-3.0, -3.0, 4.0]], requires_grad=True)
    loss = class_loss(logits, torch.tensor([UNKNOWN_STATUS, UNKNOWN_STATUS]), torch.ones(3))
    p = logits.softmax(-1)
    assert torch.allclose(loss, -torch.log(p[:, 0] + p[:, 1]).mean())
    # It does not care how the door's probability splits between closed and open.
    swapped = class_loss(logits[:, [1, 0, 2]], torch.tensor([UNKNOWN_STATUS, UNKNOWN_STATUS]), torch.ones(3))
    assert torch.allclose(loss, swapped)
    columns = target_probability(p.detach(), torch.tensor([0, 1, UNKNOWN_STATUS]))
    assert torch.allclose(columns[:, 2], p[:, 0] + p[:, 1]) and torch.allclose(columns[:, :2], p[:, :2])


def test_matcher_and_criterion_take_doors_without_status():
    torch.manual_seed(1)
    outputs = {"pred_logits": torch.randn(1, 4, 3), "pred_boxes": torch.rand(1, 4, 4) * 0.5 + 0.25}
    targets = [{"labels": torch.tensor([UNKNOWN_STATUS, 0]), "boxes": outputs["pred_boxes"][0, [2, 0]].clone()}]
    (queries, doors), = HungarianMatcher()(outputs, targets)
    assert dict(zip(doors.tolist(), queries.tolist())) == {0: 2, 1: 0}   # each box to the query sitting on it
    losses = build_criterion(2, 4)(outputs, targets)
    assert torch.isfinite(losses["loss"]) and losses["loss_bbox"] < 1e-6


def test_real_photos_take_their_share_of_every_batch_and_an_epoch_is_one_pass_over_the_rest():
    recipe = TINY.with_(batch_size=4, mixed_share=0.25, mixed_empty_share=-1.0)
    batches = epoch_batches(9, [True, False], recipe, seed=0, epoch=0)
    assert len(batches) == 3                                   # 9 simulated images, 3 per batch
    assert sorted(i for b in batches for i in b if i < 9) == list(range(9))
    assert all(sum(i >= 9 for i in b) == 1 for b in batches)  # one real photo in each
    plain = epoch_batches(9, [], recipe, seed=0, epoch=0)      # no real photos: as before
    assert [list(b) for b in plain] == [list(b) for b in np.array_split(np.random.default_rng([0, 0]).permutation(9), [4, 8])]


def test_training_with_real_photos_with_and_without_statuses(tmp_path):
    real = [Sample(s.image, s.boxes, np.full(len(s.labels), UNKNOWN_STATUS), s.image_id) for s in SAMPLES[:3]]
    mixed = TINY.with_(batch_size=4, mixed_share=0.25, p_camera=0.5, p_crop=0.5)
    before = weights(tiny_detector())
    detector = train(tiny_detector(), SAMPLES, mixed, workdir=tmp_path / "a", mixed_samples=real)
    assert detector.meta["mixed_images"] == 3
    assert not all(torch.equal(x, y) for x, y in zip(before, weights(detector)))
    again = train(tiny_detector(), SAMPLES, mixed, workdir=tmp_path / "b", mixed_samples=real)
    assert all(torch.equal(x, y) for x, y in zip(weights(detector), weights(again)))   # seeded
    labelled = [scene(40 + k) for k in range(3)]
    with_status = train(tiny_detector(), SAMPLES, mixed, workdir=tmp_path / "c", mixed_samples=labelled)
    without = train(tiny_detector(), SAMPLES, mixed.with_(mixed_statuses=False), workdir=tmp_path / "d",
                    mixed_samples=labelled)
    assert not all(torch.equal(x, y) for x, y in zip(weights(with_status), weights(without)))
    with pytest.raises(ModelError, match="mixed_share"):
        train(tiny_detector(), SAMPLES, TINY.with_(mixed_share=0.0), workdir=tmp_path / "e", mixed_samples=real)


def test_random_crop_keeps_doors_it_cuts_to_at_least_half():
    image = np.zeros((100, 200, 3), np.uint8)
    boxes = np.array([[10, 10, 50, 90], [120, 20, 180, 80]], np.float32)
    labels = np.array([0, 1])
    for seed in range(30):
        rng = np.random.default_rng(seed)
        crop, kept, kept_labels = random_crop(image, boxes, labels, rng, 0.5)
        assert crop.shape[0] >= 50 and crop.shape[1] >= 100 and len(kept) == len(kept_labels)
        h, w = crop.shape[:2]
        assert np.all(kept[:, [0, 2]] <= w) and np.all(kept[:, [1, 3]] <= h) and np.all(kept >= 0)
        areas = (kept[:, 2] - kept[:, 0]) * (kept[:, 3] - kept[:, 1])
        assert np.all(areas >= 0.5 * 40 * 80 - 1e-3)


def test_camera_effects_are_seeded_and_change_the_picture():
    image = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    a = camera_effects(image, np.random.default_rng(3))
    assert a.shape == image.shape and a.dtype == np.uint8 and not np.array_equal(a, image)
    assert np.array_equal(a, camera_effects(image, np.random.default_rng(3)))


def test_coco_category_door_is_a_door_without_status(tmp_path):
    from PIL import Image

    (tmp_path / "images").mkdir()
    Image.fromarray(np.zeros((20, 30, 3), np.uint8)).save(tmp_path / "images" / "a.png")
    (tmp_path / "annotations.json").write_text(json.dumps({
        "images": [{"id": 1, "file_name": "images/a.png", "width": 30, "height": 20}],
        "annotations": [{"id": 1, "image_id": 1, "category_id": 2, "bbox": [1, 1, 10, 10]},
                        {"id": 2, "image_id": 1, "category_id": 1, "bbox": [12, 1, 10, 10]}],
        "categories": [{"id": 0, "name": "closed"}, {"id": 1, "name": "open"}, {"id": 2, "name": "door"}]}))
    assert load_coco_folder(tmp_path)[0].labels.tolist() == [UNKNOWN_STATUS, 1]


def test_door_ap_ignores_the_status():
    truth = {0: [(0, 0, 10, 20, 0)], 1: [(5, 5, 15, 25, 1)]}
    swapped = {0: [(0, 0, 10, 20, 1, 0.9)], 1: [(5, 5, 15, 25, 0, 0.8)]}   # right boxes, wrong statuses
    assert door_ap(swapped, truth) == {"paper": 1.0, "standard": 1.0}
    missed = {0: [(50, 50, 60, 60, 0, 0.9)], 1: []}
    assert door_ap(missed, truth)["standard"] == 0.0


def test_real_photos_without_doors_can_be_given_their_share():
    doors = [True] * 5 + [False] * 45                         # a set of mostly negatives
    recipe = TINY.with_(batch_size=8, mixed_share=0.5, mixed_empty_share=-1.0)
    natural = [i - 100 for b in epoch_batches(100, doors, recipe, 0, 0) for i in b if i >= 100]
    balanced = [i - 100 for b in epoch_batches(100, doors, recipe.with_(mixed_empty_share=0.25), 0, 0)
                for i in b if i >= 100]
    assert len(natural) == len(balanced) == 100
    assert sum(doors[i] for i in natural) == 10                # 5 of 50, two passes
    assert 60 <= sum(doors[i] for i in balanced) <= 90         # about 3 in 4 now show a door


def test_real_photos_with_an_open_door_can_be_given_their_share():
    doors = [True] * 20 + [False] * 20
    opened = [True] * 2 + [False] * 38                         # 2 of the 20 door photos show an open door
    recipe = TINY.with_(batch_size=8, mixed_share=0.5, mixed_empty_share=0.25)
    drawn = lambda r: [i - 200 for b in epoch_batches(200, doors, r, 0, 0, opened) for i in b if i >= 200]
    as_set, open_heavy = drawn(recipe), drawn(recipe.with_(mixed_open_share=0.4))
    assert as_set == [i - 200 for b in epoch_batches(200, doors, recipe, 0, 0) for i in b if i >= 200]
    door_draws = [i for i in open_heavy if doors[i]]
    assert 0.3 <= sum(opened[i] for i in door_draws) / len(door_draws) <= 0.5   # about 2 in 5, not 1 in 10
    assert sum(not doors[i] for i in open_heavy) == sum(not doors[i] for i in as_set)  # negatives untouched
