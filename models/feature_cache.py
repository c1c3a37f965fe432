"""A fixed backbone's features, computed once per training view and kept for every epoch.

When a recipe freezes the whole backbone (`frozen_stride` 32) and the backbone has nothing that
changes with training mode (its BatchNorm frozen or folded, no dropout), its output for an image
depends only on the image's view (models.data.View: mirrored or not, which shorter side): the
paper's augmentation gives each image at most 1 + 2 x len(scales) of them. So a fine-tune of
forty epochs runs the backbone's forward pass about ten times per image instead of forty,
and never its backward pass. On a CPU that is most of a step's time for a pretrained backbone.

Each view's features are computed on the image alone, as the robot runs it (a batch pads the
images to one size, which changes the features near a smaller image's right and bottom edges),
and batched by padding the features, masked. They are stored as float16, up to `max_bytes`;
views beyond that are computed each time they are drawn.
"""
from __future__ import annotations

import copy

import numpy as np
import torch
from torch import Tensor, nn

from models.config import DetrConfig
from models.data import Sample, View, apply_view, collate, draw_view, normalise, resize_to, target
from models.recipes import Recipe

MAX_BYTES = 2 * 1024 ** 3  # some 7,500 views of a 1280-channel stride-32 backbone (650 images)


def caches_features(model: nn.Module, recipe: Recipe) -> bool:
    """Whether training `model` with `recipe` can use stored backbone features: no backbone
    parameter trains, none of its layers behaves differently in training mode, and the recipe's
    only augmentation is the paper's (crops and camera effects draw continuous pixels)."""
    body = model.backbone[0]
    fixed = not any(p.requires_grad for p in body.parameters()) and not any(
        isinstance(m, (nn.modules.batchnorm._BatchNorm, nn.Dropout)) for m in body.modules())
    return fixed and not recipe.p_crop and not recipe.p_camera


class FeatureCache:
    """Backbone features of a training pool's views: `batch` gives what `make_batch` and the
    backbone together would, for the images `indices` of `pool`."""

    def __init__(self, model: nn.Module, pool: list[Sample], config: DetrConfig, recipe: Recipe,
                 max_bytes: int = MAX_BYTES):
        # A copy in the channels-last layout, in which a CPU runs the depthwise convolutions of a
        # mobile backbone about 1.5 times as fast; the model's own stays as it is (it is saved).
        self.body = copy.deepcopy(model.backbone[0].body).to(memory_format=torch.channels_last)
        self.pool, self.config, self.recipe = pool, config, recipe
        self.max_bytes, self.stored_bytes = max_bytes, 0
        self.views: dict[tuple[int, View], tuple[Tensor, dict]] = {}
        self.computed = 0  # backbone passes run (a view not stored is run each time it is drawn)

    def view(self, index: int, view: View, device: torch.device) -> tuple[Tensor, dict]:
        """Features [C, h, w] (float16) and the target of pool image `index` as `view` shows it."""
        key = (index, view)
        if key in self.views:
            return self.views[key]
        sample = self.pool[index]
        rgb, boxes = resize_to(sample.rgb(), sample.boxes, self.config.input_short, self.config.input_max)
        rgb, boxes = apply_view(rgb, boxes, view, self.recipe.max_size)
        x = normalise(rgb, self.config.pixel_mean_std)[None].to(device, memory_format=torch.channels_last)
        with torch.no_grad():
            features = self.body(x)[0].to(torch.float16).contiguous().cpu()
        self.computed += 1
        entry = features, target(boxes, sample.labels, rgb.shape[0], rgb.shape[1])
        size = features.numel() * features.element_size()
        if self.stored_bytes + size <= self.max_bytes:
            self.views[key], self.stored_bytes = entry, self.stored_bytes + size
        return entry

    def batch(self, indices: np.ndarray, rng: np.random.Generator,
              device: torch.device) -> tuple[Tensor, Tensor, list[dict]]:
        """One training batch: each image's view drawn as `make_batch` draws it -> features
        [B, C, h, w] (float32, zero where padded), mask [B, h, w] (True = padding), targets."""
        entries = [self.view(int(i), draw_view(rng, self.recipe.scales, self.recipe.p_augment), device)
                   for i in indices]
        features, mask = collate([feature.float() for feature, _ in entries])
        return features.to(device), mask.to(device), [t for _, t in entries]
