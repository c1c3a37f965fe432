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


def scores(closed, opened):
    return {"mode": "paper", "ap": {"closed": closed, "open": opened}, "tp": 8, "fp": 1, "bfd": 2,
            "gt": 10, "tp_pct": 80.0, "fp_pct": 10.0, "bfd_pct": 20.0, "iou": 0.5, "rho_c": 0.75}


def test_rows_table_plot_and_deployed_model(store, tmp_path):
    env = store.environments()[0]
    results = Results(store)
    assert dashboard.qualification_rows(store, env.id) == []
    assert "No evaluation yet" in dashboard.table_markdown([])
    assert dashboard.deployed_model(store, env.id) is None
    ckpt = store.data_dir / "models" / "m.pt"
    ckpt.parent.mkdir(exist_ok=True)
    ckpt.write_bytes(b"checkpoint bytes")
    gd = results.add_model("general", ckpt)
    results.add_evaluation(gd.id, env.id, "quarter4", scores(0.40, 0.50))
    qd = results.add_model("qualified", ckpt, environment_id=env.id, fraction=25, parent_id=gd.id)
    results.add_evaluation(qd.id, env.id, "quarter4", scores(0.55, 0.70))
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
