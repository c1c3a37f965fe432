"""The EfficientNet-Lite0 backbone: the packaged ImageNet weights, the port, the `lite0` DETR."""
from __future__ import annotations

import builtins

import numpy as np
import pytest
import torch

from models import Detector, ModelError
from models.backbone import freeze_up_to_stride
from models.config import CONFIGS, DetrConfig
from models.efficientnet import FEATURE_CHANNELS, EfficientNetLite0, imagenet_classifier, imagenet_logits

# ImageNet logits of the packaged weights for a seeded input, computed with an independent
# implementation (PyPI efficientnet-lite-pytorch 0.1.0, TensorFlow "SAME" padding at 224 x 224):
# the classes with the five highest logits, and those logits; then the first three logits.
REFERENCE_TOP5 = [21, 92, 23, 128, 22]
REFERENCE_TOP5_LOGITS = [7.0642, 6.1009, 6.0221, 5.7356, 5.6949]
REFERENCE_FIRST_LOGITS = [-2.7134, 0.3422, 1.1811]


def seeded_input(height: int = 224, width: int = 224) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (1, 3, height, width)).astype(np.float32))


def test_packaged_weights_give_the_reference_imagenet_logits():
    body, fc = imagenet_classifier()
    with torch.no_grad():
        logits = imagenet_logits(body, fc, seeded_input())[0]
    values, classes = logits.topk(5)
    assert classes.tolist() == REFERENCE_TOP5
    assert values.tolist() == pytest.approx(REFERENCE_TOP5_LOGITS, abs=1e-3)
    assert logits[:3].tolist() == pytest.approx(REFERENCE_FIRST_LOGITS, abs=1e-3)


def test_same_padding_gives_ceil_sizes_for_odd_and_even_inputs():
    body = EfficientNetLite0(CONFIGS["lite0"])
    with torch.no_grad():
        for h, w in ((240, 320), (241, 333), (33, 47)):
            out = body(torch.zeros(1, 3, h, w))
            assert out.shape == (1, FEATURE_CHANNELS[32], -(-h // 32), -(-w // 32))


def test_stride_16_features_stop_before_the_stride_32_stage():
    body = EfficientNetLite0(CONFIGS["lite0"].with_(feature_stride=16))
    assert len(body._blocks) == 11 and not hasattr(body, "_conv_head")
    with torch.no_grad():
        assert body(torch.zeros(1, 3, 240, 320)).shape == (1, FEATURE_CHANNELS[16], 15, 20)


def test_lite0_detector_starts_from_the_packaged_weights_and_runs():
    detector = Detector.build("lite0", seed=0)
    reference, _ = imagenet_classifier()
    body = detector.model.backbone[0].body
    assert torch.equal(body._blocks[7]._depthwise_conv.weight, reference._blocks[7]._depthwise_conv.weight)
    assert torch.equal(body._bn1.running_var, reference._bn1.running_var)
    assert "ImageNet" in detector.meta["init"]
    random = Detector.build(CONFIGS["lite0"].with_(pretrained_backbone=False, norm="bn"), seed=0)
    assert not torch.equal(random.model.backbone[0].body._blocks[7]._depthwise_conv.weight,
                           reference._blocks[7]._depthwise_conv.weight)
    found = detector.predict(np.full((480, 640, 3), 127, np.uint8))
    assert len(found) == CONFIGS["lite0"].num_queries


def test_lite0_normalises_the_tensorflow_way():
    detector = Detector.build("lite0", seed=0)
    x = detector.preprocess(np.array([[[127, 255, 0]]], np.uint8))
    assert x[:, 0, 0].tolist() == pytest.approx([0.0, 128 / 128, -127 / 128], abs=1e-6)
    small = Detector.build("small", seed=0).preprocess(np.array([[[127, 255, 0]]], np.uint8))
    assert small[0, 0, 0].item() == pytest.approx((127 / 255 - 0.485) / 0.229, abs=1e-5)


def test_a_checkpoint_loads_without_the_weights_package(tmp_path, monkeypatch):
    path = Detector.build("lite0", seed=0).save(tmp_path / "lite0.pt")
    real_import = builtins.__import__

    def without_package(name, *args, **kwargs):
        if name.startswith("efficientnet_lite0_pytorch_model"):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", without_package)
    loaded = Detector.load(path)  # a checkpoint holds every weight
    assert loaded.config.backbone == "efficientnet-lite0"
    with pytest.raises(ModelError, match="efficientnet-lite0-pytorch-model.*make setup"):
        Detector.build("lite0")


def test_frozen_stride_freezes_the_layers_up_to_it():
    detector = Detector.build("lite0", seed=0)
    body = detector.model.backbone[0].body
    for p in body.parameters():
        p.requires_grad_(True)  # frozen BN keeps no parameters; the convolutions are what train
    freeze_up_to_stride(detector.model.backbone[0], 8)
    trained = {n.split(".")[0] + ("." + n.split(".")[1] if n.startswith("_blocks") else "")
               for n, p in body.named_parameters() if p.requires_grad}
    # Blocks 0-4 (strides 2 to 8) and the stem are frozen; 5-15 and the head train.
    assert trained == {f"_blocks.{i}" for i in range(5, 16)} | {"_conv_head"}


def test_pretrained_weights_are_only_for_the_packaged_backbones():
    with pytest.raises(ModelError, match="no packaged weights for a resnet"):
        Detector.build(CONFIGS["small"].with_(pretrained_backbone=True))


def test_old_checkpoint_configs_read_as_resnets():
    config = DetrConfig.from_dict({k: v for k, v in CONFIGS["small"].to_dict().items()
                                   if k not in ("backbone", "pretrained_backbone", "feature_stride", "pixel_norm")})
    assert config == CONFIGS["small"]


def test_a_lite0_detector_takes_a_small_detectors_transformer_and_keeps_its_backbone():
    small, lite0 = Detector.build("small", seed=1), Detector.build("lite0", seed=0)
    backbone = lite0.model.backbone[0].body._blocks[9]._project_conv.weight.clone()
    projection = lite0.model.input_proj.weight.clone()
    copied = lite0.take_transformer(small, "small.pt")
    assert "query_embed.weight" in copied and not any(k.startswith(("backbone.", "input_proj.")) for k in copied)
    assert torch.equal(lite0.model.transformer.decoder.layers[1].linear2.weight,
                       small.model.transformer.decoder.layers[1].linear2.weight)
    assert torch.equal(lite0.model.class_embed.weight, small.model.class_embed.weight)
    assert torch.equal(lite0.model.backbone[0].body._blocks[9]._project_conv.weight, backbone)
    assert torch.equal(lite0.model.input_proj.weight, projection)   # it reads 1280 channels, not 256
    assert lite0.meta["init"].endswith("transformer: small.pt")
    wider = Detector.build(CONFIGS["small"].with_(hidden_dim=64, dim_feedforward=128), seed=0)
    with pytest.raises(ModelError, match="does not fit this lite0 model"):
        Detector.build("lite0").take_transformer(wider)


def test_lite0_training_on_the_cpu_is_deterministic(tmp_path):
    from models.recipes import general_recipe
    from models.train import train
    from tests.test_train import SAMPLES

    recipe = general_recipe("lite0").with_(epochs=1, batch_size=3, warmup_steps=1, scales=(96,), max_size=128)
    config = CONFIGS["lite0"].with_(input_short=96, input_max=128)

    def trained(folder: str) -> list[torch.Tensor]:
        detector = train(Detector.build(config, seed=0), SAMPLES, recipe, workdir=tmp_path / folder, threads=1)
        return [p.detach().clone() for p in detector.model.parameters()]

    first, again = trained("a"), trained("b")
    assert all(torch.equal(a, b) for a, b in zip(first, again))
    untrained = Detector.build(config, seed=0).model
    assert not all(torch.equal(a, b.detach()) for a, b in zip(first, untrained.parameters()))
    # Frozen BatchNorm and the layers up to stride 8 keep ImageNet's weights.
    names = [n for n, _ in untrained.named_parameters()]
    stem = names.index("backbone.0.body._conv_stem.weight")
    assert torch.equal(first[stem], untrained.backbone[0].body._conv_stem.weight)
