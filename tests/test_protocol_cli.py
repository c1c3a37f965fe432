"""`doorqual evaluate` and `doorqual qualify` end to end: a real COCO folder, the small DETR, 1 epoch."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from app.cli import main
from models import Detector

torch.set_num_threads(1)


def write_building(folder: Path, n: int = 8, seed: int = 3) -> Path:
    """A COCO folder (what `doorqual simulate` writes): n wall images with one or two doors."""
    (folder / "images").mkdir(parents=True)
    rng = np.random.default_rng(seed)
    images, annotations = [], []
    for i in range(n):
        image = np.full((96, 128, 3), rng.integers(110, 210), np.uint8)
        for k in range(1 + i % 2):
            x, y, status = 8 + 60 * k + int(rng.integers(0, 20)), int(rng.integers(5, 25)), int(rng.integers(2))
            image[y:y + 60, x:x + 22] = (20, 20, 20) if status else (180, 120, 60)
            annotations.append({"id": len(annotations) + 1, "image_id": i, "category_id": status,
                                "bbox": [x, y, 22, 60], "iscrowd": 0})
        Image.fromarray(image).save(folder / "images" / f"{i:03d}.png")
        images.append({"id": i, "file_name": f"images/{i:03d}.png", "width": 128, "height": 96})
    categories = [{"id": 0, "name": "closed"}, {"id": 1, "name": "open"}]
    (folder / "annotations.json").write_text(json.dumps(
        {"images": images, "annotations": annotations, "categories": categories}))
    return folder


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("qualify")
    building = write_building(root / "building_07")
    model = root / "gd.pt"
    Detector.build(Detector.build("small").config.with_(input_short=96, input_max=128), seed=0).save(
        model, {"kind": "general"})
    return root, building, model


def run(capsys, *argv: str) -> tuple[int, str, str]:
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def test_evaluate_prints_one_row_in_both_layouts(setup, capsys):
    root, building, model = setup
    status, out, _ = run(capsys, "evaluate", "--model", model, "--dataset", building, "--json", "--data", root / "d")
    assert status == 0
    row = json.loads(out)
    assert row["name"] == "gd" and row["mode"] == "paper" and row["images"] == 8
    assert row["gt"] == 12 and set(row["ap"]) == {"closed", "open"}
    assert {"tp", "fp", "bfd", "tp_pct", "fp_pct", "bfd_pct", "ap_standard", "sweep"} <= set(row)
    assert len(row["sweep"]) == 19

    status, out, _ = run(capsys, "evaluate", "--model", model, "--dataset", root, "--mode", "standard",
                         "--sweep", "--data", root / "d")
    assert status == 0
    assert "AP (standard mode, IoU 0.5, rho_c 0.75) on the given images: 8 images, 12 doors" in out
    assert "gd     Closed" in out and "rho_c    TP%" in out and "0.95" in out


def test_qualify_a_coco_folder_prints_the_papers_table(setup, capsys):
    root, building, model = setup
    data = root / "data"
    status, out, err = run(capsys, "qualify", "--dataset", building, "--model", model, "--epochs", "1",
                           "--threads", "1", "--json", "--data", data)
    assert status == 0, err
    document = json.loads(out)
    assert [r["name"] for r in document["rows"]] == ["GD", "QD25", "QD50", "QD75"]
    assert document["quarters"] == {"1": 2, "2": 2, "3": 2, "4": 2}   # the balanced seeded split
    assert [r["train_images"] for r in document["rows"]] == [None, 2, 4, 6]
    assert document["test_images"] == 2 and document["mode"] == "paper"
    for row in document["rows"]:
        assert set(row["ap"]) == {"closed", "open"} and "increment" in row and "tp_pct" in row
    # Checkpoints stay in the data directory, one per qualified row.
    for name, path in document["checkpoints"].items():
        assert Path(path).is_file() and Path(path).is_relative_to(data / "models" / "qualify")
        assert Detector.load(path).meta["row"] == name
    assert "QD75: evaluating on the test quarter" in err

    # Text: the table; a second run resumes from the finished checkpoints instead of retraining.
    status, out, err = run(capsys, "qualify", "--dataset", building, "--model", model, "--epochs", "1",
                           "--data", data)
    assert status == 0
    assert "Exp.   Label     AP  Increment" in out and "QD50   Closed" in out and "TP (TP%)" in out
    assert "epoch 1/1" not in err  # nothing trained again

    # Another general detector on the same data directory: its own checkpoints, trained afresh.
    other = root / "gd-other.pt"
    Detector.build(Detector.load(model).config, seed=1).save(other, {"kind": "general"})
    status, out, err = run(capsys, "qualify", "--dataset", building, "--model", other, "--epochs", "1",
                           "--json", "--data", data)
    assert status == 0, err
    assert "QD25: epoch 1/1" in err and "QD75: epoch 1/1" in err
    fresh = json.loads(out)["checkpoints"]
    assert all(fresh[name] != path for name, path in document["checkpoints"].items())


def test_qualify_several_buildings_adds_the_mean_and_sigma_table(setup, tmp_path, capsys):
    _, _, model = setup
    for k in range(2):
        write_building(tmp_path / "held-out" / f"building_0{k}", n=4, seed=20 + k)
    status, out, err = run(capsys, "qualify", "--dataset", tmp_path / "held-out", "--model", model,
                           "--epochs", "1", "--json", "--data", tmp_path / "data")
    assert status == 0, err
    summary = json.loads(out)
    assert summary["environments"] == 2 and [b["name"] for b in summary["buildings"]] == ["building_00", "building_01"]
    assert [r["name"] for r in summary["rows"]] == ["GD", "QD25", "QD50", "QD75"]
    # The summary is the aggregate of the buildings' own tables.
    from models.table import aggregate
    assert summary["rows"] == json.loads(json.dumps(aggregate(summary["buildings"])["rows"]))
    assert all(len(b["rows"]) == 4 and b["test_images"] == 1 for b in summary["buildings"])
    assert "== building_01" in err
    status, out, _ = run(capsys, "qualify", "--dataset", tmp_path / "held-out", "--model", model,
                         "--epochs", "1", "--data", tmp_path / "data")
    assert "mean over 2 environments (paper mode)" in out and "== building_00" in out


def test_dataset_quarters_are_the_quarters_an_import_gives(setup, tmp_path):
    from app.datasets import coco_quarters
    from labeling.importer import import_path
    from storage import Store

    _, building, _ = setup
    quarters = coco_quarters(building, seed=11)
    store = Store.open(tmp_path / "data")
    env = store.create_environment("b7", seed=11)
    import_path(store, building, "b7")
    for quarter, samples in quarters.items():
        imported = {c.sha256 for c in store.captures(env.id, quarter=quarter)}
        assert {hashlib.sha256(Path(s.image).read_bytes()).hexdigest() for s in samples} == imported
    store.close()
    # Another seed, another split.
    other = coco_quarters(building, seed=12)
    assert [[s.image_id for s in other[q]] for q in other] != [[s.image_id for s in quarters[q]] for q in quarters]


def test_qualify_an_environment_uses_its_labelled_quarters_and_label_time(setup, tmp_path, capsys):
    from labeling.importer import import_path
    from storage import Store

    _, building, model = setup
    data = tmp_path / "data"
    store = Store.open(data)
    env = store.create_environment("lab", seed=5)
    import_path(store, building, "lab")
    first = store.captures(env.id, quarter=1)[0]
    store.record_label_time(first.id, 1800.0, "ana")
    # Quarter 3 not labelled yet: QD75 is left out, with a note.
    for capture in store.captures(env.id, quarter=3):
        store.skip(capture.id, author="ana", base_version=store.capture(capture.id).version)
    store.close()
    status, out, err = run(capsys, "qualify", "--env", "lab", "--model", model, "--epochs", "1", "--json",
                           "--data", data)
    assert status == 0, err
    document = json.loads(out)
    assert [r["name"] for r in document["rows"]] == ["GD", "QD25", "QD50"]
    assert "skipping QD75" in err
    assert document["rows"][1]["label_hours"] == pytest.approx(0.5)
    assert document["source"] == {"env": "lab"}


@pytest.mark.parametrize("argv, says", [
    (["qualify", "--dataset", "{root}/nowhere", "--model", "{model}"], "no annotations.json"),
    (["qualify", "--dataset", "{root}", "--model", "{model}", "--iou", "2"], "--iou must be in (0, 1]"),
    (["qualify", "--dataset", "{small}", "--model", "{model}"], "needs at least 4"),
    (["qualify", "--dataset", "{building}", "--model", "{root}/missing.pt"], "does not exist"),
    (["qualify", "--dataset", "{building}", "--model", "{model}", "--epochs", "0"], "--epochs must be"),
    (["qualify", "--env", "nowhere", "--model", "{model}"], "no environment 'nowhere'"),
    (["evaluate", "--model", "{model}", "--dataset", "{building}", "--rho-c", "1.5"], "--rho-c must be"),
    (["evaluate", "--model", "{model}", "--dataset", "{root}/nowhere"], "no annotations.json"),
    (["qualify", "--dataset", "{building}", "{small}", "--model", "{model}", "--workdir", "{root}/w"],
     "--workdir takes one building"),
])
def test_bad_input_is_one_line_and_status_2(setup, tmp_path, capsys, argv, says):
    root, building, model = setup
    small = tmp_path / "small"
    write_building(small, n=3)
    argv = [a.format(root=root, model=model, building=building, small=small) for a in argv]
    status, out, err = run(capsys, *argv, "--data", tmp_path / "d")
    assert status == 2 and out == ""
    assert says in err and err.count("\n") == 1 and "Traceback" not in err


def test_qualify_keys_its_checkpoints_by_the_data_not_the_folder(setup, capsys, tmp_path):
    """Two buildings with one folder name never share checkpoints; one building copied elsewhere
    resumes its own."""
    import shutil

    root, building, model = setup
    data = tmp_path / "data"
    a = write_building(tmp_path / "sims-a" / "building_00", seed=11)
    b = write_building(tmp_path / "sims-b" / "building_00", seed=12)
    shutil.copytree(a, tmp_path / "copy" / "building_00")
    workdirs = []
    for folder in (a, b, tmp_path / "copy" / "building_00"):
        status, out, err = run(capsys, "qualify", "--dataset", folder, "--model", model, "--epochs", "1",
                               "--threads", "1", "--json", "--data", data)
        assert status == 0, err
        workdirs.append(json.loads(out)["workdir"])
    assert workdirs[0] != workdirs[1]           # before: b stopped with "belongs to another run"
    assert workdirs[0] == workdirs[2]           # the copy resumes a's finished checkpoints


def test_qualify_recipe_overrides_and_bad_json(setup, capsys, tmp_path):
    root, building, model = setup
    status, out, err = run(capsys, "qualify", "--dataset", building, "--model", model, "--epochs", "1",
                           "--recipe", '{"p_crop": 0.5, "p_camera": 0.5}', "--threads", "1", "--json",
                           "--data", tmp_path / "data")
    assert status == 0, err
    document = json.loads(out)
    assert document["recipe"]["p_crop"] == 0.5 and document["recipe"]["epochs"] == 1
    status, _, err = run(capsys, "qualify", "--dataset", building, "--model", model, "--recipe", '{"lr": ',
                         "--data", tmp_path / "data")
    assert status == 2 and "is not JSON" in err
    status, _, err = run(capsys, "qualify", "--dataset", building, "--model", model, "--recipe", '{"rate": 1}',
                         "--data", tmp_path / "data")
    assert status == 2 and "unknown recipe fields ['rate']" in err
    status, _, err = run(capsys, "qualify", "--dataset", building, "--model", model, "--recipe", "small-qdd",
                         "--data", tmp_path / "data")
    assert status == 2 and "no recipe is called 'small-qdd'; known: " in err and "small-qd," in err


def test_qualify_takes_a_recipe_by_name(setup, capsys, tmp_path):
    root, building, model = setup
    status, out, err = run(capsys, "qualify", "--dataset", building, "--model", model, "--epochs", "1",
                           "--recipe", "paper-qd", "--threads", "1", "--json", "--data", tmp_path / "data")
    assert status == 0, err
    recipe = json.loads(out)["recipe"]
    assert recipe["name"] == "paper-qd" and recipe["batch_size"] == 1 and recipe["lr"] == 1e-5
