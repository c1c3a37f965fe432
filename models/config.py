"""Model configurations as plain data.

`r50` is the paper's model with the official checkpoint's exact parameter names and shapes.
`small` is the CPU configuration: the same code with smaller numbers, plus the convergence
accelerators it needs to train from random weights on a CPU switched on (each one a field, so an
ablation turns it off). `lite0` is `small`'s transformer on an EfficientNet-Lite0 backbone whose
ImageNet weights come from a PyPI package (models/efficientnet.py); `mnv2-oid` the same transformer
on the MobileNetV2 of an Open Images detector that an npm package carries (models/objectron.py).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any


class ModelError(Exception):
    """Bad input to `models` (a wrong checkpoint, config name or sample): the message says how to fix it."""


class PlainData:
    """A frozen dataclass kept as JSON (in checkpoints, settings, job payloads): `to_dict`,
    `with_`, and `from_fields`, which turns JSON's lists back into tuples and refuses fields the
    class does not have."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def with_(self, **changes: Any):
        return replace(self, **changes)

    @classmethod
    def from_fields(cls, data: dict[str, Any], unknown: str):
        """cls(**data); ModelError naming the unknown fields, followed by `unknown` (what to do)."""
        extra = sorted(set(data) - set(cls.__dataclass_fields__))
        if extra:
            raise ModelError(f"unknown {cls.KIND} fields {extra}; {unknown}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


LEGACY_POSITION_OFFSET = -0.5

# Input normalisation by name: per-channel (mean, std) of RGB in 0..1. "imagenet" is torchvision's
# (the ResNets); "tensorflow" is (pixel - 127) / 128, as the EfficientNet-Lite weights were trained.
PIXEL_NORMS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "imagenet": ((0.485, 0.456, 0.406), (0.229, 0.224, 0.225)),
    "tensorflow": ((127 / 255,) * 3, (128 / 255,) * 3),
    # (pixel - 127.5) / 127.5: TensorFlow's object-detection models (the Open Images MobileNetV2).
    "minus_one_to_one": ((0.5,) * 3, (0.5,) * 3),
}


@dataclass(frozen=True)
class DetrConfig(PlainData):
    KIND = "model config"
    name: str = "r50"
    # Backbone: "resnet" (the fields below), "efficientnet-lite0" (fixed widths; models/efficientnet.py)
    # or "mobilenet-v2" (fixed widths; models/mobilenet_v2.py).
    backbone: str = "resnet"
    # Detector.build loads the backbone's pretrained weights from their package (a fresh model only:
    # a checkpoint holds every weight): ImageNet for the EfficientNet, Open Images detection for the
    # MobileNetV2. False: random weights, for the ablation.
    pretrained_backbone: bool = False
    # The backbone's output stride the transformer reads: 32, or 16 for the EfficientNet and the MobileNetV2.
    feature_stride: int = 32
    # Input normalisation, a key of PIXEL_NORMS: what the backbone's weights were trained with.
    pixel_norm: str = "imagenet"
    # ResNet: `block` blocks, `widths` channels per stage (before expansion).
    block: str = "bottleneck"                 # "bottleneck" (ResNet-50) | "basic" (ResNet-18 style)
    depths: tuple[int, ...] = (3, 4, 6, 3)
    widths: tuple[int, ...] = (64, 128, 256, 512)
    # "frozen_bn" for pretrained weights (the official code); random weights need a real
    # normalisation: "bn" (trainable BatchNorm) or "gn" (GroupNorm, batch-size independent).
    norm: str = "frozen_bn"
    # Transformer.
    hidden_dim: int = 256
    nheads: int = 8
    enc_layers: int = 6
    dec_layers: int = 6
    dim_feedforward: int = 2048
    dropout: float = 0.1
    num_queries: int = 10
    num_classes: int = 2                      # closed=0, open=1; the head has one more (no-object)
    # Training-only query groups (Group DETR): `num_groups` independent sets of `num_queries`,
    # each matched one-to-one; a self-attention mask keeps them apart; inference uses group 0.
    num_groups: int = 1
    # Learned anchor boxes as queries, refined layer by layer (DAB-DETR style positional queries).
    anchor_queries: bool = False
    # Training-only dense auxiliary loss on the encoder tokens (models/dense.py).
    dense_aux: bool = False
    # Sine position encoding: added to each cell's index before normalising. 0 is the official
    # DETR (r50 must equal it); the small detectors were trained with -0.5 (Deformable DETR's).
    position_offset: float = 0.0
    # Input: the shorter image side the detector resizes to at inference (and the longest cap).
    input_short: int = 480
    input_max: int = 800

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "DetrConfig":
        # A checkpoint without the field uses -0.5; without a backbone field it is a ResNet.
        values = {"position_offset": LEGACY_POSITION_OFFSET, **data}
        return cls.from_fields(values, "this checkpoint is from a newer doorqual")

    @property
    def num_channels(self) -> int:
        """Channels of the backbone's features (what `input_proj` reads)."""
        if self.backbone == "efficientnet-lite0":
            from models.efficientnet import FEATURE_CHANNELS

            return FEATURE_CHANNELS[self.feature_stride]
        if self.backbone == "mobilenet-v2":
            from models.mobilenet_v2 import FEATURE_CHANNELS

            return FEATURE_CHANNELS[self.feature_stride]
        return self.widths[-1] * (4 if self.block == "bottleneck" else 1)

    @property
    def pixel_mean_std(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """(mean, std) per RGB channel in 0..1 (PIXEL_NORMS[pixel_norm])."""
        if self.pixel_norm not in PIXEL_NORMS:
            raise ModelError(f"unknown pixel_norm {self.pixel_norm!r}; use one of {sorted(PIXEL_NORMS)}")
        return PIXEL_NORMS[self.pixel_norm]


CONFIGS: dict[str, DetrConfig] = {
    "r50": DetrConfig(),
    # Chosen by measurement (bench/detr.py, docs/general-detector/accelerators.md): ~2.5 M parameters at
    # the robot camera's 320x240. From random weights: trainable BatchNorm (frozen BN would
    # normalise nothing) and 4 query groups during training; anchor queries measured slower
    # here, so they stay a switch, off.
    "small": DetrConfig(
        name="small", block="basic", depths=(1, 1, 2, 1), widths=(32, 64, 128, 256), norm="bn",
        hidden_dim=128, nheads=4, enc_layers=2, dec_layers=2, dim_feedforward=512, dropout=0.0,
        num_queries=10, num_groups=4, anchor_queries=False, dense_aux=True, input_short=240, input_max=320,
        position_offset=LEGACY_POSITION_OFFSET,
    ),
}
# The small transformer on ImageNet features: frozen BatchNorm (the statistics come with the
# weights), TensorFlow's normalisation, the 1280-channel head at stride 32.
CONFIGS["lite0"] = CONFIGS["small"].with_(
    name="lite0", backbone="efficientnet-lite0", pretrained_backbone=True, norm="frozen_bn",
    pixel_norm="tensorflow", feature_stride=32, block="", depths=(), widths=(),
)
# The same on the feature extractor of an SSD trained on Open Images V4 (models/objectron.py):
# BatchNorm folded into its convolutions, inputs to -1..1, the 1280-channel head at stride 32.
CONFIGS["mnv2-oid"] = CONFIGS["lite0"].with_(name="mnv2-oid", backbone="mobilenet-v2", pixel_norm="minus_one_to_one")


def get_config(config: "str | DetrConfig") -> DetrConfig:
    if isinstance(config, DetrConfig):
        return config
    if config not in CONFIGS:
        raise ModelError(f"unknown model config {config!r}; choose one of {sorted(CONFIGS)}")
    return CONFIGS[config]
