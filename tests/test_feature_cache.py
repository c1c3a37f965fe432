"""Training on a fixed backbone's stored features: when it applies, that the stored features and
targets are what the backbone and `make_batch` give each view, that each view runs the backbone
once, and that such a run trains only what follows the backbone, repeatably and resumably."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from models import Detector
from models.config import CONFIGS
from models.data import View, apply_view, draw_view, normalise, resize_to
from models.feature_cache import FeatureCache, caches_features
from models.recipes import qualified_recipe
from models.train import Stop, make_batch, train
from tests.test_train import SAMPLES, weights

torch.set_num_threads(1)

# The pretrained configuration (its BatchNorm folded, the packaged weights) at a test's size.
CONFIG = CONFIGS["mnv2-oid"].with_(input_short=96, input_max=128)
RECIPE = qualified_recipe("mnv2-oid").with_(epochs=3, batch_size=3, frozen_stride=32, scales=(96, 112),
                                            max_size=160, pseudo_share=0.0)


def detector(seed: int = 0) -> Detector:
    return Detector.build(CONFIG, seed=seed)


def backbone_weights(d: Detector) -> list[torch.Tensor]:
    return [p.detach().clone() for p in d.model.backbone[0].parameters()]


def viewed(index: int, view: View) -> torch.Tensor:
    """SAMPLES[index] as `view` shows it, normalised: [1, 3, H, W]."""
    rgb, boxes = resize_to(SAMPLES[index].rgb(), SAMPLES[index].boxes, CONFIG.input_short, CONFIG.input_max)
    rgb, _ = apply_view(rgb, boxes, view, RECIPE.max_size)
    return normalise(rgb, CONFIG.pixel_mean_std)[None]


def test_only_a_backbone_that_cannot_change_is_cached():
    from models.backbone import freeze_up_to_stride

    def frozen(d: Detector, stride: int) -> torch.nn.Module:
        freeze_up_to_stride(d.model.backbone[0], stride)
        return d.model

    assert caches_features(frozen(detector(), 32), RECIPE)
    assert not caches_features(frozen(detector(), 8), RECIPE)  # its later layers train
    assert not caches_features(frozen(detector(), 32), RECIPE.with_(p_crop=0.3))  # crops: continuous views
    assert not caches_features(frozen(detector(), 32), RECIPE.with_(p_camera=0.5))
    small = Detector.build(CONFIGS["small"].with_(input_short=96, input_max=128))
    assert not caches_features(frozen(small, 32), RECIPE)  # BatchNorm in training mode moves its statistics


def test_stored_features_and_targets_are_the_backbone_and_make_batchs_for_each_view():
    d = detector()
    d.model.train()
    cache = FeatureCache(d.model, SAMPLES, CONFIG, RECIPE)
    indices = np.array([0, 3, 5])
    features, mask, targets = cache.batch(indices, np.random.default_rng([1, 2, 3]), torch.device("cpu"))
    _, _, expected = make_batch([SAMPLES[i] for i in indices], RECIPE, np.random.default_rng([1, 2, 3]), CONFIG)
    for got, want in zip(targets, expected):
        assert torch.equal(got["labels"], want["labels"]) and torch.allclose(got["boxes"], want["boxes"])
    rng = np.random.default_rng([1, 2, 3])
    views = [draw_view(rng, RECIPE.scales, RECIPE.p_augment) for _ in indices]
    for b, (i, view) in enumerate(zip(indices, views)):
        with torch.no_grad():
            alone = d.model.backbone[0].body(viewed(int(i), view))[0]
        h, w = alone.shape[1:]
        assert alone.abs().max() > 1  # real features, not a dead network's zeros
        assert torch.allclose(features[b, :, :h, :w], alone, atol=2e-2, rtol=1e-2)  # float16 storage
        assert not mask[b, :h, :w].any() and mask[b, h:, :].all() and mask[b, :, w:].all()
        assert (features[b, :, h:, :] == 0).all() and (features[b, :, :, w:] == 0).all()


def test_decoding_stored_features_gives_the_models_outputs():
    d = detector()
    d.model.eval()
    cache = FeatureCache(d.model, SAMPLES, CONFIG, RECIPE)
    features, mask, _ = cache.batch(np.array([2]), np.random.default_rng(0), torch.device("cpu"))
    view = draw_view(np.random.default_rng(0), RECIPE.scales, RECIPE.p_augment)
    with torch.no_grad():
        direct = d.model(viewed(2, view))
        decoded = d.model.decode(features, mask)
    assert torch.allclose(decoded["pred_boxes"], direct["pred_boxes"], atol=1e-2)
    assert torch.allclose(decoded["pred_logits"], direct["pred_logits"], atol=5e-2)


def test_each_view_runs_the_backbone_once():
    d = detector()
    cache = FeatureCache(d.model, SAMPLES, CONFIG, RECIPE)
    drawn = set()
    for step in range(40):
        rng = np.random.default_rng([0, step])
        indices = np.random.default_rng(step).choice(len(SAMPLES), 3, replace=False)
        cache.batch(indices, rng, torch.device("cpu"))
        rng = np.random.default_rng([0, step])
        drawn |= {(int(i), draw_view(rng, RECIPE.scales, RECIPE.p_augment)) for i in indices}
    assert cache.computed == len(cache.views) == len(drawn)
    assert len(drawn) <= len(SAMPLES) * (1 + 2 * len(RECIPE.scales)) < 40 * 3


def test_a_view_over_the_memory_cap_is_computed_each_time_it_is_drawn():
    d = detector()
    cache = FeatureCache(d.model, SAMPLES, CONFIG, RECIPE, max_bytes=0)
    for _ in range(2):
        cache.batch(np.array([0]), np.random.default_rng(7), torch.device("cpu"))
    assert cache.views == {} and cache.computed == 2


def test_training_on_stored_features_trains_what_follows_the_backbone_repeatably(tmp_path):
    start = backbone_weights(detector())
    a = train(detector(), SAMPLES, RECIPE, workdir=tmp_path / "a", seed=3)
    b = train(detector(), SAMPLES, RECIPE, workdir=tmp_path / "b", seed=3)
    assert all(torch.equal(x, y) for x, y in zip(weights(a), weights(b)))
    assert all(torch.equal(x, y) for x, y in zip(backbone_weights(a), start))
    fresh = detector()
    assert not torch.equal(a.model.input_proj.weight, fresh.model.input_proj.weight)
    assert not torch.equal(a.model.class_embed.weight, fresh.model.class_embed.weight)


def test_a_stopped_run_on_stored_features_resumes_to_the_same_weights(tmp_path):
    whole = train(detector(), SAMPLES, RECIPE, workdir=tmp_path / "whole", seed=1)

    def stop_at_step_3(progress):
        if progress.step == 3 and not progress.epoch_done:
            raise Stop

    train(detector(), SAMPLES, RECIPE, workdir=tmp_path / "parts", seed=1, callback=stop_at_step_3)
    resumed = train(detector(), SAMPLES, RECIPE, workdir=tmp_path / "parts", seed=1)
    assert all(torch.equal(x, y) for x, y in zip(weights(whole), weights(resumed)))


@pytest.mark.parametrize("view", [View(), View(True, 112), View(False, 96)])
def test_a_view_is_what_augment_draws(view):
    """draw_view and apply_view split models.data.augment without changing its randomness."""
    from models.data import augment

    for seed in range(30):
        drawn = draw_view(np.random.default_rng(seed), RECIPE.scales, RECIPE.p_augment)
        if drawn != view:
            continue
        image, boxes = augment(SAMPLES[0].rgb(), SAMPLES[0].boxes, np.random.default_rng(seed), RECIPE.scales,
                               RECIPE.max_size, RECIPE.p_augment)
        want_image, want_boxes = apply_view(SAMPLES[0].rgb(), SAMPLES[0].boxes, view, RECIPE.max_size)
        assert np.array_equal(image, want_image) and np.allclose(boxes, want_boxes)
        return
    pytest.fail(f"no seed under 30 draws {view}")


def test_the_quick_mnv2_oid_fine_tune_trains_on_stored_features_and_the_default_does_not():
    from models.backbone import freeze_up_to_stride
    from models.recipes import named_recipe

    for recipe, stored in ((named_recipe("mnv2-oid-qd-frozen"), True), (qualified_recipe("mnv2-oid"), False)):
        d = detector()
        freeze_up_to_stride(d.model.backbone[0], recipe.frozen_stride)
        assert caches_features(d.model, recipe) is stored
