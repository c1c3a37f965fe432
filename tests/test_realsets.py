"""`doorqual prepare-real`: DoorDetect folders into a status-labelled validation set, a training
set, and door-free backgrounds; the split rule; the committed status labels."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from app.cli import main
from labeling import LabelError
from labeling.realsets import STATUS_FILE, STATUS_VALUES, read_statuses, split_of, write_real_sets

VAL_NAME, TRAIN_NAME = "0000000000000002", "0000000000000000"   # split by their SHA-256


def doordetect(root: Path) -> Path:
    (root / "images").mkdir(parents=True)
    (root / "labels").mkdir()
    (root / "classes.txt").write_text("door\nhandle\ncabinet door\nrefrigerator door\n")
    files = {VAL_NAME: "0 0.3 0.5 0.2 0.8\n0 0.7 0.5 0.2 0.8\n1 0.5 0.5 0.02 0.02\n",
             TRAIN_NAME: "0 0.5 0.5 0.3 0.9\n", "DOR_S3_1": "0 0.5 0.5 0.4 0.9\n",
             "kitchen": "2 0.5 0.5 0.3 0.3\n"}
    for k, (name, rows) in enumerate(files.items()):
        Image.fromarray(np.full((60, 80, 3), 40 * k, np.uint8)).save(root / "images" / f"{name}.jpg")
        (root / "labels" / f"{name}.txt").write_text(rows)
    return root


def statuses(path: Path, rows: list[tuple]) -> Path:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["image", "door", "status", "first", "second"])
        writer.writerows(rows)
    return path


def test_split_is_a_rule_on_the_name():
    assert split_of(VAL_NAME) == "val" and split_of(TRAIN_NAME) == "train"
    assert split_of("DOR_S3_18") == "val" and split_of("DOR_S1_100") == "train" and split_of("images3") == "train"


def test_val_has_statuses_train_has_the_rest_and_backgrounds_no_doors(tmp_path):
    source = doordetect(tmp_path / "dd")
    labels = statuses(tmp_path / "s.csv", [(VAL_NAME, 0, "open", "open", "open"),
                                           (VAL_NAME, 1, "closed", "closed", "closed"),
                                           ("DOR_S3_1", 0, "unsure", "unsure", "closed"),
                                           (TRAIN_NAME, 0, "closed", "closed", "")])
    counts = write_real_sets(source, tmp_path / "out", labels)
    assert counts["val"] == {"images": 1, "doors": 2, "closed": 1, "open": 1, "unknown": 0}
    assert counts["val_images_left_out"] == 1                 # DOR_S3_1: a door nobody could read
    assert counts["train"] == {"images": 2, "doors": 1, "closed": 1, "open": 0, "unknown": 0}
    assert counts["backgrounds"] == 1
    assert [p.name for p in (tmp_path / "out" / "backgrounds").iterdir()] == ["kitchen.jpg"]
    val = json.loads((tmp_path / "out" / "val" / "annotations.json").read_text())
    assert [a["category_id"] for a in val["annotations"]] == [1, 0]
    x, y, w, h = val["annotations"][0]["bbox"]
    assert (x, y, w, h) == pytest.approx((16.0, 6.0, 16.0, 48.0))   # YOLO fractions in pixels
    from models.data import load_coco_folder

    assert [s.labels.tolist() for s in load_coco_folder(tmp_path / "out" / "train")] == [[0], []]
    with pytest.raises(LabelError, match="not empty"):
        write_real_sets(source, tmp_path / "out", labels)


def test_doors_without_a_label_train_as_doors_of_unknown_status(tmp_path):
    source = doordetect(tmp_path / "dd")
    counts = write_real_sets(source, tmp_path / "out", statuses(tmp_path / "s.csv", []))
    assert counts["val"]["images"] == 0 and counts["train"]["unknown"] == 1


def test_cli_prepare_real_and_its_errors(tmp_path, capsys):
    source = doordetect(tmp_path / "dd")
    labels = statuses(tmp_path / "s.csv", [(VAL_NAME, 0, "open", "open", "open"),
                                           (VAL_NAME, 1, "closed", "closed", "closed")])
    assert main(["prepare-real", str(source), "--out", str(tmp_path / "out"), "--statuses", str(labels),
                 "--sheet", "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert Path(document["sheet"]).is_file() and document["backgrounds"] == 1
    assert main(["prepare-real", str(tmp_path), "--out", str(tmp_path / "o2")]) == 2
    assert "not a DoorDetect folder" in capsys.readouterr().err


def test_the_committed_status_labels_are_well_formed():
    rows = list(csv.DictReader(open(STATUS_FILE)))
    assert len(rows) == 580                                   # every room door of DoorDetect
    assert {r["status"] for r in rows} <= set(STATUS_VALUES)
    assert len(read_statuses()) == len(rows)                  # one row per (image, door)
    double = [r for r in rows if r["second"]]                 # the validation split: two labellers
    assert double and all(split_of(r["image"]) == "val" for r in double)
    agreed = [r for r in double if r["first"] == r["second"]]
    assert all(r["status"] == r["first"] for r in agreed)
