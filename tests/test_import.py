"""import_path and `doorqual import`: every format, every messy case, every bad input."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from labeling import Box, LabelError
from labeling.importer import detect_format, import_path
from tests.conftest import encode_image, png_claiming

REPO = Path(__file__).resolve().parents[1]


def write(path: Path, data: bytes | str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


def stored_files(store):
    return sorted(p for p in store.images.root.rglob("*") if p.is_file())


def assert_consistent(store, env):
    """No orphan image files, no rows without images."""
    captures = store.captures(env.id)
    assert all(store.image_path(c.id).is_file() for c in captures)
    assert len(stored_files(store)) == len({c.sha256 for c in captures})


def by_file(summary):
    return {Path(s["file"]).name: s["reason"] for s in summary.skipped}


def yolo_tree(root: Path, names=("closed", "open")) -> Path:
    """A Roboflow-style YOLO export with every messy case in it."""
    write(root / "data.yaml", yaml.safe_dump({"names": list(names), "nc": len(names),
                                              "train": "../train/images", "val": "../valid/images"}))
    write(root / "README.roboflow.txt", "exported from roboflow")
    write(root / "train/images/a.jpg", encode_image(100, 80, seed=1))
    write(root / "train/labels/a.txt", "0 0.5 0.5 0.2 0.5\n1 0.25 0.5 0.1 0.4\n")
    write(root / "train/images/empty.jpg", encode_image(100, 80, seed=2))
    write(root / "train/labels/empty.txt", "")
    write(root / "train/images/poly.png", encode_image(100, 80, seed=3, fmt="PNG"))
    write(root / "train/labels/poly.txt", "1 0.1 0.1 0.4 0.15 0.35 0.9 0.12 0.8\n")
    write(root / "valid/images/nolabel.jpg", encode_image(100, 80, seed=4))
    write(root / "valid/labels/orphan.txt", "0 0.5 0.5 0.1 0.1\n")
    return root


def test_yolo_export_with_every_messy_case(store, env, tmp_path):
    root = yolo_tree(tmp_path / "yolo")
    assert detect_format(root) == "yolo"
    summary = import_path(store, root, env.name)
    assert (summary.added, summary.labelled, summary.unlabelled) == (4, 3, 1)
    assert summary.boxes == {"closed": 1, "open": 2}
    assert by_file(summary) == {"orphan.txt": "label file with no image of the same name"}
    assert summary.notes["polygons converted to boxes"] == 1
    assert summary.notes["empty label files (no doors)"] == 1
    assert summary.notes["images without labels"] == 1
    caps = {store.image_path(c.id).read_bytes(): c for c in store.captures(env.id)}
    a = caps[(root / "train/images/a.jpg").read_bytes()]
    assert store.boxes(a.id) == [Box(40, 20, 60, 60, 0), Box(20, 24, 30, 56, 1)]
    assert store.boxes(a.id)[0].source == "imported"
    poly = caps[(root / "train/images/poly.png").read_bytes()]
    assert store.boxes(poly.id) == [Box(10, 8, 40, 72, 1)]
    empty = caps[(root / "train/images/empty.jpg").read_bytes()]
    assert empty.labelled and store.boxes(empty.id) == []
    assert not caps[(root / "valid/images/nolabel.jpg").read_bytes()].labelled
    assert_consistent(store, env)
    text = summary.text()
    assert "orphan.txt: label file with no image" in text and "1 closed, 2 open" in text


def test_unmapped_classes_stop_the_import_and_list_them(store, env, tmp_path):
    root = yolo_tree(tmp_path / "yolo", names=("closed", "semi", "handle"))
    write(root / "train/images/h.jpg", encode_image(100, 80, seed=5))
    write(root / "train/labels/h.txt", "2 0.5 0.5 0.2 0.2\n")
    with pytest.raises(LabelError, match=r"'handle' \(1 box\), 'semi' \(2 boxes\).*--classes"):
        import_path(store, root, env.name)
    assert store.captures(env.id) == [] and stored_files(store) == []
    summary = import_path(store, root, env.name, classes="semi=open,handle=ignore")
    assert summary.boxes == {"closed": 1, "open": 2} and summary.ignored_boxes == 1


def test_class_mapping_as_a_dict(store, env, tmp_path):
    root = yolo_tree(tmp_path / "y", names=("Door-Closed", "door-open"))
    summary = import_path(store, root, env.name, classes={"door-closed": "closed", "DOOR-OPEN": "open"})
    assert summary.boxes == {"closed": 1, "open": 2}


def test_bad_class_mapping_is_refused(store, env, tmp_path):
    with pytest.raises(LabelError, match="NAME=closed"):
        import_path(store, yolo_tree(tmp_path / "y"), env.name, classes="semi=half")


def test_yolo_names_as_mapping_and_no_yaml(store, env, tmp_path):
    root = tmp_path / "y"
    write(root / "data.yaml", "names:\n  0: open\n  5: closed\n")
    write(root / "images/a.jpg", encode_image(50, 50, seed=1))
    write(root / "labels/a.txt", "0 0.5 0.5 0.2 0.2\n5 0.2 0.2 0.1 0.1\n")
    import_path(store, root, env.name)
    (cap,) = store.captures(env.id)
    assert [b.status for b in store.boxes(cap.id)] == [1, 0]  # ids as data.yaml maps them
    bare = tmp_path / "bare"  # no data.yaml: our ids
    write(bare / "images/b.jpg", encode_image(50, 50, seed=2))
    write(bare / "labels/b.txt", "0 0.5 0.5 0.2 0.2\n")
    summary = import_path(store, bare, env.name)
    assert summary.format == "yolo" and summary.boxes == {"closed": 1, "open": 0}


def coco_document(images, annotations, categories=({"id": 0, "name": "closed"}, {"id": 1, "name": "open"})):
    return json.dumps({"images": images, "annotations": annotations, "categories": list(categories)})


def test_coco_by_name_with_any_ids_and_roboflow_supercategory(store, env, tmp_path):
    root = tmp_path / "coco"
    write(root / "train/a.jpg", encode_image(100, 80, seed=1))
    write(root / "train/b.jpg", encode_image(100, 80, seed=2))
    write(root / "train/unlisted.jpg", encode_image(100, 80, seed=3))
    write(root / "train/_annotations.coco.json", coco_document(
        [{"id": 7, "file_name": "a.jpg", "width": 100, "height": 80},
         {"id": 8, "file_name": "b.jpg", "width": 100, "height": 80},
         {"id": 9, "file_name": "gone.jpg", "width": 100, "height": 80}],
        [{"id": 1, "image_id": 7, "category_id": 2, "bbox": [10, 10, 20, 30]},
         {"id": 2, "image_id": 7, "category_id": 1, "bbox": [50, 5, 20, 60]},
         {"id": 3, "image_id": 7, "category_id": 2, "segmentation": [[1, 1, 9, 2, 5, 9]]},
         {"id": 4, "image_id": 42, "category_id": 1, "bbox": [1, 1, 5, 5]}],
        [{"id": 0, "name": "doors", "supercategory": "none"}, {"id": 1, "name": "Closed"},
         {"id": 2, "name": "open"}]))
    assert detect_format(root) == "coco"
    summary = import_path(store, root, env.name)
    assert (summary.added, summary.labelled, summary.unlabelled) == (3, 2, 1)
    assert summary.boxes == {"closed": 1, "open": 2}
    reasons = [s["reason"] for s in summary.skipped]
    assert any("gone.jpg but that file is not there" in r for r in reasons)
    assert any("image id 42" in r for r in reasons)
    caps = {store.image_path(c.id).read_bytes(): c for c in store.captures(env.id)}
    a = caps[(root / "train/a.jpg").read_bytes()]
    assert store.boxes(a.id) == [Box(10, 10, 30, 40, 1), Box(50, 5, 70, 65, 0), Box(1, 1, 9, 9, 1)]
    assert store.boxes(caps[(root / "train/b.jpg").read_bytes()].id) == []  # listed, no annotations


def test_coco_file_path_and_declared_size_mismatch(store, env, tmp_path):
    write(tmp_path / "images/a.jpg", encode_image(100, 80, seed=1))
    write(tmp_path / "images/b.jpg", encode_image(100, 80, seed=2))
    doc = write(tmp_path / "annotations.json", coco_document(
        [{"id": 1, "file_name": "a.jpg", "width": 200, "height": 160},
         {"id": 2, "file_name": "b.jpg", "width": 100, "height": 80}],
        [{"id": 1, "image_id": 1, "category_id": 0, "bbox": [1, 1, 20, 20]}]))
    summary = import_path(store, doc, env.name)
    assert summary.added == 1
    assert "says a.jpg is 200x160 but the image is 100x80" in by_file(summary)["annotations.json"]


def test_broken_coco_json_names_the_file(store, env, tmp_path):
    doc = write(tmp_path / "annotations.json", '{"images": [')
    with pytest.raises(LabelError, match=r"annotations\.json: not valid JSON"):
        import_path(store, doc, env.name, fmt="coco")


def voc_xml(filename, objects, size=(100, 80)):
    body = "".join(
        f"<object><name>{name}</name><bndbox><xmin>{x1}</xmin><ymin>{y1}</ymin>"
        f"<xmax>{x2}</xmax><ymax>{y2}</ymax></bndbox></object>" for name, x1, y1, x2, y2 in objects)
    return (f"<annotation><filename>{filename}</filename><size><width>{size[0]}</width>"
            f"<height>{size[1]}</height><depth>3</depth></size>{body}</annotation>")


def test_voc_layout_and_messy_cases(store, env, tmp_path):
    root = tmp_path / "voc"
    write(root / "JPEGImages/a.jpg", encode_image(100, 80, seed=1))
    write(root / "JPEGImages/b.jpg", encode_image(100, 80, seed=2))
    write(root / "JPEGImages/c.jpg", encode_image(100, 80, seed=3))
    write(root / "Annotations/a.xml", voc_xml("a.jpg", [("open", 10, 10, 40, 70), ("closed", 50, 5, 90, 75)]))
    write(root / "Annotations/b.xml", voc_xml("b.jpg", []))
    write(root / "Annotations/z.xml", voc_xml("z.jpg", [("open", 1, 1, 9, 9)]))
    write(root / "Annotations/broken.xml", "<annotation><filename>")
    assert detect_format(root) == "voc"
    summary = import_path(store, root, env.name)
    assert (summary.added, summary.labelled, summary.unlabelled) == (3, 2, 1)
    assert summary.boxes == {"closed": 1, "open": 1}
    skipped = by_file(summary)
    assert "z.jpg" in skipped["z.xml"] and "not readable XML" in skipped["broken.xml"]


# --- the bad-input list of the issue: each refused naming the file, the rest imported ------

BAD_IMAGES = {
    "truncated.jpg": (encode_image(320, 240, seed=9)[:3000], "truncated or corrupt"),
    "text.jpg": (b"just some text, not an image\n" * 10, "not a JPEG or PNG"),
    "zero.jpg": (b"", "empty"),
    "huge.png": (png_claiming(30000, 30000), "megapixel limit"),
}


@pytest.mark.parametrize("name", BAD_IMAGES)
def test_bad_image_is_refused_rest_imported(store, env, tmp_path, name):
    data, message = BAD_IMAGES[name]
    write(tmp_path / "in" / "good1.jpg", encode_image(seed=1))
    write(tmp_path / "in" / name, data)
    write(tmp_path / "in" / "sub" / "good2.png", encode_image(seed=2, fmt="PNG"))
    summary = import_path(store, tmp_path / "in", env.name)
    assert summary.added == 2
    assert list(by_file(summary)) == [name] and message in by_file(summary)[name]
    assert_consistent(store, env)


def test_coco_box_outside_its_image(store, env, tmp_path):
    write(tmp_path / "images/in.jpg", encode_image(100, 80, seed=1))
    write(tmp_path / "images/out.jpg", encode_image(100, 80, seed=2))
    write(tmp_path / "annotations.json", coco_document(
        [{"id": 1, "file_name": "in.jpg"}, {"id": 2, "file_name": "out.jpg"}],
        [{"id": 1, "image_id": 1, "category_id": 0, "bbox": [1, 1, 20, 20]},
         {"id": 2, "image_id": 2, "category_id": 1, "bbox": [90, 10, 30, 20]}]))
    summary = import_path(store, tmp_path, env.name)
    assert summary.added == 1 and summary.labelled == 1
    reason = by_file(summary)["annotations.json"]
    assert "annotation 2 (open) of out.jpg lies outside the 100x80 image" in reason
    assert_consistent(store, env)


def test_voc_negative_width(store, env, tmp_path):
    write(tmp_path / "JPEGImages/good.jpg", encode_image(100, 80, seed=1))
    write(tmp_path / "JPEGImages/bad.jpg", encode_image(100, 80, seed=2))
    write(tmp_path / "Annotations/good.xml", voc_xml("good.jpg", [("open", 10, 10, 40, 70)]))
    write(tmp_path / "Annotations/bad.xml", voc_xml("bad.jpg", [("open", 60, 10, 40, 70)]))
    summary = import_path(store, tmp_path, env.name)
    assert summary.added == 1 and summary.boxes["open"] == 1
    assert "object 1 (open) has a negative width" in by_file(summary)["bad.xml"]
    assert_consistent(store, env)


def test_yolo_row_with_four_numbers(store, env, tmp_path):
    write(tmp_path / "data.yaml", "names: [closed, open]\n")
    write(tmp_path / "train/images/good.jpg", encode_image(100, 80, seed=1))
    write(tmp_path / "train/labels/good.txt", "1 0.5 0.5 0.2 0.2\n")
    write(tmp_path / "train/images/bad.jpg", encode_image(100, 80, seed=2))
    write(tmp_path / "train/labels/bad.txt", "0 0.5 0.5 0.2 0.2\n0 0.5 0.5 0.2\n")
    summary = import_path(store, tmp_path, env.name)
    assert summary.added == 1 and summary.boxes == {"closed": 0, "open": 1}
    assert "line 2: 4 numbers" in by_file(summary)["bad.txt"]
    assert_consistent(store, env)


def test_other_files_hidden_files_and_foreign_images(store, env, tmp_path):
    write(tmp_path / "a.jpg", encode_image(seed=1))
    write(tmp_path / "._a.jpg", b"\x00\x05\x16\x07 AppleDouble")  # macOS fork: never data
    write(tmp_path / ".DS_Store", b"\x00")
    write(tmp_path / "notes.md", "hello")
    write(tmp_path / "scan.bmp", b"BM")
    summary = import_path(store, tmp_path, env.name)
    assert summary.added == 1 and list(by_file(summary)) == ["scan.bmp"]


def test_reimport_is_idempotent_and_keeps_technician_labels(store, env, tmp_path):
    root = yolo_tree(tmp_path / "y")
    first = import_path(store, root, env.name)
    quarters = {c.sha256: c.quarter for c in store.captures(env.id)}
    a = next(c for c in store.captures(env.id, labelled=True) if len(store.boxes(c.id)) == 2)
    store.save_boxes(a.id, [Box(1, 1, 30, 30, 1)], author="ana", base_version=a.version)
    again = import_path(store, root, env.name)
    assert (again.added, again.existing, again.labelled) == (0, first.added, 0)
    assert {c.sha256: c.quarter for c in store.captures(env.id)} == quarters
    assert store.boxes(a.id) == [Box(1, 1, 30, 30, 1)]
    assert "kept the stored labels" in by_file(again)["a.txt"]


def test_labels_arrive_for_an_unlabelled_capture(store, env, tmp_path):
    root = yolo_tree(tmp_path / "y")
    import_path(store, root, env.name, fmt="images")
    assert store.captures(env.id, labelled=True) == []
    summary = import_path(store, root, env.name)
    assert summary.labelled == 3 and summary.added == 0


def test_file_order_and_names_do_not_change_quarters(store, tmp_path):
    images = [encode_image(16, 12, seed=i) for i in range(9)]
    for i, data in enumerate(images):
        write(tmp_path / "one" / f"{i:02d}.jpg", data)
        write(tmp_path / "two" / f"x{8 - i:02d}.jpg", data)
    quarters = []
    for name in ("one", "two"):
        env = store.create_environment(name, seed=5)
        import_path(store, tmp_path / name, name)
        quarters.append({c.sha256: c.quarter for c in store.captures(env.id)})
    assert quarters[0] == quarters[1]


def test_errors_before_anything_is_read(store, env, tmp_path):
    with pytest.raises(LabelError, match="no such file"):
        import_path(store, tmp_path / "missing", env.name)
    with pytest.raises(LabelError, match="--format"):
        import_path(store, tmp_path, env.name, fmt="csv")
    with pytest.raises(LabelError, match="no Pascal VOC"):
        import_path(store, tmp_path, env.name, fmt="voc")


def doorqual(capsys, *args):
    """Run the CLI in this process: (exit status, stdout, stderr)."""
    from app.cli import main

    status = main(list(args))
    out, err = capsys.readouterr()
    return status, out, err


def test_cli_import_json_and_errors(tmp_path, capsys):
    data = str(tmp_path / "data")
    root = yolo_tree(tmp_path / "y", names=("closed", "open", "semi"))
    write(root / "train/images/h.jpg", encode_image(100, 80, seed=5))
    write(root / "train/labels/h.txt", "2 0.5 0.5 0.2 0.2\n")
    assert doorqual(capsys, "env", "create", "lab", "--data", data)[0] == 0
    status, _, err = doorqual(capsys, "import", str(root), "--env", "lab", "--data", data)
    assert status == 2 and len(err.strip().splitlines()) == 1 and "'semi'" in err
    status, out, err = doorqual(capsys, "import", str(root), "--env", "lab", "--classes", "semi=closed",
                                "--json", "--data", data)
    assert status == 0, err
    document = json.loads(out)
    assert document["images"] == 5 and document["boxes"] == {"closed": 2, "open": 2}
    assert document["skipped"][0]["reason"] == "label file with no image of the same name"
    status, _, err = doorqual(capsys, "import", str(root), "--env", "nope", "--data", data)
    assert status == 2 and "doorqual env create" in err
    listed = json.loads(doorqual(capsys, "env", "list", "--json", "--data", data)[1])
    assert listed["environments"][0]["captures"] == 5


def test_cli_bad_input_is_one_line_and_exit_2_in_a_real_process(tmp_path):
    write(tmp_path / "in" / "a.jpg", encode_image(seed=1))
    run = subprocess.run([sys.executable, "-m", "app.cli", "import", str(tmp_path / "in"), "--env", "x",
                          "--data", str(tmp_path / "data")], cwd=REPO, capture_output=True, text=True)
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.startswith("doorqual import: no environment 'x'") and "Traceback" not in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1


def test_ros_bag_import_keeps_poses_and_times(store, env, tmp_path):
    bags = pytest.importorskip("tests.test_bags")
    path = tmp_path / "run.bag"
    bags.write_ros1(path)
    summary = import_path(store, path, env.name, topic="/camera/rgb/image_raw", fps=1, robot="giraff")
    assert summary.format == "bag" and (summary.added, summary.unlabelled) == (6, 6)
    captures = sorted(store.captures(env.id), key=lambda c: c.captured_at)
    assert [c.captured_at[:19] for c in captures][:2] == ["2023-11-14T22:13:20", "2023-11-14T22:13:21"]
    assert captures[1].pose == pytest.approx(bags._true_pose(1.0), abs=1e-6)
    assert captures[0].robot == "giraff" and captures[0].ext == "png"
    again = import_path(store, path, env.name, topic="/camera/rgb/image_raw", fps=1)
    assert (again.added, again.existing) == (0, 6)
    with pytest.raises(LabelError, match="image topics are /camera/rgb/image_raw"):
        import_path(store, path, env.name, topic="/wrong")


def test_labelimg_yolo_txt_beside_images_with_classes_txt(store, env, tmp_path):
    write(tmp_path / "classes.txt", "open\nclosed\n")
    write(tmp_path / "a.jpg", encode_image(100, 80, seed=1))
    write(tmp_path / "a.txt", "1 0.5 0.5 0.2 0.5\n")
    write(tmp_path / "b.jpg", encode_image(100, 80, seed=2))
    assert detect_format(tmp_path) == "yolo"
    summary = import_path(store, tmp_path, env.name)
    assert (summary.labelled, summary.unlabelled) == (1, 1) and summary.boxes == {"closed": 1, "open": 0}
    assert summary.notes["class names from classes.txt"] == 1


def test_coco_from_simulate_keeps_capture_metadata_and_leaves_the_map_out(store, env, tmp_path):
    root = tmp_path / "building_00"
    write(root / "images/day0_00000.jpg", encode_image(100, 80, seed=1))
    write(root / "images/day0_00001.jpg", encode_image(100, 80, seed=2))
    write(root / "map.png", encode_image(50, 50, seed=3, fmt="PNG"))
    write(root / "annotations.json", coco_document(
        [{"id": 0, "file_name": "day0_00000.jpg", "width": 100, "height": 80, "pose": [12.35, 1.5, 0.25],
          "camera_height": 0.1, "lighting": "night", "robot": "sim"},
         {"id": 1, "file_name": "day0_00001.jpg", "width": 100, "height": 80, "pose": [1, 2]}],
        [{"id": 0, "image_id": 0, "category_id": 0, "bbox": [65, 0, 30, 70]}]))
    summary = import_path(store, root, env.name)
    assert (summary.added, summary.labelled) == (1, 1)
    assert summary.notes["images outside the dataset's image folders (left out)"] == 1
    assert "pose must be three finite numbers" in by_file(summary)["day0_00001.jpg"]
    (cap,) = store.captures(env.id)
    assert (cap.pose, cap.camera_height, cap.lighting, cap.robot) == ((12.35, 1.5, 0.25), 0.1, "night", "sim")


def test_a_folder_without_images_is_refused(store, env, tmp_path):
    write(tmp_path / "notes.md", "nothing to see")
    with pytest.raises(LabelError, match="no JPEG or PNG images"):
        import_path(store, tmp_path, env.name)


def test_coco_file_names_cannot_leave_the_dataset(store, env, tmp_path):
    write(tmp_path / "outside.jpg", encode_image(seed=1))
    write(tmp_path / "d" / "sub" / "annotations.json", coco_document(
        [{"id": 1, "file_name": "../../outside.jpg"}, {"id": 2, "file_name": str(tmp_path / "outside.jpg")}], []))
    summary = import_path(store, tmp_path / "d", env.name)
    assert summary.added == 0 and len(summary.skipped) == 2


def test_voc_file_names_cannot_leave_the_dataset(store, env, tmp_path):
    write(tmp_path / "outside.jpg", encode_image(seed=1))
    write(tmp_path / "d" / "JPEGImages" / "in.jpg", encode_image(seed=2))
    write(tmp_path / "d" / "Annotations" / "a.xml", voc_xml("../../outside.jpg", []))
    summary = import_path(store, tmp_path / "d", env.name)
    assert summary.added == 1 and summary.labelled == 0  # only in.jpg, unlabelled
    assert "a.xml" in by_file(summary)


def duplicated_export(root: Path) -> Path:
    """A Roboflow-style export where the same bytes come in several splits: with equal boxes,
    with different boxes, with no label file, plus the quirks `yolo_tree` already has. More
    copies than a store batch holds, so copies meet inside one batch and across batches."""
    yolo_tree(root)
    same = encode_image(120, 90, seed=20)
    write(root / "train/images/same.jpg", same)
    write(root / "train/labels/same.txt", "0 0.5 0.5 0.2 0.5\n")
    write(root / "test/images/same-copy.jpg", same)
    write(root / "test/labels/same-copy.txt", "0 0.5 0.5 0.2 0.5\n")
    write(root / "valid/images/same-unlabelled.jpg", same)        # no label file: no opinion
    differ = encode_image(120, 90, seed=21)
    write(root / "test/images/differ.jpg", differ)                # test first by name, valid first by split
    write(root / "test/labels/differ.txt", "1 0.3 0.5 0.2 0.5\n")
    write(root / "valid/images/differ.jpg", differ)
    write(root / "valid/labels/differ.txt", "0 0.5 0.5 0.2 0.5\n")
    for k in range(40):                                           # 40 images x 2 splits, equal boxes
        image = encode_image(64, 48, seed=100 + k)
        for split in ("train", "valid"):
            write(root / f"{split}/images/many{k}.jpg", image)
            write(root / f"{split}/labels/many{k}.txt", "1 0.5 0.5 0.3 0.6\n")
    return root


def test_duplicates_across_splits_are_merged_and_conflicts_keep_the_first_split(store, env, tmp_path):
    root = duplicated_export(tmp_path / "dup")
    summary = import_path(store, root, env.name)
    # yolo_tree's 4 images + same + differ + 40 many: every one stored once.
    assert summary.added == 4 + 1 + 1 + 40
    assert summary.duplicates == 2 + 40     # same-copy, same-unlabelled, and one copy of each many{k}
    assert summary.conflicts == [{"files": ["valid/labels/differ.txt", "test/labels/differ.txt"],
                                  "kept": "valid/labels/differ.txt",
                                  "resolution": "kept the boxes of valid/labels/differ.txt"}]
    differ = next(c for c in store.captures(env.id) if store.boxes(c.id) and
                  store.image(c.id).shape[:2] == (90, 120) and store.boxes(c.id)[0].status == 0)
    assert [b.status.name for b in store.boxes(differ.id)] == ["CLOSED"]     # valid's label, not test's
    assert "conflicts: 1 image(s)" in summary.text() and "test/labels/differ.txt" in summary.text()
    assert_consistent(store, env)
    again = import_path(store, root, env.name)        # idempotent, and finishes too
    assert (again.added, again.existing) == (0, summary.added)


def test_on_conflict_skip_leaves_the_image_out_and_error_stores_nothing(store, env, tmp_path):
    root = duplicated_export(tmp_path / "dup")
    with pytest.raises(LabelError, match=r"1 image\(s\) come more than once with different boxes.*nothing was imported"):
        import_path(store, root, env.name, on_conflict="error")
    assert store.captures(env.id) == [] and stored_files(store) == []
    summary = import_path(store, root, env.name, on_conflict="skip")
    assert summary.added == 4 + 1 + 40
    assert summary.conflicts[0]["kept"] is None and summary.conflicts[0]["resolution"] == "image left out"
    with pytest.raises(LabelError, match="--on-conflict must be one of first, skip, error"):
        import_path(store, root, env.name, on_conflict="last")


def test_cli_on_conflict_in_json(tmp_path, capsys):
    from app.cli import main

    root = duplicated_export(tmp_path / "dup")
    data = str(tmp_path / "data")
    assert main(["env", "create", "real", "--data", data]) == 0
    capsys.readouterr()
    assert main(["import", str(root), "--env", "real", "--data", data, "--json"]) == 0
    document = json.loads(capsys.readouterr().out)
    assert document["duplicates"] == 42 and len(document["conflicts"]) == 1
    assert main(["import", str(root), "--env", "real", "--data", data, "--on-conflict", "error"]) == 2
    assert "nothing was imported" in capsys.readouterr().err
