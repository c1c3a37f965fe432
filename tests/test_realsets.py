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
from labeling.realsets import (DOORWAY_COLUMNS, DOORWAY_FILE, STATUS_FILE, STATUS_VALUES, read_doorways,
                               half_of, read_statuses, split_of, write_real_sets)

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


def doorways(path: Path, rows: list[tuple]) -> Path:
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(DOORWAY_COLUMNS)
        writer.writerows(rows)
    return path


def val_boxes(out: Path) -> list[tuple[int, list[float]]]:
    document = json.loads((out / "val" / "annotations.json").read_text())
    return [(a["category_id"], [round(v, 2) for v in a["bbox"]]) for a in document["annotations"]]


def test_split_is_a_rule_on_the_name():
    assert split_of(VAL_NAME) == "val" and split_of(TRAIN_NAME) == "train"
    assert split_of("DOR_S3_18") == "val" and split_of("DOR_S1_100") == "train" and split_of("images3") == "train"


def test_validation_halves_are_a_rule_on_the_name_and_together_the_validation_set(tmp_path):
    assert half_of(VAL_NAME) == "val-a" and half_of("0000000000000001") == "val-b"   # SHA-256 0 and 2 mod 4
    assert half_of("DOR_S3_18") == "val-b"                                          # a series stays whole
    source = doordetect(tmp_path / "dd")
    (source / "labels" / "0000000000000001.txt").write_text("0 0.5 0.5 0.3 0.9\n")
    Image.fromarray(np.zeros((60, 80, 3), np.uint8)).save(source / "images" / "0000000000000001.jpg")
    labels = statuses(tmp_path / "s.csv", [(VAL_NAME, 0, "open", "open", "open"), (VAL_NAME, 1, "closed", "closed", ""),
                                           ("0000000000000001", 0, "closed", "closed", "")])
    counts = write_real_sets(source, tmp_path / "out", labels)
    assert counts["val"]["images"] == 2 and counts["val-a"]["images"] == counts["val-b"]["images"] == 1
    names = {half: [i["file_name"] for i in json.loads((tmp_path / "out" / half / "annotations.json").read_text())["images"]]
             for half in ("val", "val-a", "val-b")}
    assert names["val-a"] == [f"images/{VAL_NAME}.jpg"] and names["val-b"] == ["images/0000000000000001.jpg"]
    assert sorted(names["val-a"] + names["val-b"]) == sorted(names["val"])
    assert counts["val-a"]["doors"] + counts["val-b"]["doors"] == counts["val"]["doors"] == 3
    assert (tmp_path / "out" / "val-b" / names["val-b"][0]).is_file()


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


def test_an_open_door_is_boxed_by_its_doorway_and_leaf(tmp_path):
    source = doordetect(tmp_path / "dd")   # val photo 80x60 px: leaves x 16-32 and 48-64, y 6-54
    one_open = statuses(tmp_path / "s.csv", [(VAL_NAME, 0, "open", "open", ""), (VAL_NAME, 1, "closed", "closed", "")])
    frame = doorways(tmp_path / "d.csv", [(VAL_NAME, 0, 10, 5, 45, 95, "")])   # percent of the image
    write_real_sets(source, tmp_path / "out", one_open, frame)
    # union of the frame (x 8-36, y 3-57) and the leaf; the closed door keeps DoorDetect's box
    assert val_boxes(tmp_path / "out") == [(1, [8.0, 3.0, 28.0, 54.0]), (0, [48.0, 6.0, 16.0, 48.0])]
    write_real_sets(source, tmp_path / "leaf", one_open, None)
    assert val_boxes(tmp_path / "leaf")[0] == (1, [16.0, 6.0, 16.0, 48.0])
    not_seen = doorways(tmp_path / "n.csv", [(VAL_NAME, 0, "", "", "", "", "")])   # no frame visible
    write_real_sets(source, tmp_path / "kept", one_open, not_seen)
    assert val_boxes(tmp_path / "kept") == val_boxes(tmp_path / "leaf")


def test_a_double_door_open_is_one_doorway_box(tmp_path):
    source = doordetect(tmp_path / "dd")
    both_open = statuses(tmp_path / "s.csv", [(VAL_NAME, 0, "open", "open", ""), (VAL_NAME, 1, "open", "open", "")])
    shared = doorways(tmp_path / "d.csv", [(VAL_NAME, 0, 30, 20, 70, 80, ""), (VAL_NAME, 1, "", "", "", "", 0)])
    counts = write_real_sets(source, tmp_path / "out", both_open, shared)
    assert counts["val"]["open"] == 1
    assert val_boxes(tmp_path / "out") == [(1, [16.0, 6.0, 48.0, 48.0])]   # frame x 24-56 and both leaves


@pytest.mark.parametrize("rows, message", [
    ([(VAL_NAME, 1, 10, 5, 45, 95, "")], "its status is 'closed'"),
    ([(VAL_NAME, 0, "", "", "", "", 1)], "same_as 1 is not an open door with a frame"),
    ([(VAL_NAME, 0, 10, 5, 45, "", "")], "all four"),
    ([(VAL_NAME, 0, 45, 5, 10, 95, "")], "x1 < x2"),
    ([(VAL_NAME, 0, 10, 5, 45, 95, 1)], "not both"),
])
def test_doorway_rows_that_cannot_hold(tmp_path, rows, message):
    source = doordetect(tmp_path / "dd")
    one_open = statuses(tmp_path / "s.csv", [(VAL_NAME, 0, "open", "open", ""), (VAL_NAME, 1, "closed", "closed", "")])
    with pytest.raises(LabelError, match=message):
        write_real_sets(source, tmp_path / "out", one_open, doorways(tmp_path / "d.csv", rows))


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
    frame = doorways(tmp_path / "d.csv", [(VAL_NAME, 0, 10, 5, 45, 95, "")])
    assert main(["prepare-real", str(source), "--out", str(tmp_path / "o3"), "--statuses", str(labels),
                 "--doorways", str(frame)]) == 0
    assert main(["prepare-real", str(source), "--out", str(tmp_path / "o4"), "--statuses", str(labels),
                 "--leaf-boxes"]) == 0
    assert val_boxes(tmp_path / "o3")[0] == (1, [8.0, 3.0, 28.0, 54.0])
    assert val_boxes(tmp_path / "o4")[0] == (1, [16.0, 6.0, 16.0, 48.0])
    bad = doorways(tmp_path / "b.csv", [(VAL_NAME, 1, 10, 5, 45, 95, "")])
    capsys.readouterr()
    assert main(["prepare-real", str(source), "--out", str(tmp_path / "o5"), "--statuses", str(labels),
                 "--doorways", str(bad)]) == 2
    assert "doorways are for open doors" in capsys.readouterr().err


def test_the_committed_status_labels_are_well_formed():
    rows = list(csv.DictReader(open(STATUS_FILE)))
    assert len(rows) == 580                                   # every room door of DoorDetect
    assert {r["status"] for r in rows} <= set(STATUS_VALUES)
    assert len(read_statuses()) == len(rows)                  # one row per (image, door)
    double = [r for r in rows if r["second"]]                 # the validation split: two labellers
    assert double and all(split_of(r["image"]) == "val" for r in double)
    agreed = [r for r in double if r["first"] == r["second"]]
    assert all(r["status"] == r["first"] for r in agreed)


def test_the_committed_doorways_cover_every_open_door():
    open_doors = {key for key, status in read_statuses().items() if status == "open"}
    rows = read_doorways()
    assert set(rows) == open_doors                            # every open door was looked at
    framed = {key for key, row in rows.items() if row.frame}
    assert len(framed) >= len(open_doors) // 2
    assert all((image, row.same_as) in framed for (image, _), row in rows.items() if row.same_as is not None)
    assert len(list(csv.DictReader(open(DOORWAY_FILE)))) == len(rows)
