"""Backbones: a ResNet (torchvision's layout and parameter names, so official weights load) or an
EfficientNet-Lite0 (models/efficientnet.py), chosen by `config.backbone`.

The official DETR wraps torchvision's ResNet in `backbone.0.body`; torchvision is not part of
this project, so the ResNet is written here with the same names: `conv1`, `bn1`, `layer1..4`,
each block `conv1..3`, `bn1..3`, `downsample.0/1`.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from models.config import DetrConfig, ModelError
from models.norms import make_norm


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, inplanes: int, planes: int, stride: int, norm: str):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 3, stride, 1, bias=False)
        self.bn1 = make_norm(norm, planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, 1, 1, bias=False)
        self.bn2 = make_norm(norm, planes)
        self.downsample = _downsample(inplanes, planes, stride, norm)

    def forward(self, x: Tensor) -> Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = F.relu(self.bn1(self.conv1(x)), inplace=True)
        return F.relu(self.bn2(self.conv2(out)) + identity, inplace=True)


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, inplanes: int, planes: int, stride: int, norm: str):
        super().__init__()
        self.conv1 = nn.Conv2d(inplanes, planes, 1, bias=False)
        self.bn1 = make_norm(norm, planes)
        self.conv2 = nn.Conv2d(planes, planes, 3, stride, 1, bias=False)  # stride on the 3x3 (v1.5)
        self.bn2 = make_norm(norm, planes)
        self.conv3 = nn.Conv2d(planes, planes * 4, 1, bias=False)
        self.bn3 = make_norm(norm, planes * 4)
        self.downsample = _downsample(inplanes, planes * 4, stride, norm)

    def forward(self, x: Tensor) -> Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = F.relu(self.bn1(self.conv1(x)), inplace=True)
        out = F.relu(self.bn2(self.conv2(out)), inplace=True)
        return F.relu(self.bn3(self.conv3(out)) + identity, inplace=True)


def _downsample(inplanes: int, outplanes: int, stride: int, norm: str) -> nn.Sequential | None:
    if stride == 1 and inplanes == outplanes:
        return None
    return nn.Sequential(nn.Conv2d(inplanes, outplanes, 1, stride, bias=False), make_norm(norm, outplanes))


class ResNetBody(nn.Module):
    """Stem + four stages; output stride 32."""

    def __init__(self, config: DetrConfig):
        super().__init__()
        block = {"basic": BasicBlock, "bottleneck": Bottleneck}.get(config.block)
        if block is None:
            raise ModelError(f"unknown backbone block {config.block!r}; use basic or bottleneck")
        stem = config.widths[0]
        self.conv1 = nn.Conv2d(3, stem, 7, 2, 3, bias=False)
        self.bn1 = make_norm(config.norm, stem)
        inplanes = stem
        for index, (depth, width) in enumerate(zip(config.depths, config.widths)):
            blocks = []
            for b in range(depth):
                stride = 2 if (b == 0 and index > 0) else 1
                blocks.append(block(inplanes, width, stride, config.norm))
                inplanes = width * block.expansion
            self.add_module(f"layer{index + 1}", nn.Sequential(*blocks))
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: Tensor) -> Tensor:
        """x: [B, 3, H, W] -> [B, C, H/32, W/32]."""
        x = F.relu(self.bn1(self.conv1(x)), inplace=True)
        x = F.max_pool2d(x, 3, 2, 1)
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))

    def prefixes_up_to_stride(self, stride: int) -> tuple[str, ...]:
        """Parameter-name prefixes of the layers whose output stride is at most `stride`
        (the stem and layer1 are at 4, layer2 at 8, layer3 at 16, layer4 at 32)."""
        if stride <= 0:
            return ()
        stages = {4: "layer1", 8: "layer2", 16: "layer3", 32: "layer4"}
        return ("conv1", "bn1", *(f"{name}." for s, name in stages.items() if s <= stride))


class Backbone(nn.Module):
    """`backbone.0` of the official model: the ResNet body plus the padding mask at its stride."""

    def __init__(self, config: DetrConfig):
        super().__init__()
        self.body = build_body(config)
        self.num_channels = config.num_channels

    def forward(self, x: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
        """x: [B, 3, H, W], mask: [B, H, W] (True = padding) -> features [B, C, h, w], mask [B, h, w]."""
        features = self.body(x)
        mask = F.interpolate(mask[None].float(), size=features.shape[-2:])[0].to(torch.bool)
        return features, mask


def build_body(config: DetrConfig) -> nn.Module:
    if config.backbone == "resnet":
        if config.feature_stride != 32:
            raise ModelError(f"feature_stride {config.feature_stride}: the ResNet backbone gives stride 32 only")
        return ResNetBody(config)
    if config.backbone == "efficientnet-lite0":
        from models.efficientnet import EfficientNetLite0

        return EfficientNetLite0(config)
    if config.backbone == "mobilenet-v2":
        from models.mobilenet_v2 import MobileNetV2

        return MobileNetV2(config)
    raise ModelError(f"unknown backbone {config.backbone!r}; use resnet, efficientnet-lite0 or mobilenet-v2")


def load_pretrained(body: nn.Module, backbone: str) -> str:
    """Copy the packaged pretrained weights into a fresh `body`; returns where they came from."""
    if backbone == "efficientnet-lite0":
        from models.efficientnet import WEIGHTS_PACKAGE, load_imagenet_weights

        load_imagenet_weights(body)
        return f"backbone: ImageNet-1k weights of PyPI {WEIGHTS_PACKAGE}"
    if backbone == "mobilenet-v2":
        from models.objectron import PACKAGE, VERSION, load_open_images_weights

        load_open_images_weights(body)
        return f"backbone: Open Images V4 SSD-MobileNetV2 weights of npm {PACKAGE}@{VERSION}"
    raise ModelError(f"no packaged weights for a {backbone} backbone; set pretrained_backbone False "
                     "or use backbone efficientnet-lite0 or mobilenet-v2")


def freeze_up_to_stride(backbone: Backbone, stride: int) -> None:
    """Stop training the backbone's layers whose output stride is at most `stride`: 4 is the
    stem (for the ResNet: conv1, bn1 and layer1, as the paper's code freezes), 32 the whole
    backbone, 0 nothing."""
    prefixes = backbone.body.prefixes_up_to_stride(stride)
    for name, parameter in backbone.body.named_parameters():
        if name.startswith(prefixes):
            parameter.requires_grad_(False)
