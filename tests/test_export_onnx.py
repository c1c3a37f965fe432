"""`doorqual export-model`: an ONNX file ONNX Runtime runs as the checkpoint does, with the rules
a robot needs in its metadata; `predict --model X.onnx` and the deployed model's download."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from PIL import Image

from app.cli import main
from models import Detector, ModelError
from models.export import TOLERANCE, OnnxDetector, export_onnx

torch.set_num_threads(1)
SHAPES = [(96, 128, 3), (128, 96, 3), (100, 100, 3), (480, 640, 3)]


def scenes() -> list[np.ndarray]:
    """Walls with door-like panels in landscape, portrait and square frames."""
    out = []
    for k, shape in enumerate(SHAPES):
        image = np.full(shape, 120 + 20 * k, np.uint8)
        h, w = shape[:2]
        image[h // 5: h - 5, w // 4: w // 4 + w // 5] = (30, 30, 30) if k % 2 else (190, 120, 60)
        out.append(image)
    return out


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("onnx")
    detector = Detector.build(Detector.build("small").config.with_(input_short=96, input_max=128), seed=3)
    checkpoint = detector.save(root / "qd.pt")
    info = export_onnx(detector, root / "qd.onnx", check_images=scenes(), source="qd.pt")
    return detector, checkpoint, root / "qd.onnx", info


def test_onnx_runtime_equals_torch_and_the_file_carries_its_rules(exported):
    detector, _, path, info = exported
    assert info["images_checked"] == len(SHAPES)
    assert info["max_abs_logits"] <= TOLERANCE and info["max_abs_boxes"] <= TOLERANCE
    meta = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert json.loads(meta["doorqual.classes"]) == ["closed", "open", "no-object"]
    assert float(meta["doorqual.rho_c"]) == 0.75 and meta["doorqual.input_short"] == "96"
    assert "softmax" in meta["doorqual.postprocess"] and json.loads(meta["doorqual.normalisation"])["inside_graph"]
    graph = onnx.load(str(path)).graph
    assert [i.name for i in graph.input] == ["image", "mask"] and [o.name for o in graph.output] == ["logits", "boxes"]


def test_onnx_detections_are_the_checkpoints_in_every_aspect(exported):
    detector, _, path, _ = exported
    runtime = OnnxDetector(path)
    for rgb in scenes():
        want, got = detector.predict(rgb), runtime.predict(rgb)
        assert [d.status for d in want] == [d.status for d in got]
        for a, b in zip(want, got):
            assert abs(a.score - b.score) < 1e-4
            assert max(abs(a.x1 - b.x1), abs(a.y1 - b.y1), abs(a.x2 - b.x2), abs(a.y2 - b.y2)) < 1e-2


def test_cli_export_and_predict_with_the_onnx_file(exported, tmp_path, capsys):
    _, checkpoint, _, _ = exported
    images = []
    for k, rgb in enumerate(scenes()[:2]):
        Image.fromarray(rgb).save(tmp_path / f"{k}.png")
        images.append(str(tmp_path / f"{k}.png"))
    out = tmp_path / "robot.onnx"
    assert main(["export-model", "--model", str(checkpoint), "--out", str(out), "--check", *images, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["images_checked"] == 2
    runs = []
    for model in (checkpoint, out):
        assert main(["predict", *images, "--model", str(model), "--min-score", "0", "--json"]) == 0
        runs.append(json.loads(capsys.readouterr().out)["images"])
    for pt, ox in zip(*runs):
        assert [d["status"] for d in pt["detections"]] == [d["status"] for d in ox["detections"]]
        assert np.allclose([d["score"] for d in pt["detections"]], [d["score"] for d in ox["detections"]], atol=1e-4)


def test_bad_input_is_one_line(exported, tmp_path, capsys):
    _, checkpoint, _, _ = exported
    assert main(["export-model", "--model", str(checkpoint), "--out", str(checkpoint)]) == 2
    assert "is the checkpoint itself" in capsys.readouterr().err
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelError, match="is not an ONNX model doorqual can run"):
        OnnxDetector(tmp_path / "junk.onnx")
    assert main(["predict", str(tmp_path / "junk.onnx"), "--model", str(tmp_path / "junk.onnx")]) == 2


def test_the_deployed_download_offers_onnx(exported, tmp_path):
    """The API's model download and the dashboard's button share app.deployment.robot_file."""
    from app.deployment import robot_file

    _, checkpoint, _, _ = exported
    copy = tmp_path / "qd75.pt"
    copy.write_bytes(Path(checkpoint).read_bytes())
    made = robot_file(copy, "onnx")
    assert made == tmp_path / "qd75.onnx" and OnnxDetector(made).predict(scenes()[0])
    stamp = made.stat().st_mtime
    assert robot_file(copy, "onnx").stat().st_mtime == stamp       # kept, not made again
    assert robot_file(copy, "pt") == copy


def test_api_model_download_as_onnx(exported, tmp_path):
    from fastapi.testclient import TestClient

    from app.server import create_app
    from storage.results import Results

    _, checkpoint, _, _ = exported
    app = create_app(tmp_path / "data", local_mode=True)
    store = app.state.store
    env = store.create_environment("floor-1")
    (store.data_dir / "models").mkdir(exist_ok=True)
    target = store.data_dir / "models" / "qd25.pt"
    target.write_bytes(Path(checkpoint).read_bytes())
    Results(store).add_model("qualified", target, environment_id=env.id, fraction=25)
    with TestClient(app, client=("127.0.0.1", 50000)) as client:
        answer = client.get("/api/v1/environments/floor-1/model", params={"format": "onnx"})
        assert answer.status_code == 200 and answer.headers["x-model-row"] == "QD25"
        assert "floor-1-qd25.onnx" in answer.headers["content-disposition"]
        assert [i.name for i in onnx.load_from_string(answer.content).graph.input] == ["image", "mask"]
        assert client.get("/api/v1/environments/floor-1/model", params={"format": "tflite"}).status_code == 422


@pytest.mark.slow
@pytest.mark.parametrize("config, norm, mean, std", [
    ("lite0", "tensorflow", 127 / 255, 128 / 255),
    ("mnv2-oid", "minus_one_to_one", 0.5, 0.5),
], ids=["lite0", "mnv2-oid"])
def test_a_pretrained_backbone_exports_with_its_own_normalisation_inside(tmp_path, config, norm, mean, std):
    # Both backbones pad as TensorFlow does, by each input's size: odd and even sides alike.
    detector = Detector.build(Detector.build(config).config.with_(input_short=96, input_max=128), seed=3)
    info = export_onnx(detector, tmp_path / f"{config}.onnx", check_images=scenes(), source=f"{config}.pt")
    assert info["max_abs_logits"] <= TOLERANCE and info["max_abs_boxes"] <= TOLERANCE
    normalisation = json.loads(info["metadata"]["doorqual.normalisation"])
    assert normalisation["name"] == norm and normalisation["inside_graph"]
    assert normalisation["mean"] == pytest.approx([mean] * 3) and normalisation["std"] == pytest.approx([std] * 3)
    runtime = OnnxDetector(tmp_path / f"{config}.onnx")
    for rgb in scenes()[:2]:
        want, got = detector.predict(rgb), runtime.predict(rgb)
        assert [d.status for d in want] == [d.status for d in got]
        assert np.allclose([d.score for d in want], [d.score for d in got], atol=1e-4)
