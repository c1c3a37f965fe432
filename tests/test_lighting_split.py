"""The day/night split: AP and TP / FP / BFD per capture lighting in models.evaluation and
models.protocol, `doorqual evaluate` and `qualify` on COCO folders and an environment, and the
report from stored evaluations; nothing of it when the images are not both day and night."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from app.cli import main
from app.datasets import coco_lighting, coco_quarters, environment_lighting, environment_samples, lighting_tags
from app.report import build_report, format_report
from models import Detector, ModelError
from models.table import format_by_tag, table
from models.evaluation import ground_truth, score
from storage import Box
from storage.results import Results
from tests.test_protocol_cli import write_building
from vocabulary import TEST_SPLIT

torch.set_num_threads(1)

# Two day images (three doors, all found) and two night ones (two doors: one found, one given
# the wrong status; one background detection in an image with no door).
TRUTH = {0: [(10, 10, 40, 90, 0), (60, 10, 90, 90, 0)], 1: [(20, 20, 50, 90, 1)],
         2: [(10, 10, 40, 90, 0), (60, 10, 90, 90, 0)], 3: []}
PREDICTIONS = {0: [(10, 10, 40, 90, 0, 0.9), (60, 10, 90, 90, 0, 0.9)], 1: [(20, 20, 50, 90, 1, 0.9)],
               2: [(10, 10, 40, 90, 0, 0.9), (60, 10, 90, 90, 1, 0.8)], 3: [(5, 5, 30, 40, 0, 0.9)]}
TAGS = ["day", "day", "night", "night"]


def test_score_splits_ap_and_robot_counts_by_tag():
    evaluation = score(PREDICTIONS, TRUTH, tags=TAGS)
    assert (evaluation["robot"]["tp"], evaluation["robot"]["fp"], evaluation["robot"]["bfd"]) == (4, 1, 1)
    for mode in ("paper", "standard"):
        day, night = (evaluation[mode]["by_tag"][tag] for tag in ("day", "night"))
        assert list(evaluation[mode]["by_tag"]) == ["day", "night"]
        assert (day["images"], day["gt"], day["tp"], day["fp"], day["bfd"]) == (2, 3, 3, 0, 0)
        assert day["ap"] == {"closed": 1.0, "open": 1.0} and day["tp_pct"] == 100.0
        assert (night["images"], night["negative_images"], night["gt"]) == (2, 1, 2)
        assert (night["tp"], night["fp"], night["bfd"]) == (1, 1, 1)
        assert (night["tp_pct"], night["fp_pct"], night["bfd_pct"]) == (50.0, 50.0, 50.0)
        assert night["ap"] == {"closed": 0.5, "open": None}  # half the closed doors; no open door at night
    json.dumps(evaluation)
    plain = score(PREDICTIONS, TRUTH)
    assert "by_tag" not in plain["paper"] and "by_tag" not in plain["standard"]
    with pytest.raises(ModelError, match="3 tags for 4 images"):
        score(PREDICTIONS, TRUTH, tags=TAGS[:3])


def test_protocol_rows_and_text_by_tag():
    split = {"GD": score({i: p[:1] for i, p in PREDICTIONS.items()}, TRUTH, tags=TAGS),
             "QD25": score(PREDICTIONS, TRUTH, tags=TAGS)}
    document = table(split)
    gd, qd25 = document["rows"]
    assert gd["by_tag"]["day"]["tp"] == 2 and gd["by_tag"]["night"]["fp"] == 0
    assert qd25["by_tag"]["night"] == {
        "images": 2, "gt": 2, "ap": {"closed": 0.5, "open": None}, "ap_paper": {"closed": 0.5, "open": None},
        "ap_standard": {"closed": 0.5, "open": None}, "tp": 1, "fp": 1, "bfd": 1,
        "tp_pct": 50.0, "fp_pct": 50.0, "bfd_pct": 50.0}
    text = format_by_tag(document, "lighting")
    lines = text.splitlines()
    assert lines[0] == "by lighting (paper mode, rho_c 0.75)"
    assert lines[1].split() == ["Exp.", "Lighting", "Images", "GT", "AP", "closed", "AP", "open", "TP", "(TP%)",
                                "FP", "(FP%)", "BFD", "(BFD%)"]
    assert lines[4].split() == ["QD25", "day", "2", "3", "100", "100", "3", "(100%)", "0", "(0%)", "0", "(0%)"]
    assert lines[5].split() == ["night", "2", "2", "50", "--", "1", "(50%)", "1", "(50%)", "1", "(50%)"]
    plain = table({"GD": score(PREDICTIONS, TRUTH)})
    assert "by_tag" not in plain["rows"][0] and format_by_tag(plain, "lighting") == ""


# --- COCO folders: evaluate and qualify ----------------------------------------------------------

def with_lighting(folder: Path, lighting: dict[int, str]) -> Path:
    """Give the folder's images the lighting `doorqual simulate --lighting both` writes ({image id:
    lighting}; images left out have none)."""
    path = folder / "annotations.json"
    coco = json.loads(path.read_text())
    for image in coco["images"]:
        image.pop("lighting", None)
        if image["id"] in lighting:
            image["lighting"] = lighting[image["id"]]
    path.write_text(json.dumps(coco))
    return folder


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    path = tmp_path_factory.mktemp("gd") / "gd.pt"
    Detector.build(Detector.build("small").config.with_(input_short=96, input_max=128), seed=0).save(
        path, {"kind": "general"})
    return path


def evaluate(capsys, model, folder, *extra):
    assert main(["evaluate", "--model", str(model), "--dataset", str(folder), "--rho-c", "0",
                 "--data", str(folder.parent / "data"), *extra]) == 0
    return capsys.readouterr().out


def test_evaluate_a_coco_folder_of_day_and_night_images(tmp_path, model, capsys):
    # Images 0-2 by day (1 + 2 + 1 doors), 3-7 by night (2 + 1 + 2 + 1 + 2).
    folder = with_lighting(write_building(tmp_path / "b"), {i: "day" if i < 3 else "night" for i in range(8)})
    document = json.loads(evaluate(capsys, model, folder, "--json"))
    day, night = document["by_tag"]["day"], document["by_tag"]["night"]
    assert list(document["by_tag"]) == ["day", "night"]
    assert (day["images"], day["gt"], night["images"], night["gt"]) == (3, 4, 5, 8)
    # rho_c 0 keeps every query: the robot counts of the two lightings add up to the whole.
    for kind in ("tp", "fp", "bfd"):
        assert day[kind] + night[kind] == document[kind]
    assert day["bfd"] + night["bfd"] > 0
    # Each lighting's scores are those of its images evaluated alone.
    alone = tmp_path / "night-only"
    write_building(alone)
    coco = json.loads((alone / "annotations.json").read_text())
    coco["annotations"] = [a for a in coco["annotations"] if a["image_id"] >= 3]
    coco["images"] = [image for image in coco["images"] if image["id"] >= 3]
    (alone / "annotations.json").write_text(json.dumps(coco))
    by_itself = json.loads(evaluate(capsys, model, alone, "--json"))
    assert "by_tag" not in by_itself  # one lighting (none written, here): no split
    assert (night["tp"], night["fp"], night["bfd"], night["gt"]) == (
        by_itself["tp"], by_itself["fp"], by_itself["bfd"], by_itself["gt"])
    assert night["ap_paper"] == pytest.approx(by_itself["ap_paper"])
    assert night["ap_standard"] == pytest.approx(by_itself["ap_standard"])

    text = evaluate(capsys, model, folder)
    assert "by lighting (paper mode, rho_c 0.0)" in text
    assert text.splitlines()[-2].split()[:4] == ["gd", "day", "3", "4"]
    assert text.splitlines()[-1].split()[:3] == ["night", "5", "8"]


def test_no_split_without_both_day_and_night(tmp_path, model, capsys):
    folder = write_building(tmp_path / "b")
    for lighting in ({}, {i: "day" for i in range(8)}, {i: "night" if i else "unknown" for i in range(8)}):
        with_lighting(folder, lighting)
        assert "by_tag" not in json.loads(evaluate(capsys, model, folder, "--json"))
        assert "lighting" not in evaluate(capsys, model, folder)
    # Day and night with some unknown: the unknown images are a group of their own.
    with_lighting(folder, {0: "day", 1: "night"})
    assert list(json.loads(evaluate(capsys, model, folder, "--json"))["by_tag"]) == ["day", "night", "unknown"]
    assert lighting_tags([], coco_lighting([str(folder)])) is None


def test_qualify_a_coco_folder_splits_every_row_on_its_test_quarter(tmp_path, model, capsys):
    folder = write_building(tmp_path / "b")
    test = coco_quarters(folder, seed=0)[4]
    files = [Path(s.image).name for s in test]
    coco = json.loads((folder / "annotations.json").read_text())
    night = {image["id"] for image in coco["images"] if Path(image["file_name"]).name == files[0]}
    with_lighting(folder, {image["id"]: "night" if image["id"] in night else "day" for image in coco["images"]})
    assert main(["qualify", "--dataset", str(folder), "--model", str(model), "--epochs", "1", "--threads", "1",
                 "--json", "--data", str(tmp_path / "data")]) == 0
    document = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in document["rows"]] == ["GD", "QD25", "QD50", "QD75"]
    doors = {tag: sum(len(s.boxes) for s, own in zip(test, ["night"] + ["day"] * (len(test) - 1)) if own == tag)
             for tag in ("day", "night")}
    for row in document["rows"]:
        assert {tag: (split["images"], split["gt"]) for tag, split in row["by_tag"].items()} == {
            "day": (len(test) - 1, doors["day"]), "night": (1, doors["night"])}
        assert sum(split["gt"] for split in row["by_tag"].values()) == row["gt"]


# --- an environment: qualify --env and the report -------------------------------------------------

def both_lightings_store(store, env, jpeg, lightings=("day", "night")):
    """16 captures, alternating `lightings`, all labelled: quarter 4 by ana and ben (one closed
    door each), the rest by ana; ben corrects two of ana's boxes; label time for both."""
    for i in range(16):
        store.add_capture(env.id, jpeg(seed=i, width=160, height=120), lighting=lightings[i % len(lightings)])
    test = store.captures(env.id, quarter=4)
    others = [c for c in store.captures(env.id) if c.quarter != 4]
    for k, capture in enumerate(test):
        author = "ana" if k % 2 == 0 else "ben"
        store.save_boxes(capture.id, [Box(10, 10, 50, 100, 0)], author=author, base_version=0)
        store.record_label_time(capture.id, 600.0, author)
    for capture in others:
        store.save_boxes(capture.id, [Box(20, 10, 60, 100, 0)], author="ana", base_version=0)
        store.record_label_time(capture.id, 300.0, "ana")
    for capture in others[:2]:
        store.save_boxes(capture.id, [Box(22, 10, 60, 100, 0)], author="ben", base_version=1)
        store.record_label_time(capture.id, 120.0, "ben")
    return test


def stored_evaluations(store, env, worker_split: bool):
    """GD evaluated on the test quarter and stored as the worker stores it (one row per mode):
    every day door found, every night door given the wrong status; split by lighting when
    `worker_split`."""
    results = Results(store)
    path = store.data_dir / "models" / "gd.pt"
    Detector.build(Detector.build("small").config.with_(input_short=64, input_max=96)).save(path)
    gd = results.general_model(path)
    test = environment_samples(store, env.id, (4,))
    lighting = environment_lighting(store, env.id)
    truth = ground_truth(test)
    predictions = {i: [(*box[:4], box[4] if lighting[str(test[i].image)] == "day" else 1, 0.9) for box in boxes]
                   for i, boxes in truth.items()}
    tags = lighting_tags(test, lighting) if worker_split else None
    evaluation = score(predictions, truth, tags=tags)
    for mode in ("paper", "standard"):
        results.add_evaluation(gd.id, env.id, TEST_SPLIT, evaluation[mode],
                               sweep=evaluation["sweep"] if mode == "paper" else None, fingerprint="f")
    return test, lighting


def test_report_splits_by_lighting_and_shows_each_technician(store, env, jpeg):
    test = both_lightings_store(store, env, jpeg)
    stored_evaluations(store, env, worker_split=True)
    days = sum(c.lighting == "day" for c in test)
    nights = len(test) - days
    assert days and nights, "the seeded split puts day and night captures in quarter 4"
    report = build_report(store, env)
    gd = report["rows"][0]
    assert gd["by_tag"]["day"] == {"images": days, "gt": days, "ap": {"closed": 1.0, "open": None},
                                   "ap_paper": {"closed": 1.0, "open": None},
                                   "ap_standard": {"closed": 1.0, "open": None},
                                   "tp": days, "fp": 0, "bfd": 0, "tp_pct": 100.0, "fp_pct": 0.0, "bfd_pct": 0.0}
    assert gd["by_tag"]["night"]["ap"] == {"closed": 0.0, "open": None}
    assert (gd["by_tag"]["night"]["tp"], gd["by_tag"]["night"]["fp"], gd["by_tag"]["night"]["fp_pct"]) == (
        0, nights, 100.0)
    ana_test = (len(test) + 1) // 2
    assert report["technicians"] == [
        {"technician": "ana", "captures_labelled": 16 - len(test) + ana_test,
         "active_hours": pytest.approx((600 * ana_test + 300 * (16 - len(test))) / 3600),
         "captures_per_hour": pytest.approx((16 - len(test) + ana_test) * 3600 / (600 * ana_test + 300 * (16 - len(test)))),
         "changed_by_others": 2, "changed_share": pytest.approx(2 / (16 - len(test) + ana_test))},
        {"technician": "ben", "captures_labelled": len(test) - ana_test + 2,
         "active_hours": pytest.approx((600 * (len(test) - ana_test) + 240) / 3600),
         "captures_per_hour": pytest.approx((len(test) - ana_test + 2) * 3600 / (600 * (len(test) - ana_test) + 240)),
         "changed_by_others": 0, "changed_share": 0.0}]
    text = format_report(report)
    assert "by lighting (paper mode, rho_c 0.75)" in text
    lines = text.splitlines()
    assert next(line for line in lines if line.startswith("GD     day")).split() == [
        "GD", "day", str(days), str(days), "100", "--", f"{days}", "(100%)", "0", "(0%)", "0", "(0%)"]
    assert next(line for line in lines if line.lstrip().startswith("night ")).split() == [
        "night", str(nights), str(nights), "0", "--", "0", "(0%)", f"{nights}", "(100%)", "0", "(0%)"]
    ana, ben = report["technicians"]
    assert lines[-2].split() == ["ana", str(ana["captures_labelled"]), f"{ana['active_hours']:.2f}",
                                 f"{ana['captures_per_hour']:.1f}", "2", f"({100 * ana['changed_share']:.0f}%)"]
    assert lines[-1].split() == ["ben", str(ben["captures_labelled"]), f"{ben['active_hours']:.2f}",
                                 f"{ben['captures_per_hour']:.1f}", "0", "(0%)"]
    assert lines[-3].split() == ["Technician", "Labelled", "Hours", "Per", "hour", "Changed", "by",
                                             "others"]
    json.dumps(report)


def test_report_without_both_lightings_has_no_split(store, env, jpeg):
    both_lightings_store(store, env, jpeg, lightings=("day", "unknown"))
    stored_evaluations(store, env, worker_split=True)  # the tags the worker would pass: none
    report = build_report(store, env)
    assert "by_tag" not in report["rows"][0]
    assert "lighting" not in format_report(report)
    assert [t["technician"] for t in report["technicians"]] == ["ana", "ben"]


def test_imported_labels_are_no_technicians_work(store, env, tmp_path):
    from labeling.importer import import_path

    folder = with_lighting(write_building(tmp_path / "b"), {i: "day" if i % 2 else "night" for i in range(8)})
    import_path(store, folder, env.name)
    assert build_report(store, env)["technicians"] == []
    assert {c.lighting for c in store.captures(env.id)} == {"day", "night"}


def test_qualify_an_environment_splits_its_test_quarter(store, env, jpeg, model, capsys):
    test = both_lightings_store(store, env, jpeg)
    for capture in store.captures(env.id):
        if capture.quarter != 4:  # GD only: no row needs training
            store.skip(capture.id, author="ana", base_version=capture.version)
    lightings = [c.lighting for c in test]
    assert main(["qualify", "--env", env.name, "--model", str(model), "--json", "--data",
                 str(store.data_dir)]) == 0
    document = json.loads(capsys.readouterr().out)
    (gd,) = document["rows"]
    assert {tag: split["images"] for tag, split in gd["by_tag"].items()} == {
        "day": lightings.count("day"), "night": lightings.count("night")}
    assert gd["by_tag"]["day"]["gt"] == lightings.count("day")
    assert main(["qualify", "--env", env.name, "--model", str(model), "--data", str(store.data_dir)]) == 0
    assert "by lighting (paper mode" in capsys.readouterr().out
