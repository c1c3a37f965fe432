"""MobileNetV2 (width 1.0) backbone with the weights of a detector trained on Open Images V4:
the feature extractor of the SSD-MobileNetV2 that npm's `@mediapipe/objectron` packs
(models/objectron.py reads it out of the package).

The file has its BatchNorm folded into the convolutions, so every convolution here has a bias and
no normalisation follows it: the statistics are frozen by construction. The weights were trained
in TensorFlow: convolutions pad as "SAME" (models/efficientnet.py's `SameConv2d`), ReLU6, and
inputs normalised to -1..1, (pixel - 127.5) / 127.5 (`config.pixel_norm` "minus_one_to_one").
"""
from __future__ import annotations

import torch.nn.functional as F
from torch import Tensor, nn

from models.config import DetrConfig, ModelError
from models.efficientnet import SameConv2d, stack_stages

# (expansion, output channels, repeats, first stride) per stage, as in the MobileNetV2 paper;
# the stem has 32 channels, the head 1280. Block indices: 0 | 1-2 | 3-5 | 6-9 | 10-12 | 13-15 | 16.
STAGES = ((1, 16, 1, 1), (6, 24, 2, 2), (6, 32, 3, 2), (6, 64, 4, 2), (6, 96, 3, 1), (6, 160, 3, 2),
          (6, 320, 1, 1))
STEM_CHANNELS, HEAD_CHANNELS = 32, 1280
# Stride 16: the last block before the stride-32 stage (96 channels); stride 32: the 1x1 head.
FEATURE_CHANNELS = {16: 96, 32: HEAD_CHANNELS}


def conv(cin: int, cout: int, kernel: int = 1, stride: int = 1, groups: int = 1) -> nn.Conv2d:
    """A biased convolution (BatchNorm folded into it), TensorFlow's padding for kernels above 1."""
    if kernel == 1:
        return nn.Conv2d(cin, cout, 1, bias=True)
    layer = SameConv2d(cin, cout, kernel, stride, groups=groups)
    # The bias is added after construction (zeros; the weights file or the init below sets it):
    # nn.Conv2d would draw one from the seeded stream and change every later layer's weights.
    layer.bias = nn.Parameter(layer.weight.new_zeros(cout))
    return layer


class InvertedResidual(nn.Module):
    """1x1 expansion (absent at expansion 1), depthwise 3x3, linear 1x1 projection; the input is
    added back when the shape is unchanged."""

    def __init__(self, cin: int, cout: int, stride: int, expansion: int):
        super().__init__()
        mid = cin * expansion
        self.expand = conv(cin, mid) if expansion != 1 else None
        self.depthwise = conv(mid, mid, 3, stride, groups=mid)
        self.project = conv(mid, cout)
        self.residual = stride == 1 and cin == cout

    def forward(self, x: Tensor) -> Tensor:
        out = F.relu6(self.expand(x)) if self.expand is not None else x
        out = self.project(F.relu6(self.depthwise(out)))
        return out + x if self.residual else out


class MobileNetV2(nn.Module):
    """Stem, 17 blocks and the head up to `feature_stride` (16 or 32); no classifier.

    forward: x [B, 3, H, W] -> [B, C, ceil(H / stride), ceil(W / stride)], C = FEATURE_CHANNELS.
    """

    def __init__(self, config: DetrConfig):
        super().__init__()
        if config.feature_stride not in FEATURE_CHANNELS:
            raise ModelError(f"feature_stride {config.feature_stride} for a MobileNetV2; use 16 or 32")
        self.stem = conv(3, STEM_CHANNELS, 3, 2)
        stages = [(repeats, first_stride, cout, lambda cin, cout, s, e=expansion: InvertedResidual(cin, cout, s, e))
                  for expansion, cout, repeats, first_stride in STAGES]
        self.blocks, self.block_strides, cin = stack_stages(stages, STEM_CHANNELS, config.feature_stride)
        self.head = conv(cin, HEAD_CHANNELS) if config.feature_stride == 32 else None
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out")
                nn.init.zeros_(m.bias)

    def forward(self, x: Tensor) -> Tensor:
        x = F.relu6(self.stem(x))
        for block in self.blocks:
            x = block(x)
        return F.relu6(self.head(x)) if self.head is not None else x

    def prefixes_up_to_stride(self, stride: int) -> tuple[str, ...]:
        """Parameter-name prefixes of the layers whose output stride is at most `stride`."""
        if stride <= 0:
            return ()
        prefixes = ["stem."] + [f"blocks.{i}." for i, s in enumerate(self.block_strides) if s <= stride]
        if stride >= 32 and self.head is not None:
            prefixes.append("head.")
        return tuple(prefixes)

    def convs_in_graph_order(self) -> list[nn.Conv2d]:
        """Every convolution in the order the forward pass runs them (how the tflite file lists them)."""
        layers = [self.stem]
        for block in self.blocks:
            layers += [m for m in (block.expand, block.depthwise, block.project) if m is not None]
        return layers + ([self.head] if self.head is not None else [])
