"""The DETR module: shapes, the official names, groups and anchors, matcher and criterion."""
from __future__ import annotations

import itertools
from dataclasses import astuple
from pathlib import Path

import numpy as np
import pytest
import torch

from models.box_ops import box_cxcywh_to_xyxy, generalized_box_iou
from models.config import CONFIGS, ModelError, get_config
from models.criterion import build_criterion
from models.data import collate
from models.detector import Detector
from models.detr import build, count_parameters, group_mask
from models.matcher import HungarianMatcher

torch.set_num_threads(1)
KEYS = Path(__file__).parent / "data" / "detr-r50-checkpoint-keys.txt"


def official_shapes() -> dict[str, tuple[int, ...]]:
    rows = [line.split() for line in KEYS.read_text().splitlines() if line.strip()]
    return {name: tuple(int(n) for n in shape.split("x")) for name, shape in rows}


def test_r50_has_the_official_458_names_and_shapes():
    coco = build(CONFIGS["r50"].with_(num_classes=91, num_queries=100))
    ours = {k: tuple(v.shape) for k, v in coco.state_dict().items()}
    expected = official_shapes()
    assert len(expected) == 458
    assert ours == expected
    assert 41.0e6 < count_parameters(coco) < 42.0e6  # the paper's 41.5 M


def test_paper_heads_are_three_classes_and_ten_queries():
    model = build(CONFIGS["r50"])
    assert model.class_embed.weight.shape == (3, 256)
    assert model.query_embed.weight.shape == (10, 256)


@pytest.mark.parametrize("groups,anchors", [(1, False), (3, False), (1, True), (4, True)])
def test_small_output_shapes_train_and_eval(groups, anchors):
    config = CONFIGS["small"].with_(num_groups=groups, anchor_queries=anchors)
    model = build(config)
    x = torch.randn(2, 3, 240, 320)
    model.train()
    out = model(x)
    assert out["pred_logits"].shape == (2, 10 * groups, 3)
    assert out["pred_boxes"].shape == (2, 10 * groups, 4)
    assert len(out["aux_outputs"]) == config.dec_layers - 1
    model.eval()
    with torch.no_grad():
        out = model(x)
    assert out["pred_logits"].shape == (2, 10, 3)  # inference is a plain DETR: group 0 only
    assert "aux_outputs" not in out
    assert ((out["pred_boxes"] >= 0) & (out["pred_boxes"] <= 1)).all()


def test_query_groups_do_not_see_each_other():
    """Group DETR: with the mask, group 0's output does not depend on the other groups' queries."""
    model = build(CONFIGS["small"].with_(num_groups=2, anchor_queries=False, dropout=0.0)).train()
    for m in model.modules():  # BN in eval so both passes normalise alike
        if isinstance(m, torch.nn.BatchNorm2d):
            m.eval()
    x = torch.randn(1, 3, 96, 128)
    with torch.no_grad():
        first = model(x)["pred_logits"][:, :10]
        model.query_embed.weight[10:] += 5.0
        second = model(x)["pred_logits"][:, :10]
    assert torch.allclose(first, second, atol=1e-5)
    assert group_mask(10, 2, torch.device("cpu")).sum() == 2 * 10 * 10


def test_padding_mask_is_respected():
    """A padded image gives the same detections as the unpadded one (the mask hides the pad)."""
    model = build(CONFIGS["small"].with_(norm="gn")).eval()
    x = torch.randn(1, 3, 128, 160)
    padded = torch.zeros(1, 3, 128, 224)
    padded[..., :160] = x
    mask = torch.zeros(1, 128, 224, dtype=torch.bool)
    mask[..., 160:] = True
    with torch.no_grad():
        a, b = model(x), model(padded, mask)
    # the conv features at the pad border differ a little; the set prediction stays close
    assert torch.allclose(a["pred_logits"].softmax(-1), b["pred_logits"].softmax(-1), atol=0.1)


def test_a_batch_gives_each_image_what_it_gets_alone():
    """predict_batch of images of different sizes equals predict of each: no image is padded to
    a batch-mate (padding does move the scores, as the robot never sees)."""
    detector = Detector.build(Detector.build("small").config.with_(input_short=96, input_max=128), seed=0)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, shape, dtype=np.uint8) for shape in ((96, 128, 3), (128, 96, 3), (96, 128, 3))]
    batched = detector.predict_batch(images)
    for rgb, found in zip(images, batched):
        alone = detector.predict(rgb)
        assert np.allclose([astuple(d) for d in found], [astuple(d) for d in alone], atol=1e-5)
    # what the grouping avoids: the portrait image padded to the landscape ones' width scores otherwise
    tall = detector.preprocess(images[1])
    x, mask = collate([tall, detector.preprocess(images[0])])
    with torch.no_grad():
        padded = detector.model(x, mask)["pred_logits"][0].softmax(-1)
        single = detector.model(*collate([tall]))["pred_logits"][0].softmax(-1)
    assert not torch.allclose(padded, single, atol=1e-4)


def test_unknown_config_is_a_model_error():
    with pytest.raises(ModelError, match="choose one of"):
        get_config("r101")


def random_targets(generator, n):
    cxcy = torch.rand(n, 2, generator=generator) * 0.6 + 0.2
    wh = torch.rand(n, 2, generator=generator) * 0.2 + 0.05
    return {"boxes": torch.cat([cxcy, wh], 1), "labels": torch.randint(0, 2, (n,), generator=generator)}


def brute_force_cost(outputs, target, b):
    prob = outputs["pred_logits"][b].softmax(-1)
    boxes = outputs["pred_boxes"][b]
    giou = generalized_box_iou(box_cxcywh_to_xyxy(boxes), box_cxcywh_to_xyxy(target["boxes"]))
    best = None
    for chosen in itertools.permutations(range(boxes.shape[0]), len(target["labels"])):
        cost = 0.0
        for j, q in enumerate(chosen):
            cost += (5 * (boxes[q] - target["boxes"][j]).abs().sum() - prob[q, target["labels"][j]]
                     - 2 * giou[q, j]).item()
        best = cost if best is None else min(best, cost)
    return best


def test_matcher_equals_brute_force_on_small_cases():
    generator = torch.Generator().manual_seed(0)
    matcher = HungarianMatcher(1.0, 5.0, 2.0)
    for case in range(30):
        q, n = int(torch.randint(3, 6, (1,), generator=generator)), int(torch.randint(0, 4, (1,), generator=generator))
        outputs = {"pred_logits": torch.randn(1, q, 3, generator=generator),
                   "pred_boxes": torch.rand(1, q, 4, generator=generator) * 0.5 + 0.1}
        target = random_targets(generator, n)
        (rows, cols), = matcher(outputs, [target])
        assert len(rows) == n and len(set(rows.tolist())) == n
        if n == 0:
            continue
        prob = outputs["pred_logits"][0].softmax(-1)
        giou = generalized_box_iou(box_cxcywh_to_xyxy(outputs["pred_boxes"][0]), box_cxcywh_to_xyxy(target["boxes"]))
        found = sum((5 * (outputs["pred_boxes"][0, r] - target["boxes"][c]).abs().sum() - prob[r, target["labels"][c]]
                     - 2 * giou[r, c]).item() for r, c in zip(rows, cols))
        assert found == pytest.approx(brute_force_cost(outputs, target, 0), abs=1e-5), case


def perfect_outputs(targets, q=10):
    logits = torch.full((len(targets), q, 3), -10.0)
    logits[..., 2] = 10.0
    boxes = torch.full((len(targets), q, 4), 0.5)
    for b, t in enumerate(targets):
        n = len(t["labels"])
        boxes[b, :n] = t["boxes"]
        logits[b, :n, 2] = -10.0
        logits[b, torch.arange(n), t["labels"]] = 10.0
    return {"pred_logits": logits, "pred_boxes": boxes}


def test_criterion_is_near_zero_for_perfect_predictions_and_grows_with_errors():
    generator = torch.Generator().manual_seed(1)
    targets = [random_targets(generator, 2), random_targets(generator, 0), random_targets(generator, 3)]
    criterion = build_criterion(2, 10)
    perfect = criterion(perfect_outputs(targets), targets)
    assert perfect["loss"].item() < 1e-3
    shifted = perfect_outputs(targets)
    shifted["pred_boxes"] = (shifted["pred_boxes"] + 0.05).clamp(0, 1)
    assert criterion(shifted, targets)["loss_bbox"] > 0.1
    wrong = perfect_outputs(targets)
    wrong["pred_logits"] = wrong["pred_logits"].flip(-1)
    assert criterion(wrong, targets)["loss_ce"] > 5


def test_no_object_weight_down_weights_background():
    targets = [{"boxes": torch.tensor([[0.5, 0.5, 0.2, 0.4]]), "labels": torch.tensor([1])}]
    outputs = {"pred_logits": torch.zeros(1, 10, 3), "pred_boxes": torch.full((1, 10, 4), 0.5)}
    heavy = build_criterion(2, 10, eos_coef=1.0)(outputs, targets)["loss_ce"]
    light = build_criterion(2, 10, eos_coef=0.1)(outputs, targets)["loss_ce"]
    # uniform logits: every query costs log 3; the weighted mean is the same, but the gradient
    # share of the one matched query grows as the background weight falls
    assert heavy.item() == pytest.approx(light.item(), rel=1e-5)
    outputs["pred_logits"].requires_grad_(True)
    build_criterion(2, 10, eos_coef=0.1)(outputs, targets)["loss"].backward()
    grad = outputs["pred_logits"].grad[0].abs().sum(-1)
    matched = int(grad.argmax())
    assert grad[matched] > 5 * grad[[i for i in range(10) if i != matched]].max()


def test_groups_multiply_the_supervision():
    generator = torch.Generator().manual_seed(2)
    targets = [random_targets(generator, 2)]
    one = perfect_outputs(targets)
    shifted = {"pred_logits": one["pred_logits"].repeat(1, 3, 1), "pred_boxes": (one["pred_boxes"] + 0.05).repeat(1, 3, 1)}
    single = build_criterion(2, 10)({k: v[:, :10] for k, v in shifted.items()}, targets)["loss"]
    grouped = build_criterion(2, 10)(shifted, targets)["loss"]
    assert grouped.item() == pytest.approx(3 * single.item(), rel=1e-5)


def official_sine(mask: torch.Tensor, num_pos_feats: int, offset: float) -> torch.Tensor:
    """facebookresearch/detr's PositionEmbeddingSine(normalize=True), written out here on its
    own (offset 0 is that code; -0.5 is Deformable DETR's variant)."""
    not_mask = ~mask
    y = not_mask.cumsum(1, dtype=torch.float32)
    x = not_mask.cumsum(2, dtype=torch.float32)
    y = (y + offset) / (y[:, -1:, :] + 1e-6) * 2 * torch.pi
    x = (x + offset) / (x[:, :, -1:] + 1e-6) * 2 * torch.pi
    k = torch.arange(num_pos_feats, dtype=torch.float32)
    dim_t = 10000 ** (2 * (k // 2) / num_pos_feats)
    px, py = x[..., None] / dim_t, y[..., None] / dim_t
    px = torch.stack((px[..., 0::2].sin(), px[..., 1::2].cos()), dim=4).flatten(3)
    py = torch.stack((py[..., 0::2].sin(), py[..., 1::2].cos()), dim=4).flatten(3)
    return torch.cat((py, px), dim=3).permute(0, 3, 1, 2)


@pytest.mark.parametrize("name,offset", [("r50", 0.0), ("small", -0.5)])
def test_position_encoding_is_the_official_formula(name, offset):
    mask = torch.zeros(2, 7, 9, dtype=torch.bool)
    mask[1, 5:, :] = True            # the second image is padded below and on the right
    mask[1, :, 6:] = True
    model = build(get_config(name))
    ours = model.backbone[1](mask)
    assert torch.allclose(ours, official_sine(mask, model.config.hidden_dim // 2, offset), atol=1e-6)
    # The other convention is not within float precision: the test tells them apart.
    assert (ours - official_sine(mask, model.config.hidden_dim // 2, -0.5 - offset)).abs().max() > 1e-2


def test_checkpoints_from_before_the_offset_field_keep_their_encoding():
    from models.config import DetrConfig

    legacy = CONFIGS["r50"].to_dict()
    del legacy["position_offset"]
    assert DetrConfig.from_dict(legacy).position_offset == -0.5
    assert DetrConfig.from_dict(CONFIGS["r50"].to_dict()).position_offset == 0.0
