"""`doorqual simulate` and `doorqual plan-poses` end to end: files, determinism, import, bad input."""
import contextlib
import dataclasses
import io
import json
import os

import numpy as np
import pytest
from PIL import Image

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("LP_NUM_THREADS", "1")
SMALL = ["--buildings", "1", "--seed", "5", "--spacing", "3.0", "--heights", "0.7", "--workers", "1"]


class Run:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


def doorqual(*args, data=None):
    """Run the real command line in this process (no interpreter start-up per case)."""
    from app.cli import main

    argv = [*args] + (["--data", str(data)] if data is not None else [])
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exit_:
            code = exit_.code
    return Run(code, out.getvalue(), err.getvalue())


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "a"
    run = doorqual("simulate", "--out", str(out), *SMALL, "--preview", "--json")
    assert run.returncode == 0, run.stderr
    return out, json.loads(run.stdout)


def test_simulate_writes_a_coco_folder_per_building(simulated):
    out, report = simulated
    folder = out / "building_00"
    assert report["folders"] == [str(folder)]
    for name in ("annotations.json", "map.png", "map.yaml", "navgraph.json"):
        assert (folder / name).is_file(), name
    assert (out / "preview.png").is_file()
    coco = json.loads((folder / "annotations.json").read_text())
    assert coco["categories"][:2] == [{"id": 0, "name": "closed", "supercategory": "door"},
                                      {"id": 1, "name": "open", "supercategory": "door"}]
    assert len(coco["images"]) >= 20 and len(coco["annotations"]) >= 10
    for image in coco["images"]:
        assert (folder / "images" / image["file_name"]).is_file()
        assert image["camera_height"] == 0.7 and image["lighting"] == "day"
        assert len(image["pose"]) == 3 and image["door_states"]
    images = {i["id"]: i for i in coco["images"]}
    statuses = set()
    for a in coco["annotations"]:
        x, y, w, h = a["bbox"]
        assert x >= 0 and y >= 0 and x + w <= 320 and y + h <= 240 and w >= 2 and h >= 2
        assert w * h >= 0.03 * 320 * 240
        angle = images[a["image_id"]]["door_states"][str(a["door_id"])]
        assert a["category_id"] == (1 if angle > 0 else 0)
        statuses.add(a["category_id"])
    assert statuses == {0, 1}
    with Image.open(folder / "images" / coco["images"][0]["file_name"]) as im:
        assert im.format == "JPEG" and im.size == (320, 240)
    nav = json.loads((folder / "navgraph.json").read_text())
    assert len(nav["nodes"]) > 10 and len(nav["edges"]) > 10


def test_same_seed_same_buildings_poses_and_annotations(tmp_path):
    from sim.building import generate_building
    from sim.dataset import CaptureConfig, capture_building, describe
    from sim.navgraph import build_navgraph
    from sim.occupancy import occupancy_from_scene
    from sim.poses import sample_positions
    from sim.scene import build_scene

    def plan(seed):
        b = generate_building(np.random.default_rng(seed), "b")
        nav = build_navgraph(occupancy_from_scene(build_scene(b)))
        return b, describe(b), sample_positions(nav, 1.0)

    b1, d1, p1 = plan([5, 0])
    _, d2, p2 = plan([5, 0])
    _, d3, _ = plan([5, 1])
    assert d1 == d2 and np.array_equal(p1, p2) and d1 != d3
    # A cheap capture (2 yaws, one height, wide spacing) twice: identical annotations and JPEGs.
    config = CaptureConfig(spacing=3.0, heights=(0.7,), yaws=2, keep_empty=0.0)
    runs = [capture_building(b1, tmp_path / name, config, (5, 0)) for name in ("a", "b")]
    assert runs[0]["images"] > 0 and runs[0]["images"] == runs[1]["images"]
    first, second = (json.loads((tmp_path / n / "annotations.json").read_text()) for n in "ab")
    assert first["images"] == second["images"] and first["annotations"] == second["annotations"]
    for image in first["images"]:
        name = image["file_name"]
        assert (tmp_path / "a" / "images" / name).read_bytes() == (tmp_path / "b" / "images" / name).read_bytes()
    # Capturing again into the same folder leaves exactly the new capture's images there.
    (tmp_path / "a" / "images" / "mine.jpg").write_bytes(b"a user's file")
    capture_building(b1, tmp_path / "a", dataclasses.replace(config, yaws=1), (5, 0))
    listed = {i["file_name"] for i in json.loads((tmp_path / "a" / "annotations.json").read_text())["images"]}
    assert len(listed) < len(first["images"])
    assert {p.name for p in (tmp_path / "a" / "images").iterdir()} == listed | {"mine.jpg"}


def test_simulated_folder_imports_as_coco(simulated, tmp_path):
    out, _ = simulated
    folder = out / "building_00"
    assert doorqual("env", "create", "sim-b0", data=tmp_path / "data").returncode == 0
    run = doorqual("import", str(folder), "--env", "sim-b0", "--format", "coco", "--json",
                   data=tmp_path / "data")
    assert run.returncode == 0, run.stderr
    coco = json.loads((folder / "annotations.json").read_text())
    summary = json.loads(run.stdout)
    assert summary["labelled"] == len(coco["images"])
    assert summary["boxes"]["open"] == sum(a["category_id"] == 1 for a in coco["annotations"])
    assert summary["boxes"]["closed"] == sum(a["category_id"] == 0 for a in coco["annotations"])


def test_plan_poses_on_the_simulated_map(simulated, tmp_path):
    out, _ = simulated
    poses = tmp_path / "poses.json"
    run = doorqual("plan-poses", str(out / "building_00" / "map.yaml"), "--spacing", "1.5",
                   "--out", str(poses), "--json")
    assert run.returncode == 0, run.stderr
    doc = json.loads(poses.read_text())
    assert len(doc["poses"]) == 16 * len(doc["positions"]) > 0
    assert json.loads(run.stdout)["poses"] == len(doc["poses"])
    with Image.open(poses.with_suffix(".png")) as im:
        assert im.size[0] > 100


@pytest.mark.parametrize("args, says", [
    (["simulate", "--out", "{tmp}/x", "--buildings", "0"], "at least 1"),
    (["simulate", "--out", "{tmp}/x", "--heights", "abc"], "heights"),
    (["simulate", "--out", "{tmp}/x", "--heights", "3.5"], "between 0 and 2"),
    (["simulate", "--out", "{tmp}/x", "--spacing", "-1"], "positive"),
    (["simulate", "--out", "{tmp}/file.txt"], "is a file"),
    (["plan-poses", "{tmp}/nomap.yaml", "--out", "{tmp}/p.json"], "does not exist"),
    (["plan-poses", "{tmp}/bad.yaml", "--out", "{tmp}/p.json"], "map.yaml"),
    (["plan-poses", "{tmp}/bad.yaml", "--out", "{tmp}/p.txt"], ".json"),
])
def test_bad_input_is_one_line_and_status_2(tmp_path, args, says):
    (tmp_path / "file.txt").write_text("not a folder")
    (tmp_path / "bad.yaml").write_text("just: words\n")
    run = doorqual(*[a.format(tmp=tmp_path) for a in args])
    assert run.returncode == 2, (run.stdout, run.stderr)
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0] and "Traceback" not in run.stderr
    assert not (tmp_path / "x").exists() and not (tmp_path / "p.json").exists()
