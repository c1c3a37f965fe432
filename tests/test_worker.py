"""End to end: a real store, drawn door images, the `small` DETR at a tiny input with a 1-epoch
recipe. The technician labels quarter by quarter; after each, a worker runs what the labels call
for, and the report grows GD, QD25, QD50, QD75 in order with increments."""
from __future__ import annotations

import json

import pytest
import torch

from app.cli import main
from app.report import build_report, write_report
from app.worker.settings import WorkerSettings
from app.worker.triggers import Triggers
from app.worker.run import run_worker
from models import Detector
from storage.queue import JobQueue
from storage.results import Results
from tests.worker_support import add_scenes, label_quarter, tiny_general, tiny_settings

torch.set_num_threads(1)
PER_QUARTER = 4


@pytest.mark.slow
def test_rows_appear_as_quarters_are_labelled(store, env, capsys):
    truth = add_scenes(store, env.id, 4 * PER_QUARTER, seed=5)
    tiny_general(store)
    tiny_settings(store, prelabel=True)

    assert run_worker(store.data_dir, threads=1, exit_when_idle=True) == 0  # nothing labelled: nothing to do
    assert build_report(store, env)["rows"] == []

    seen = []
    for quarter, expected in ((4, ["GD"]), (1, ["GD", "QD25"]), (2, ["GD", "QD25", "QD50"]),
                              (3, ["GD", "QD25", "QD50", "QD75"])):
        label_quarter(store, env.id, quarter, truth, seconds=36.0)
        run_worker(store.data_dir, threads=1, exit_when_idle=True)
        report = build_report(store, env)
        assert [r["name"] for r in report["rows"]] == expected
        seen.append(report)

    rows = seen[-1]["rows"]
    for above, row in zip(rows, rows[1:]):
        for status in ("closed", "open"):
            if row["ap"][status] is not None and above["ap"][status] is not None:
                assert row["increment_points"][status] == pytest.approx(row["ap"][status] - above["ap"][status])
            assert status in row["increment"]
    assert rows[0]["increment"] == {"closed": None, "open": None}
    # Labelling cost: 36 s per image of the training quarters.
    hours = {r["name"]: r["label_hours"] for r in rows}
    assert hours == pytest.approx({"GD": 0.0, "QD25": 4 * 36 / 3600, "QD50": 8 * 36 / 3600, "QD75": 12 * 36 / 3600})
    assert all(not r["stale"] for r in rows)
    assert seen[-1]["gt"] == sum(len(truth[c.id]) for c in store.captures(env.id, quarter=4))

    # One qualified model per fraction, fine-tuned from the GD, its checkpoint in the data dir.
    results = Results(store)
    gd = results.models(kind="general")[0]
    qualified = results.models(environment_id=env.id, kind="qualified")
    assert [(m.fraction, m.parent_id, m.name) for m in qualified] == [
        (25, gd.id, "QD25"), (50, gd.id, "QD50"), (75, gd.id, "QD75")]
    for model in qualified:
        detector = Detector.load(results.resolve(model.path))
        assert detector.meta["train_images"] == model.fraction // 25 * PER_QUARTER
        assert model.recipe["epochs"] == 1
    assert not (store.data_dir / "models" / "work").exists() or not any((store.data_dir / "models" / "work").iterdir())

    # Every job ran once; the unlabelled quarters were pre-labelled, by the GD first.
    jobs = JobQueue(store).jobs()
    assert all(j.state == "done" and j.attempts == 1 for j in jobs)
    kinds = [j.kind for j in jobs if j.kind != "prelabel"]
    assert kinds == ["evaluate", "qualify", "qualify", "qualify"]
    prelabels = [j for j in jobs if j.kind == "prelabel"]
    assert prelabels and prelabels[0].payload["model_id"] == gd.id
    assert any(j.payload["model_id"] == qualified[0].id for j in prelabels)  # then the best QD
    assert store.db["prelabelled"].count >= 3 * PER_QUARTER

    # The command line shows the same table and writes the plots.
    out = store.data_dir / "out"
    assert main(["report", "--env", env.name, "--data", str(store.data_dir), "--json", "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in printed["rows"]] == ["GD", "QD25", "QD50", "QD75"]
    assert {p.name for p in out.iterdir()} == {"report.json", "ap_vs_data.png", "tp_fp_bfd_vs_rho_c.png"}
    assert printed["sweep"]["name"] == "QD75"
    assert main(["jobs", "--data", str(store.data_dir)]) == 0
    listing = capsys.readouterr().out
    assert "qualify:1:75" in listing and "done" in listing


@pytest.mark.slow
def test_a_label_edit_makes_its_rows_stale_and_a_worker_redoes_them(store, env):
    truth = add_scenes(store, env.id, 2 * 4, seed=6)
    tiny_general(store)
    tiny_settings(store)
    for quarter in (4, 1):
        label_quarter(store, env.id, quarter, truth)
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    first = build_report(store, env)["rows"]

    capture = store.captures(env.id, quarter=1)[0]
    store.save_boxes(capture.id, [], author="ana", base_version=capture.version)  # a training label
    tiny_settings(store, debounce_s=3600.0)  # a technician still editing: the re-run waits
    Triggers(store, JobQueue(store), WorkerSettings.load(store)).sync()  # what a worker's poll does
    stale = build_report(store, env)["rows"]
    assert [(r["name"], r["stale"]) for r in stale] == [("GD", False), ("QD25", True)]
    [waiting] = JobQueue(store).jobs(states=["queued"])
    assert (waiting.kind, waiting.payload["fraction"]) == ("qualify", 25)

    tiny_settings(store)  # edits settled
    JobQueue(store).reschedule(waiting.id, waiting.payload, None)
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    again = build_report(store, env)["rows"]
    assert [(r["name"], r["stale"]) for r in again] == [("GD", False), ("QD25", False)]
    assert again[1]["model_id"] != first[1]["model_id"]
    assert again[0]["model_id"] == first[0]["model_id"] and again[0]["evaluated"] == first[0]["evaluated"]


def test_write_report_of_an_unlabelled_environment_says_what_to_do(store, env, tmp_path):
    from app.report import format_report

    report = build_report(store, env)
    assert "label the test quarter" in format_report(report)
    assert [p.name for p in write_report(store, env, report, tmp_path / "r")] == ["report.json"]


def test_captures_are_prelabelled_in_the_order_the_technician_opens_them(store, env):
    from app.label_order import protocol_order

    truth = add_scenes(store, env.id, 4 * PER_QUARTER, seed=7)
    tiny_general(store)
    tiny_settings(store, prelabel=True)
    label_quarter(store, env.id, 4, truth)  # the GD's baseline, then its pre-labels of the rest
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    written = [row[0] for row in store.db.execute("SELECT capture_id FROM prelabelled ORDER BY rowid")]
    offered = [c.id for c in protocol_order(store.captures(env.id, state="unlabelled"))]
    assert written == offered  # quarter 1 first, then 2 and 3, each by capture id
    assert written != sorted(written)  # (arrival order would interleave the quarters)
