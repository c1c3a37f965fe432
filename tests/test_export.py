"""export_env and `doorqual export`; import(export(x)) == x for COCO, VOC and YOLO."""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from labeling import Box, LabelError
from labeling.exporter import export_env
from labeling.importer import import_path
from storage import Store
from tests.conftest import encode_image

REPO = Path(__file__).resolve().parents[1]
UNIT = 10_000  # coordinates in 1/10000 px, what import keeps


@st.composite
def capture_specs(draw):
    """A capture: its image size, and None (unlabelled) or its boxes."""
    width, height = draw(st.integers(8, 64)), draw(st.integers(8, 48))

    def box():
        x1 = draw(st.integers(0, (width - 2) * UNIT))
        y1 = draw(st.integers(0, (height - 2) * UNIT))
        x2 = draw(st.integers(x1 + 2 * UNIT, width * UNIT))
        y2 = draw(st.integers(y1 + 2 * UNIT, height * UNIT))
        return Box(x1 / UNIT, y1 / UNIT, x2 / UNIT, y2 / UNIT, draw(st.sampled_from([0, 1])))

    labelled = draw(st.booleans())
    return width, height, [box() for _ in range(draw(st.integers(0, 4)))] if labelled else None


def contents(store, env):
    return {c.sha256: (c.state, store.boxes(c.id)) for c in store.captures(env.id)}


@pytest.mark.parametrize("fmt", ["coco", "voc", "yolo"])
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(specs=st.lists(capture_specs(), min_size=1, max_size=5), png=st.booleans())
def test_import_of_export_gives_back_the_same_captures_and_boxes(fmt, specs, png):
    with tempfile.TemporaryDirectory() as tmp, Store.open(Path(tmp) / "data") as store:
        source = store.create_environment("source")
        for seed, (width, height, boxes) in enumerate(specs):
            data = encode_image(width, height, seed=seed, fmt="PNG" if png and seed % 2 else "JPEG")
            cap = store.add_capture(source.id, data)
            if boxes is not None:
                store.save_boxes(cap.id, boxes, author="t", base_version=0)
        export_env(store, "source", fmt, Path(tmp) / "out")
        copy = store.create_environment("copy")
        summary = import_path(store, Path(tmp) / "out", "copy")
        assert summary.format == fmt and summary.skipped == []
        assert contents(store, copy) == contents(store, source)


def test_export_layouts_splits_and_skipped(store, env, tmp_path):
    caps = [store.add_capture(env.id, encode_image(60, 40, seed=i)) for i in range(8)]
    store.save_boxes(caps[0].id, [Box(1, 2, 30, 38, 1)], author="a", base_version=0)
    store.save_boxes(caps[1].id, [], author="a", base_version=0)
    store.skip(caps[2].id)
    result = export_env(store, env.name, "yolo", tmp_path / "y")
    assert (result["images"], result["labelled"], result["unlabelled"]) == (7, 2, 5)
    assert result["skipped_captures"] == 1 and result["boxes"] == {"closed": 0, "open": 1}
    data = yaml.safe_load((tmp_path / "y/data.yaml").read_text())
    assert data["names"] == ["closed", "open"] and data["val"] == "test/images"
    tests = {p.name for p in (tmp_path / "y/test/images").iterdir()}
    assert tests == {f"{c.id:06d}-{c.sha256[:12]}.jpg" for c in store.captures(env.id, quarter=4)
                     if c.state != "skipped"}
    export_env(store, env.name, "voc", tmp_path / "v")
    assert len(list((tmp_path / "v/Annotations").iterdir())) == 2
    assert len(list((tmp_path / "v/JPEGImages").iterdir())) == 7
    export_env(store, env.name, "coco", tmp_path / "c")
    document = json.loads((tmp_path / "c/annotations.json").read_text())
    assert [c["name"] for c in document["categories"]] == ["closed", "open"]
    assert [c["id"] for c in document["categories"]] == [0, 1]
    assert document["annotations"][0]["bbox"] == [1, 2, 29, 36]


def test_export_refuses_a_used_folder_and_leaves_nothing_on_failure(store, env, tmp_path):
    cap = store.add_capture(env.id, encode_image(seed=1))
    (tmp_path / "used").mkdir()
    (tmp_path / "used" / "keep.txt").write_text("mine")
    with pytest.raises(LabelError, match="not an empty folder"):
        export_env(store, env.name, "coco", tmp_path / "used")
    assert [p.name for p in (tmp_path / "used").iterdir()] == ["keep.txt"]
    with pytest.raises(LabelError, match="--format"):
        export_env(store, env.name, "csv", tmp_path / "new")
    store.image_path(cap.id).unlink()  # a damaged store: the copy fails halfway
    with pytest.raises(FileNotFoundError):
        export_env(store, env.name, "coco", tmp_path / "out")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "used"]


def test_cli_export(tmp_path, capsys):
    from app.cli import main

    data = tmp_path / "data"
    with Store.open(data) as store:
        env = store.create_environment("lab")
        cap = store.add_capture(env.id, encode_image(seed=1))
        store.save_boxes(cap.id, [Box(1, 2, 30, 38, 0)], author="a", base_version=0)
    args = ["export", "--env", "lab", "--format", "voc", "--out", str(tmp_path / "voc"), "--data", str(data)]
    assert main([*args, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["boxes"] == {"closed": 1, "open": 0}
    again = subprocess.run([sys.executable, "-m", "app.cli", *args], cwd=REPO, capture_output=True, text=True)
    assert again.returncode == 2 and "not an empty folder" in again.stderr and "Traceback" not in again.stderr


def test_coco_export_carries_capture_metadata_back(store, env, tmp_path):
    cap = store.add_capture(env.id, encode_image(seed=1), robot="giraff", pose=(1.5, -2, 3.1),
                            camera_height=0.7, lighting="night", captured_at="2026-12-12T08:00:00+00:00")
    store.save_boxes(cap.id, [Box(1, 2, 30, 38, 0)], author="a", base_version=0)
    export_env(store, env.name, "coco", tmp_path / "c")
    copy = store.create_environment("copy")
    import_path(store, tmp_path / "c", "copy")
    (back,) = store.captures(copy.id)
    assert (back.robot, back.pose, back.camera_height, back.lighting, back.captured_at) == (
        cap.robot, cap.pose, cap.camera_height, cap.lighting, cap.captured_at)
