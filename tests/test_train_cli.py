"""`doorqual train-general` and `doorqual predict` end to end on a tiny COCO folder."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from app.cli import main
from models import Detector

torch.set_num_threads(1)


def write_coco(folder, n=4):
    (folder / "images").mkdir(parents=True)
    rng = np.random.default_rng(0)
    images, annotations = [], []
    for i in range(n):
        image = np.full((120, 160, 3), rng.integers(120, 220), np.uint8)
        x, y = int(rng.integers(10, 100)), int(rng.integers(5, 40))
        image[y:y + 70, x:x + 30] = (30, 30, 30)
        cv2.imwrite(str(folder / "images" / f"{i}.png"), image)
        images.append({"id": i, "file_name": f"images/{i}.png", "width": 160, "height": 120})
        annotations.append({"id": i, "image_id": i, "category_id": i % 2, "bbox": [x, y, 30, 70], "iscrowd": 0})
    categories = [{"id": 0, "name": "closed"}, {"id": 1, "name": "open"}]
    (folder / "annotations.json").write_text(json.dumps(
        {"images": images, "annotations": annotations, "categories": categories}))
    return folder


def test_train_general_then_predict(tmp_path, capsys):
    data = write_coco(tmp_path / "building_00")
    out = tmp_path / "gd.pt"
    status = main(["train-general", "--dataset", str(tmp_path), "--out", str(out), "--epochs", "1",
                   "--threads", "1", "--json", "--data", str(tmp_path / "d")])
    assert status == 0
    document = json.loads(capsys.readouterr().out)
    assert document["images"] == 4 and document["epochs"] == 1 and document["config"] == "small"
    assert len(document["history"]) == 1
    assert Detector.load(out).meta["kind"] == "general"

    status = main(["predict", "--model", str(out), str(data / "images" / "0.png"), "--min-score", "0",
                   "--json", "--data", str(tmp_path / "d")])
    assert status == 0
    result = json.loads(capsys.readouterr().out)
    found = result["images"][0]["detections"]
    assert len(found) == 10 and found[0]["status"] in ("closed", "open")
    assert all(0 <= d["x1"] <= d["x2"] <= 160 and 0 <= d["y1"] <= d["y2"] <= 120 for d in found)
    assert found == sorted(found, key=lambda d: -d["score"])


@pytest.mark.parametrize("argv,message", [
    (["train-general", "--dataset", "{tmp}/nowhere", "--out", "{tmp}/x.pt"], "no annotations.json"),
    (["train-general", "--dataset", "{tmp}/b", "--out", "{tmp}/x.pt", "--epochs", "0"], "--epochs must be"),
    (["train-general", "--dataset", "{tmp}/b", "--out", "{tmp}/x.pt", "--keep", "best"], "give the held-out buildings with --val"),
    (["train-general", "--dataset", "{tmp}/b", "--out", "{tmp}/x.pt", "--input", "384x288"], "write SHORTxLONGEST"),
    (["train-general", "--dataset", "{tmp}/b", "--out", "{tmp}/x.pt", "--input", "288"], "write SHORTxLONGEST"),
    (["predict", "--model", "{tmp}/missing.pt", "{tmp}/b/images/0.png"], "does not exist"),
    (["predict", "--model", "{tmp}/b/annotations.json", "{tmp}/b/images/0.png"], "not a readable torch checkpoint"),
])
def test_bad_input_is_one_line_and_status_2(tmp_path, capsys, argv, message):
    write_coco(tmp_path / "b", n=1)
    status = main([a.format(tmp=tmp_path) for a in argv] + ["--data", str(tmp_path / "d")])
    err = capsys.readouterr().err
    assert status == 2 and message in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.pt").exists()


def test_keep_best_writes_the_best_held_out_epoch(tmp_path, capsys):
    write_coco(tmp_path / "train" / "building_00")
    held_out = write_coco(tmp_path / "held_out", n=2)
    out = tmp_path / "gd.pt"
    status = main(["train-general", "--dataset", str(tmp_path / "train"), "--val", str(held_out), "--out", str(out),
                   "--epochs", "2", "--keep", "best", "--threads", "1", "--json", "--data", str(tmp_path / "d")])
    assert status == 0
    document = json.loads(capsys.readouterr().out)
    best = document["best"]
    assert document["kept"] == "best" and best["epoch"] in (1, 2)
    kept, from_workdir = Detector.load(out), Detector.load(tmp_path / "gd.pt.work" / "best.pt")
    assert all(torch.equal(a, b) for a, b in zip(kept.model.state_dict().values(),
                                                 from_workdir.model.state_dict().values()))
    assert kept.meta["kept"] == "best" and len(kept.meta["history"]) == 2


def test_missing_image_is_named_before_training(tmp_path, capsys):
    data = write_coco(tmp_path / "b", n=2)
    (data / "images" / "1.png").unlink()
    argv = ["train-general", "--dataset", str(data), "--out", str(tmp_path / "x.pt"), "--data", str(tmp_path / "d")]
    assert main(argv) == 2
    assert "images/1.png" in capsys.readouterr().err and not (tmp_path / "x.pt").exists()


def test_predict_unreadable_image(tmp_path, capsys):
    path = Detector.build("small").save(tmp_path / "m.pt")
    (tmp_path / "bad.jpg").write_bytes(b"nope")
    assert main(["predict", "--model", str(path), str(tmp_path / "bad.jpg"), "--data", str(tmp_path / "d")]) == 2
    assert "cannot read image" in capsys.readouterr().err


def test_input_size_is_set_on_a_fresh_or_a_loaded_detector(tmp_path, capsys):
    write_coco(tmp_path / "building_00", n=2)
    init = Detector.build("small").save(tmp_path / "init.pt")
    out = tmp_path / "gd.pt"
    status = main(["train-general", "--dataset", str(tmp_path), "--init", str(init), "--input", "288x384",
                   "--out", str(out), "--epochs", "1", "--threads", "1", "--data", str(tmp_path / "d")])
    assert status == 0
    config = Detector.load(out).config
    assert (config.input_short, config.input_max) == (288, 384)
    assert Detector.load(init).config.input_short == 240       # the starting checkpoint is left as it was
