"""Whatever a label file holds, import either stores sound labels or reports the file: it never
crashes, and never stores a box outside its image."""
from __future__ import annotations

import json
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from labeling import LabelError
from labeling.importer import import_path
from storage import Store
from storage.records import box_problem
from tests.conftest import encode_image

IMAGE = encode_image(40, 30, seed=1)
numbers = st.one_of(st.integers(-5, 5), st.floats(allow_nan=True, allow_infinity=True),
                    st.floats(-0.2, 1.2))
rows = st.lists(numbers, min_size=0, max_size=11).map(lambda values: " ".join(map(str, values)))
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-10, 100) | st.floats(-10, 100) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
    max_leaves=20)


def check_store(store):
    for env in store.environments():
        for capture in store.captures(env.id):
            assert store.image_path(capture.id).is_file()
            for box in store.boxes(capture.id):
                assert box_problem(box, capture.width, capture.height) is None


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lines=st.lists(st.one_of(rows, st.text(max_size=20)), max_size=6))
def test_any_yolo_label_file(lines):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "y"
        (root / "images").mkdir(parents=True)
        (root / "labels").mkdir()
        (root / "data.yaml").write_text("names: [closed, open]\n")
        (root / "images/a.jpg").write_bytes(IMAGE)
        (root / "labels/a.txt").write_text("\n".join(lines))
        with Store.open(Path(tmp) / "data") as store:
            store.create_environment("e")
            try:
                summary = import_path(store, root, "e")
            except LabelError:
                return
            assert summary.added + len(summary.skipped) >= 1
            check_store(store)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(annotations=st.lists(st.one_of(json_values, st.fixed_dictionaries(
    {"id": st.integers(0, 3), "image_id": st.integers(0, 2), "category_id": st.integers(-1, 2),
     "bbox": st.lists(numbers, max_size=5)}), st.fixed_dictionaries(
        {"image_id": st.one_of(st.just(1), json_values), "category_id": json_values, "bbox": json_values})),
    max_size=5),
    images_extra=st.dictionaries(st.sampled_from(["width", "height", "pose", "lighting", "robot", "camera_height", "captured_at"]),
                                 json_values, max_size=3))
def test_any_coco_annotations(annotations, images_extra):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "c"
        (root / "images").mkdir(parents=True)
        (root / "images/a.jpg").write_bytes(IMAGE)
        document = {"images": [{"id": 1, "file_name": "a.jpg", **images_extra}],
                    "annotations": annotations,
                    "categories": [{"id": 0, "name": "closed"}, {"id": 1, "name": "open"}]}
        (root / "annotations.json").write_text(json.dumps(document))
        with Store.open(Path(tmp) / "data") as store:
            store.create_environment("e")
            try:
                import_path(store, root, "e")
            except LabelError:
                return
            check_store(store)


xml_text = st.one_of(numbers.map(str), st.text(alphabet="0123456789.-eE xyz", max_size=6))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(objects=st.lists(st.tuples(st.sampled_from(["open", "closed", ""]), xml_text, xml_text, xml_text,
                                  xml_text), max_size=4),
       size=st.tuples(xml_text, xml_text))
def test_any_voc_objects(objects, size):
    from xml.sax.saxutils import escape

    body = "".join(f"<object><name>{n}</name><bndbox><xmin>{escape(a)}</xmin><ymin>{escape(b)}</ymin>"
                   f"<xmax>{escape(c)}</xmax><ymax>{escape(d)}</ymax></bndbox></object>"
                   for n, a, b, c, d in objects)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "v"
        (root / "JPEGImages").mkdir(parents=True)
        (root / "Annotations").mkdir()
        (root / "JPEGImages/a.jpg").write_bytes(IMAGE)
        (root / "Annotations/a.xml").write_text(
            f"<annotation><filename>a.jpg</filename><size><width>{escape(size[0])}</width>"
            f"<height>{escape(size[1])}</height></size>{body}</annotation>")
        with Store.open(Path(tmp) / "data") as store:
            store.create_environment("e")
            try:
                import_path(store, root, "e")
            except LabelError:
                return
            check_store(store)
