"""The backbones' normalisation layers: frozen statistics for pretrained weights, real ones for random."""
from __future__ import annotations

import torch
from torch import Tensor, nn

from models.config import ModelError


class FrozenBatchNorm2d(nn.Module):
    """BatchNorm with fixed statistics and affine parameters (buffers, not parameters).

    For pretrained backbones only: with random weights it normalises nothing.
    """

    def __init__(self, n: int, eps: float = 1e-5):
        super().__init__()
        self.eps = eps
        self.register_buffer("weight", torch.ones(n))
        self.register_buffer("bias", torch.zeros(n))
        self.register_buffer("running_mean", torch.zeros(n))
        self.register_buffer("running_var", torch.ones(n))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # A trained BatchNorm's counter has no use once its statistics are frozen.
        state_dict.pop(prefix + "num_batches_tracked", None)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def forward(self, x: Tensor) -> Tensor:
        scale = self.weight * (self.running_var + self.eps).rsqrt()
        bias = self.bias - self.running_mean * scale
        return x * scale[None, :, None, None] + bias[None, :, None, None]


def make_norm(kind: str, channels: int, eps: float = 1e-5) -> nn.Module:
    """kind: "frozen_bn" (pretrained weights), "bn" (trainable BatchNorm) or "gn" (GroupNorm)."""
    if kind == "frozen_bn":
        return FrozenBatchNorm2d(channels, eps)
    if kind == "bn":
        return nn.BatchNorm2d(channels, eps=eps)
    if kind == "gn":
        return nn.GroupNorm(min(32, channels // 4), channels, eps=eps)
    raise ModelError(f"unknown backbone norm {kind!r}; use frozen_bn, bn or gn")
