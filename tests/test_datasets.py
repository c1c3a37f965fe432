"""app/datasets.py: COCO folders and an environment's captures as models.Sample lists and quarters."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.datasets import coco_folders, coco_quarters, coco_samples, environment_quarters, environment_samples
from app.errors import UsageError
from labeling import Box, DoorStatus
from labeling.importer import import_path
from models import ModelError
from storage import Store


def write_coco(folder: Path, n: int) -> Path:
    """A COCO folder of `n` distinct 64x48 images, each with one closed door."""
    (folder / "images").mkdir(parents=True)
    images, annotations = [], []
    for i in range(n):
        cv2.imwrite(str(folder / "images" / f"{i:02d}.png"), np.full((48, 64, 3), 10 + 7 * i, np.uint8))
        images.append({"id": i, "file_name": f"images/{i:02d}.png", "width": 64, "height": 48})
        annotations.append({"id": i + 1, "image_id": i, "category_id": 0, "bbox": [4, 4, 10, 30], "iscrowd": 0})
    (folder / "annotations.json").write_text(json.dumps({
        "images": images, "annotations": annotations,
        "categories": [{"id": 0, "name": "closed"}, {"id": 1, "name": "open"}]}))
    return folder


def test_coco_folders_takes_a_folder_or_a_folder_of_folders(tmp_path):
    b = write_coco(tmp_path / "all" / "b", 2)
    a = write_coco(tmp_path / "all" / "a", 3)
    assert coco_folders([str(a)]) == [a]
    assert coco_folders([str(tmp_path / "all")]) == [a, b]
    assert [len(coco_samples([str(p)])) for p in (a, b, tmp_path / "all")] == [3, 2, 5]
    with pytest.raises(UsageError, match="holds no annotations.json"):
        coco_folders([str(tmp_path / "nowhere")])


def test_coco_quarters_are_the_quarters_an_import_gives(tmp_path):
    folder = write_coco(tmp_path / "b", 9)
    quarters = coco_quarters(folder, seed=3)
    assert sorted(quarters) == [1, 2, 3, 4] and sum(map(len, quarters.values())) == 9
    store = Store.open(tmp_path / "data")
    env = store.create_environment("b", seed=3)
    import_path(store, folder, "b")
    for quarter, samples in quarters.items():
        assert ({hashlib.sha256(Path(s.image).read_bytes()).hexdigest() for s in samples}
                == {c.sha256 for c in store.captures(env.id, quarter=quarter)})
    store.close()


def test_coco_quarters_refuses_too_few_or_missing_images(tmp_path):
    with pytest.raises(UsageError, match="needs at least 4"):
        coco_quarters(write_coco(tmp_path / "small", 3), seed=0)
    folder = write_coco(tmp_path / "gone", 5)
    (folder / "images" / "01.png").unlink()
    with pytest.raises(ModelError, match="01.png"):  # models.data refuses it while loading
        coco_quarters(folder, seed=0)


def test_environment_samples_are_the_labelled_captures(tmp_path):
    store = Store.open(tmp_path / "data")
    env = store.create_environment("f", seed=1)
    for i in range(12):  # three per quarter
        store.add_capture(env.id, cv2.imencode(".png", np.full((48, 64, 3), 20 + 9 * i, np.uint8))[1].tobytes())
    first, second, third = store.captures(env.id, quarter=1)
    store.save_boxes(first.id, [Box(2, 3, 20, 40, DoorStatus.OPEN)], author="a", base_version=first.version)
    store.save_boxes(second.id, [], author="a", base_version=second.version)  # no door: a negative
    store.skip(third.id, author="a")
    store.record_label_time(first.id, 1800.0, "a")

    samples = environment_samples(store, env.id, (1,))
    assert [s.image_id for s in samples] == [first.id, second.id]  # skipped and unlabelled left out
    assert samples[0].image == str(store.image_path(first.id))
    assert samples[0].boxes.tolist() == [[2, 3, 20, 40]] and samples[0].labels.tolist() == [int(DoorStatus.OPEN)]
    assert samples[1].boxes.shape == (0, 4) and samples[1].labels.shape == (0,)
    assert environment_samples(store, env.id, (2, 3, 4)) == []

    quarters, hours = environment_quarters(store, "f")
    assert [s.image_id for s in quarters[1]] == [first.id, second.id]
    assert quarters[2] == quarters[3] == quarters[4] == []
    assert hours[1] == pytest.approx(0.5) and hours[2] == hours[3] == hours[4] == 0
    store.close()
