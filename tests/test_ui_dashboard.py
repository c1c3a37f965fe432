"""The dashboard's rows, table, plot and deployed model from real worker tables (app/ui/dashboard.py)."""
import numpy as np
import pytest

from app.ui import dashboard
from storage import Store
from storage.queue import JobQueue
from storage.results import Results


@pytest.fixture
def store(tmp_path):
    s = Store.open(tmp_path / "data")
    s.create_environment("floor", seed=1)
    return s


def checkpoint_file(store):
    """A model file the rows can point at (the table reads only its records)."""
    path = store.data_dir / "models" / "m.pt"
    path.parent.mkdir(exist_ok=True)
    path.write_bytes(b"checkpoint bytes")
    return path


def scores(closed, opened, mode="paper"):
    return {"mode": mode, "ap": {"closed": closed, "open": opened}, "tp": 8, "fp": 1, "bfd": 2,
            "gt": 10, "tp_pct": 80.0, "fp_pct": 10.0, "bfd_pct": 20.0, "iou": 0.5, "rho_c": 0.75}


def evaluated(results, model, env, closed, opened, fingerprint="f"):
    """Both modes' rows, as the worker stores an evaluation (standard AP a tenth higher)."""
    for mode, more in (("paper", 0.0), ("standard", 0.1)):
        results.add_evaluation(model.id, env.id, "quarter4", scores(closed + more, opened + more, mode),
                               fingerprint=fingerprint)


def test_rows_table_plot_and_deployed_model(store, tmp_path):
    env = store.environments()[0]
    results = Results(store)
    assert dashboard.qualification_rows(store, env.id) == []
    assert "No evaluation yet" in dashboard.table_markdown([])
    assert dashboard.deployed_model(store, env.id) is None
    ckpt = checkpoint_file(store)
    gd = results.add_model("general", ckpt)
    evaluated(results, gd, env, 0.40, 0.50)
    qd = results.add_model("qualified", ckpt, environment_id=env.id, fraction=25, parent_id=gd.id)
    evaluated(results, qd, env, 0.55, 0.70)
    rows = dashboard.qualification_rows(store, env.id)
    assert [r.name for r in rows] == ["GD", "QD25"]
    table = dashboard.table_markdown(rows)
    assert "| QD25 | 55.0 | +15.0 | 70.0 | +20.0 |" in table
    x, closed, opened = dashboard.plot_data(rows)
    assert x.tolist() == [0, 25] and np.allclose(closed, [40, 55]) and np.allclose(opened, [50, 70])
    assert dashboard.deployed_model(store, env.id) == ckpt


def test_jobs_listed_running_first(store):
    queue = JobQueue(store)
    first = queue.enqueue("evaluate", {"env": 1})
    queue.enqueue("qualify", {"env": 1, "quarter": 1})
    jobs = dashboard.active_jobs(store)
    assert {j["kind"] for j in jobs} == {"evaluate", "qualify"}
    assert all(j["state"] == "queued" for j in jobs)
    assert "evaluate · queued" in dashboard._job_line(next(j for j in jobs if j["id"] == _id(first)))


def _id(job):
    return job if isinstance(job, int) else job.id


def test_rows_by_lighting_when_the_evaluation_was_split(store, tmp_path):
    from models.evaluation import score

    env = store.environments()[0]
    results = Results(store)
    ckpt = checkpoint_file(store)
    gd = results.add_model("general", ckpt)
    truth = {0: [(10, 10, 40, 90, 0)], 1: [(10, 10, 40, 90, 0), (60, 10, 90, 90, 1)]}
    predictions = {0: [(10, 10, 40, 90, 0, 0.9)], 1: [(10, 10, 40, 90, 0, 0.9), (100, 10, 130, 90, 1, 0.9)]}
    split = score(predictions, truth, tags=["day", "night"])
    for mode in ("paper", "standard"):
        results.add_evaluation(gd.id, env.id, "quarter4", split[mode])
    (row,) = dashboard.qualification_rows(store, env.id)
    assert row.by_lighting == (dashboard.LightingScores("day", 1, 1.0, None, 100.0, 0.0, 0.0),
                               dashboard.LightingScores("night", 1, 1.0, 0.0, 50.0, 0.0, 50.0))
    text = dashboard.lighting_markdown([row])
    assert "**By lighting (paper mode, on the test quarter)**" in text
    assert "| GD | day | 1 | 100.0 | – | 100.0 | 0.0 | 0.0 |" in text
    assert "|  | night | 1 | 100.0 | 0.0 | 50.0 | 0.0 | 50.0 |" in text
    # Not split (one lighting, or a worker that did not pass them): no lighting table at all.
    whole = score(predictions, truth)
    for mode in ("paper", "standard"):
        results.add_evaluation(gd.id, env.id, "quarter4", whole[mode])
    (row,) = dashboard.qualification_rows(store, env.id)
    assert row.by_lighting == () and dashboard.lighting_markdown([row]) == ""


def test_technicians_table(store, jpeg):
    from storage import Box

    env = store.environments()[0]
    assert dashboard.technicians_markdown(dashboard.technicians(store, env.id)) == "_No labels saved yet._"
    caps = [store.add_capture(env.id, jpeg(seed=i)) for i in range(4)]
    for capture in caps:
        store.save_boxes(capture.id, [Box(10, 10, 50, 90, 0)], author="ana", base_version=0)
        store.record_label_time(capture.id, 450.0, "ana")  # 4 x 7.5 min = 0.5 h
    store.save_boxes(caps[0].id, [Box(12, 10, 50, 90, 0)], author="b|en", base_version=1)
    store.record_label_time(caps[0].id, 360.0, "b|en")
    text = dashboard.technicians_markdown(dashboard.technicians(store, env.id))
    assert text.splitlines() == [
        "| technician | labelled | active h | per hour | changed by others |", "|---|---|---|---|---|",
        "| ana | 4 | 0.50 | 8.0 | 1 (25 %) |", "| b\\|en | 1 | 0.10 | 10.0 | 0 (0 %) |"]


def test_dashboard_and_report_show_the_same_rows_and_hours(store, jpeg):
    from app.report import build_report
    from storage import Box

    env = store.environments()[0]
    results = Results(store)
    ckpt = checkpoint_file(store)
    for i in range(8):  # labelling time in every quarter, so a row's hours are not all zero
        capture = store.add_capture(env.id, jpeg(seed=i))
        store.save_boxes(capture.id, [Box(10, 10, 50, 90, 0)], author="ana", base_version=0)
        store.record_label_time(capture.id, 360.0 * (capture.quarter + 1), "ana")
    gd = results.add_model("general", ckpt)
    evaluated(results, gd, env, 0.40, 0.50)
    # QD25: a fresh evaluation, then a newer one made stale by a later edit: the fresh one shows.
    qd25 = results.add_model("qualified", ckpt, environment_id=env.id, fraction=25, parent_id=gd.id, label_hours=0.3)
    evaluated(results, qd25, env, 0.55, 0.60, fingerprint="before")
    evaluated(results, qd25, env, 0.65, 0.70, fingerprint="after")
    for e in results.evaluations(environment_id=env.id, model_id=qd25.id)[-2:]:
        results.mark_evaluation_stale(e.id)
    # QD50: only a stale evaluation, and no hours recorded by its training: its quarters' hours.
    qd50 = results.add_model("qualified", ckpt, environment_id=env.id, fraction=50, parent_id=gd.id)
    evaluated(results, qd50, env, 0.70, 0.75)
    for e in results.evaluations(environment_id=env.id, model_id=qd50.id):
        results.mark_evaluation_stale(e.id)

    for mode in ("paper", "standard"):
        report = build_report(store, env, mode=mode)["rows"]
        shown = dashboard.qualification_rows(store, env.id, mode=mode)
        assert [(r.name, r.ap_closed, r.ap_open, r.label_hours, r.stale) for r in shown] == [
            (r["name"], r["ap"]["closed"], r["ap"]["open"], r["label_hours"], r["stale"]) for r in report]
    rows = dashboard.qualification_rows(store, env.id)
    assert [(r.name, r.ap_closed, r.stale) for r in rows] == [("GD", 0.40, False), ("QD25", 0.55, False),
                                                              ("QD50", 0.70, True)]
    assert rows[0].label_hours == 0.0 and rows[1].label_hours == 0.3
    assert rows[2].label_hours == pytest.approx(store.label_hours(env.id, [1]) + store.label_hours(env.id, [2]))
    assert rows[2].label_hours > 0
