"""Triggers over a real store: which jobs the labelling state queues, once, debounced, and which
results an edit makes stale. Results are written through storage.results as the worker does."""
from __future__ import annotations

import pytest
import torch

from app.worker.settings import LOCAL_GENERAL, WorkerSettings, general_checkpoint
from app.errors import UsageError
from app.worker.training_sets import label_fingerprint, training_fingerprint
from app.worker.triggers import Triggers
from models import Detector
from storage.clock import utc
from storage.queue import JobQueue
from storage.results import Results
from tests.worker_support import add_scenes, label_quarter
from vocabulary import TEST_SPLIT

torch.set_num_threads(1)


@pytest.fixture
def general(store):
    path = store.data_dir / LOCAL_GENERAL
    Detector.build("small").save(path)
    return path


@pytest.fixture
def truth(store, env):
    return add_scenes(store, env.id, 16, seed=3)


def triggers(store, **settings):
    return Triggers(store, JobQueue(store),
                    WorkerSettings(**{"debounce_s": 0.0, "prelabel": False, "assist": False, **settings}))


def fake_evaluation(results, model_id, env_id, fingerprint):
    """An evaluation row as the worker records one (scores in metrics.evaluate's shape)."""
    scores = {"mode": "paper", "ap": {"closed": 0.1, "open": 0.2}, "tp": 1, "fp": 0, "bfd": 0, "gt": 2,
              "tp_pct": 50.0, "fp_pct": 0.0, "bfd_pct": 0.0, "iou": 0.5, "rho_c": 0.75}
    return results.add_evaluation(model_id, env_id, TEST_SPLIT, scores, fingerprint=fingerprint)


def test_nothing_before_the_test_quarter_is_labelled(store, env, truth, general):
    label_quarter(store, env.id, 1, truth)
    assert triggers(store).sync() == []


def test_test_quarter_done_queues_the_baseline_once(store, env, truth, general):
    label_quarter(store, env.id, 4, truth)
    t = triggers(store)
    [job] = t.sync()
    assert job.kind == "evaluate" and job.key == f"evaluate:{env.id}:GD"
    gd = Results(store).model(job.payload["model_id"])
    assert (gd.kind, gd.path) == ("general", str(LOCAL_GENERAL))
    assert t.sync() == []  # still queued: not again
    assert triggers(store).sync() == []  # nor from a second worker's triggers
    assert len(JobQueue(store).jobs()) == 1


def test_no_general_detector_queues_a_job_that_says_so(store, env, truth, monkeypatch):
    import models.weights
    monkeypatch.setattr(models.weights, "shipped_general_path",
                        lambda must_exist=True: store.data_dir / "nowhere.pt")
    with pytest.raises(UsageError, match="no general detector is configured"):
        general_checkpoint(store, WorkerSettings())
    label_quarter(store, env.id, 4, truth)
    [job] = triggers(store).sync()
    assert job.payload["model_id"] is None


def test_quarters_in_order_queue_qualify_jobs(store, env, truth, general):
    for quarter in (4, 2):
        label_quarter(store, env.id, quarter, truth)
    t = triggers(store)
    assert [j.kind for j in t.sync()] == ["evaluate"]  # quarter 2 alone trains nothing
    label_quarter(store, env.id, 1, truth)
    jobs = t.sync()
    assert sorted((j.kind, j.payload.get("fraction")) for j in jobs) == [("qualify", 25), ("qualify", 50)]
    assert all(j.priority > JobQueue(store).jobs(kind="evaluate")[0].priority for j in jobs)


def test_an_edit_postpones_a_queued_job_instead_of_adding_one(store, env, truth, general):
    label_quarter(store, env.id, 4, truth)
    t = triggers(store, debounce_s=30.0)
    [job] = t.sync()
    assert job.run_after > utc(25)
    capture = store.captures(env.id, quarter=4)[0]
    store.save_boxes(capture.id, [], author="ana", base_version=capture.version)
    [moved] = t.sync()
    assert moved.id == job.id and moved.run_after > job.run_after
    assert moved.payload["fingerprint"] != job.payload["fingerprint"]
    assert len(JobQueue(store).jobs()) == 1


def test_editing_labels_a_result_used_marks_it_stale_and_queues_a_rerun(store, env, truth, general):
    for quarter in (4, 1):
        label_quarter(store, env.id, quarter, truth)
    t, queue, results = triggers(store), JobQueue(store), Results(store)
    gd_job = next(j for j in t.sync() if j.kind == "evaluate")
    # The worker ran it: an evaluation with the test labels' fingerprint, the job done.
    queue.claim("w", kinds=["evaluate"])
    test = label_fingerprint(store, env.id, (4,))
    evaluation = fake_evaluation(results, gd_job.payload["model_id"], env.id, test)
    queue.finish(gd_job.id, "w", {"evaluation": evaluation.id})
    # ... and QD25: a model from quarter 1.
    qd_job = queue.claim("w", kinds=["qualify"])
    gd = results.model(gd_job.payload["model_id"])
    model = results.add_model("qualified", general, environment_id=env.id, fraction=25, parent_id=gd.id,
                              fingerprint=training_fingerprint(store, env.id, gd, 25), job_id=qd_job.id)
    fake_evaluation(results, model.id, env.id, test)
    queue.finish(qd_job.id, "w", {"model_id": model.id})
    assert t.sync() == []  # everything is up to date

    capture = store.captures(env.id, quarter=1)[0]  # a training label changes
    store.save_boxes(capture.id, [], author="ana", base_version=capture.version)
    [rerun] = t.sync()
    assert (rerun.kind, rerun.payload["fraction"]) == ("qualify", 25)
    assert results.model(model.id).stale and queue.get(qd_job.id).stale
    assert not results.evaluation(evaluation.id).stale  # the baseline did not use quarter 1

    capture = store.captures(env.id, quarter=4)[0]  # a test label changes
    store.save_boxes(capture.id, [], author="ana", base_version=capture.version)
    jobs = t.sync()
    assert [j.key for j in jobs] == [f"evaluate:{env.id}:GD"]
    assert results.evaluation(evaluation.id).stale


def test_a_cancelled_job_is_not_queued_again_until_the_labels_change(store, env, truth, general):
    label_quarter(store, env.id, 4, truth)
    t, queue = triggers(store), JobQueue(store)
    [job] = t.sync()
    queue.cancel(job.id)
    assert t.sync() == []
    capture = store.captures(env.id, quarter=4)[0]
    store.save_boxes(capture.id, [], author="ana", base_version=capture.version)
    [again] = t.sync()
    assert again.id != job.id


def test_unlabelled_captures_get_prelabelled_by_the_best_model(store, env, truth, general):
    label_quarter(store, env.id, 4, truth)
    t = triggers(store, prelabel=True)
    jobs = {j.kind: j for j in t.sync()}
    assert jobs["prelabel"].payload["model_id"] == jobs["evaluate"].payload["model_id"]  # GD for now
    assert jobs["prelabel"].priority < jobs["evaluate"].priority
    # Marking every pending capture as pre-labelled by that model satisfies the trigger.
    gd = Results(store).model(jobs["prelabel"].payload["model_id"])
    for capture in store.captures(env.id, state="unlabelled"):
        store.db.execute("INSERT INTO prelabelled (capture_id, model, created) VALUES (?, ?, ?)",
                         [capture.id, gd.label, utc()])
    JobQueue(store).cancel(jobs["prelabel"].id)
    assert t.wants(env.id) and all(w.kind != "prelabel" for w in t.wants(env.id))


def test_deploy_on_request_needs_all_four_quarters(store, env, truth, general):
    for quarter in (4, 1, 2):
        label_quarter(store, env.id, quarter, truth)
    t = triggers(store)
    with pytest.raises(UsageError, match=r"finish labelling quarter\(s\) 3 first"):
        t.request_deploy(env.id)
    label_quarter(store, env.id, 3, truth)
    job = t.request_deploy(env.id)
    assert (job.kind, job.payload["fraction"], job.run_after) == ("deploy", 100, None)
    assert t.request_deploy(env.id).id == job.id  # asked twice: one job
    assert all(j.kind != "deploy" for j in t.sync())  # the triggers don't add another
