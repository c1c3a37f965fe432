"""The MobileNetV2 backbone on Open Images weights: the packaged file, the port, the `mnv2-oid` DETR."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from models import Detector, ModelError
from models.backbone import freeze_up_to_stride
from models.config import CONFIGS
from models.mobilenet_v2 import FEATURE_CHANNELS, MobileNetV2
from models.objectron import feature_extractor_convolutions, load_open_images_weights, tflite_file

# The 1280-channel features of the packaged SSD's feature extractor for a seeded input at its own
# 300 x 300, computed by an independent implementation (the TensorFlow Lite interpreter of PyPI
# ai-edge-litert 2.4.1, without delegates, on the cut-out file): averaged over the 10 x 10 cells,
# the channels with the five highest means and those means; the first three means; the first
# three channels of cell (3, 7).
REFERENCE_TOP5 = [15, 367, 684, 858, 671]
REFERENCE_TOP5_MEANS = [1.6852, 1.5048, 1.4078, 1.2900, 1.2201]
REFERENCE_FIRST_MEANS = [1.0424, 0.0665, 0.1089]
REFERENCE_CELL_3_7 = [1.3802, 0.0, 0.2049]


def packaged_body() -> MobileNetV2:
    body = MobileNetV2(CONFIGS["mnv2-oid"])
    load_open_images_weights(body)
    return body.eval()


def test_packaged_weights_give_the_reference_features():
    x = torch.from_numpy(np.random.default_rng(0).uniform(-1, 1, (1, 3, 300, 300)).astype(np.float32))
    with torch.no_grad():
        features = packaged_body()(x)[0]  # [1280, 10, 10]
    means = features.mean(dim=(1, 2))
    values, channels = means.topk(5)
    assert channels.tolist() == REFERENCE_TOP5
    assert values.tolist() == pytest.approx(REFERENCE_TOP5_MEANS, abs=1e-3)
    assert means[:3].tolist() == pytest.approx(REFERENCE_FIRST_MEANS, abs=1e-3)
    assert features[:3, 3, 7].tolist() == pytest.approx(REFERENCE_CELL_3_7, abs=1e-3)


def test_the_file_holds_a_mobilenet_v2_feature_extractor_without_the_box_predictors():
    convolutions = feature_extractor_convolutions(tflite_file())
    assert len(convolutions) == 52  # stem, 2 + 16 x 3 in the blocks, the head
    assert sum(c["depthwise"] for c in convolutions) == 17
    assert [c["stride"] for c in convolutions].count(2) == 5
    assert convolutions[-1]["weight"].shape == (1280, 320, 1, 1)
    assert all(c["weight"].dtype == torch.float32 and torch.isfinite(c["weight"]).all() for c in convolutions)


def test_features_have_ceil_sizes_and_stride_16_stops_before_the_stride_32_stage():
    with torch.no_grad():
        for h, w in ((240, 320), (241, 333)):
            out = MobileNetV2(CONFIGS["mnv2-oid"])(torch.zeros(1, 3, h, w))
            assert out.shape == (1, FEATURE_CHANNELS[32], -(-h // 32), -(-w // 32))
        body = MobileNetV2(CONFIGS["mnv2-oid"].with_(feature_stride=16))
        assert len(body.blocks) == 13 and body.head is None
        assert body(torch.zeros(1, 3, 240, 320)).shape == (1, FEATURE_CHANNELS[16], 15, 20)


def test_mnv2_oid_detector_starts_from_the_packaged_weights_normalises_to_minus_one_one_and_runs():
    detector = Detector.build("mnv2-oid", seed=0)
    reference = packaged_body()
    body = detector.model.backbone[0].body
    assert torch.equal(body.blocks[9].depthwise.weight, reference.blocks[9].depthwise.weight)
    assert torch.equal(body.head.bias, reference.head.bias)
    assert "Open Images" in detector.meta["init"]
    random = Detector.build(CONFIGS["mnv2-oid"].with_(pretrained_backbone=False), seed=0)
    assert not torch.equal(random.model.backbone[0].body.blocks[9].depthwise.weight,
                           reference.blocks[9].depthwise.weight)
    x = detector.preprocess(np.array([[[0, 255, 51]]], np.uint8))
    assert x[:, 0, 0].tolist() == pytest.approx([-1.0, 1.0, -0.6], abs=1e-6)
    assert len(detector.predict(np.full((480, 640, 3), 127, np.uint8))) == CONFIGS["mnv2-oid"].num_queries


def test_frozen_stride_8_freezes_the_stem_and_the_first_six_blocks():
    detector = Detector.build("mnv2-oid", seed=0)
    freeze_up_to_stride(detector.model.backbone[0], 8)
    body = detector.model.backbone[0].body
    trained = {".".join(n.split(".")[:2]) if n.startswith("blocks") else n.split(".")[0]
               for n, p in body.named_parameters() if p.requires_grad}
    assert trained == {f"blocks.{i}" for i in range(6, 17)} | {"head"}


def test_a_missing_package_says_how_to_install_it(tmp_path):
    with pytest.raises(ModelError, match="@mediapipe/objectron.*make pretrained"):
        tflite_file(tmp_path)
    (tmp_path / "objectron_solution_packed_assets.data").write_bytes(b"\0" * 400)
    with pytest.raises(ModelError, match="no TensorFlow Lite file"):
        tflite_file(tmp_path)


def test_a_mnv2_oid_checkpoint_loads_without_the_package(tmp_path, monkeypatch):
    path = Detector.build("mnv2-oid", seed=0).save(tmp_path / "mnv2.pt")
    monkeypatch.setattr("models.objectron.PACKAGE_DIR", tmp_path / "absent")
    loaded = Detector.load(path)  # a checkpoint holds every weight
    assert loaded.config.backbone == "mobilenet-v2"
    with pytest.raises(ModelError, match="make pretrained"):
        Detector.build("mnv2-oid")
