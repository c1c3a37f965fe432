"""Assist models: suggestions that learn the building while the technician labels. A real store,
drawn door images, the tiny `small` DETR; the worker runs what the labels call for."""
from __future__ import annotations

import time
from datetime import datetime, timedelta, timezone

import pytest
import torch
from fastapi.testclient import TestClient

from app.report import build_report
from app.server import create_app
from app.ui.dashboard import qualification_rows
from app.ui.suggestions import suggestion_source
from app.datasets import environment_samples
from app.worker.run import (ASSIST_FROZEN_STRIDE, ASSIST_START_SLACK, CheckCapture, assist_offered, assist_recipe,
                            check_actions, recipe_for, run_worker)
from app.worker.settings import LOCAL_GENERAL, WorkerSettings
from app.worker.training_sets import ASSIST_CHECK_MIN, ASSIST_CHECK_SHARE, assist_check_split, assist_threshold
from app.worker.triggers import Triggers
from storage.queue import JobQueue
from storage.results import Results
from models import Detector
from models.recipes import Recipe
from vocabulary import QUARTERS
from tests.worker_support import WorkerThread, add_scenes, label_quarter, tiny_general, tiny_settings

torch.set_num_threads(1)


def label(store, captures, truth) -> None:
    for capture in captures:
        store.save_boxes(capture.id, truth[capture.id], author="ana", base_version=capture.version)


def suggested_by(store, env_id: int) -> set[str]:
    """The models whose detections are the unlabelled captures' suggestions now."""
    return {s.model for c in store.captures(env_id, state="unlabelled") for s in store.suggestions(c.id)}


def test_assist_models_are_due_as_the_labels_grow_geometrically():
    due = [assist_threshold(n, 8, 1.5) for n in (0, 7, 8, 11, 12, 17, 18, 26, 27, 41)]
    assert due == [None, None, 8, 8, 12, 12, 18, 18, 27, 41]
    assert [assist_threshold(n, 2, 1.1) for n in (2, 3, 4)] == [2, 3, 4]  # each at least one more


@pytest.mark.slow
def test_the_worker_trains_assist_models_whose_detections_are_the_suggestions(store, env):
    truth = add_scenes(store, env.id, 16, seed=11)
    tiny_general(store)
    tiny_settings(store, prelabel=True, prelabel_min_score=0.0, assist=True, assist_first=3, assist_growth=2.0,
                  assist_epochs=1)
    results = Results(store)
    test_quarter = store.captures(env.id, quarter=4)
    label(store, test_quarter[:2], truth)                  # two labels: not yet
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    assert results.models(environment_id=env.id, kind="assist") == []
    assert suggested_by(store, env.id) == set()            # the UI runs the general detector itself

    label(store, test_quarter[2:], truth)                  # the whole test quarter: 4 labels
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    general = results.models(kind="general")[0]
    (first,) = results.models(environment_id=env.id, kind="assist")
    assert first.train_images == 4 and first.parent_id == general.id
    qualified = recipe_for(Detector.load(store.data_dir / LOCAL_GENERAL), WorkerSettings.load(store))
    # The qualified recipe for assist_epochs, its backbone at the rate of the rest.
    assert Recipe.from_dict(first.recipe) == qualified.with_(epochs=1, pseudo_share=0.0, lr_backbone=qualified.lr)
    assert qualified.lr_backbone < qualified.lr  # so the assist model's differs from the rows'
    assert suggested_by(store, env.id) == {first.label}
    # Never a row of the table, never scored on the test quarter it trained on.
    assert [r["name"] for r in build_report(store, env)["rows"]] == ["GD"]
    assert [r.name for r in qualification_rows(store, env.id)] == ["GD"]
    with TestClient(create_app(store.data_dir, local_mode=True), client=("127.0.0.1", 50000)) as api:
        assert [r["name"] for r in api.get(f"/api/v1/environments/{env.name}/report").json()["rows"]] == ["GD"]
        assert api.get(f"/api/v1/environments/{env.name}/model").status_code == 404  # never deployed
    assert results.evaluations(model_id=first.id) == []
    assert suggestion_source(store, env.id, first.label).startswith("assist model, 4 labels, ")

    label(store, store.captures(env.id, quarter=1)[:2], truth)  # 6 labels: 3 x 2 is due
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    second = results.assist_model(env.id)
    assert second.train_images == 6 and second.id != first.id
    assert JobQueue(store).find(second.job_id).result["started_from"] == first.id  # from the newest
    assert suggested_by(store, env.id) == {second.label}

    # Turned off: no more assist models, and the suggestions come from the protocol's models again.
    settings = WorkerSettings.load(store)
    settings.with_(assist=False).save(store)
    label(store, store.captures(env.id, quarter=1)[2:] + store.captures(env.id, quarter=2)[:4], truth)
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    assert len(results.models(environment_id=env.id, kind="assist")) == 2
    assert suggested_by(store, env.id) == {results.deployed_model(env.id).label}  # QD50 now
    assert not [j for j in JobQueue(store).jobs(states=["queued", "running"]) if j.kind == "assist"]


def test_an_assist_model_is_checked_on_the_newest_labels_it_did_not_train_on(store, env):
    truth = add_scenes(store, env.id, 20, seed=15)
    captures = store.captures(env.id)
    order = captures[::-1]  # labelled newest-arrived first, so "newest" is by label time, not by id
    label(store, order[:14], truth)
    fitted, check = assist_check_split(store, env.id, environment_samples(store, env.id, QUARTERS))
    assert len(fitted) == 14 and check == []  # a fifth of 14 is under ASSIST_CHECK_MIN: all train
    label(store, order[14:20], truth)
    fitted, check = assist_check_split(store, env.id, environment_samples(store, env.id, QUARTERS))
    assert len(check) == int(20 * ASSIST_CHECK_SHARE) >= ASSIST_CHECK_MIN
    assert {s.image_id for s in check} == {c.id for c in order[16:20]}  # the last four labelled
    assert {s.image_id for s in fitted} == {c.id for c in order[:16]}
    store.save_boxes(order[0].id, truth[order[0].id][:0], author="ana", base_version=store.capture(order[0].id).version)
    assert {s.image_id for s in assist_check_split(store, env.id, environment_samples(store, env.id, QUARTERS))[1]} \
        == {c.id for c in order[16:20]}  # an edit later keeps when a capture was first labelled


def test_an_assist_model_trains_its_backbone_past_stride_8_whatever_the_qualified_recipe_freezes():
    frozen = WorkerSettings(qualified_recipe={"frozen_stride": 32})  # the quick mnv2-oid-qd-frozen
    for config, settings, qualified_stride in (("mnv2-oid", frozen, 32), ("mnv2-oid", WorkerSettings(), 8),
                                               ("small", WorkerSettings(), 4)):
        detector = Detector.build(config)
        qualified, assist = recipe_for(detector, settings), assist_recipe(detector, settings)
        assert qualified.frozen_stride == qualified_stride
        assert assist.frozen_stride == min(qualified_stride, ASSIST_FROZEN_STRIDE)
        assert assist.lr_backbone == assist.lr and assist.epochs == settings.assist_epochs
        assert assist.pseudo_share == 0


def test_an_assist_model_is_offered_only_when_its_suggestions_cost_no_more_actions():
    assert assist_offered(3, general=3) and not assist_offered(4, general=3)  # the GD: matched outright
    assert assist_offered(3, start=5, general=5) and not assist_offered(3, start=5, general=2)  # each rival
    # Against the assist model it started from, only a clear loss: more than ASSIST_START_SLACK.
    slack = 1 + ASSIST_START_SLACK
    assert assist_offered(int(30 * slack), start=30, general=99)
    assert not assist_offered(int(30 * slack) + 1, start=30, general=99)
    assert not assist_offered(6, start=5) and assist_offered(5, start=5)  # a tenth of 5 is no action
    assert assist_offered(None) and assist_offered(2)  # no check captures, no rival: nothing to judge by


@pytest.mark.slow
def test_the_worker_keeps_an_assist_model_only_by_its_check_and_records_it(store, env):
    truth = add_scenes(store, env.id, 20, seed=16)
    tiny_general(store)
    tiny_settings(store, assist=True, assist_first=15, assist_growth=1.3, assist_epochs=1)
    label(store, store.captures(env.id)[:15], truth)
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    (job,) = JobQueue(store).jobs(kind="assist", states=["done"])
    outcome = job.result
    assert outcome["check"]["captures"] == 3 and outcome["train_images"] == 12
    # The first starts from the general detector: its figure is its real score on the three held-out labels.
    _, check = assist_check_split(store, env.id, environment_samples(store, env.id, QUARTERS))
    general = Detector.load(store.data_dir / LOCAL_GENERAL)
    assert set(outcome["check"]) == {"captures", "doors", "actions", "general_actions"}
    assert outcome["check"]["doors"] == sum(len(s.boxes) for s in check)
    assert outcome["check"]["general_actions"] == check_actions(general, Results(store).models(kind="general")[0].label,
                                                              [CheckCapture.of(sample) for sample in check])
    # At least a save per capture and a drawing per door its suggestions miss.
    assert outcome["check"]["actions"] >= len(check)
    assert_kept_by_its_check(store, env, job)
    run_worker(store.data_dir, threads=1, exit_when_idle=True)  # the same labels: not trained again
    assert len(JobQueue(store).jobs(kind="assist")) == 1

    label(store, store.captures(env.id)[15:20], truth)  # 20 labels: the next is due (15 x 1.3)
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    second = next(j for j in JobQueue(store).jobs(kind="assist", states=["done"]) if j.id != job.id)
    assert second.result["check"]["captures"] == 4 and second.result["train_images"] == 16
    from_first = job.result["offered"]  # then the second starts from it, and is checked against both
    assert (second.result["started_from"] == job.result.get("model_id")) is from_first
    assert ("start_actions" in second.result["check"]) is from_first and "general_actions" in second.result["check"]
    assert_kept_by_its_check(store, env, second)


def assert_kept_by_its_check(store, env, job) -> None:
    """The assist job's model is recorded (and its file kept) exactly when its suggestions would
    cost no more actions on the check captures than the general detector's, and at most
    ASSIST_START_SLACK more than those of the assist model it started from."""
    check = job.result["check"]
    offered = check["actions"] <= check["general_actions"] and (
        "start_actions" not in check or check["actions"] <= check["start_actions"] * (1 + ASSIST_START_SLACK))
    assert job.result["offered"] is offered
    kept = [m.job_id for m in Results(store).models(environment_id=env.id, kind="assist")]
    assert (job.id in kept) is offered and (job.result.get("model_id") is not None) is offered
    assert (store.data_dir / "models" / f"env-{env.id}" / f"assist-job{job.id}.pt").exists() is offered


def test_a_running_assist_job_is_cancelled_when_more_labels_make_a_newer_one_due(store, env):
    truth = add_scenes(store, env.id, 16, seed=12)
    tiny_general(store)
    queue = JobQueue(store)
    triggers = Triggers(store, queue, WorkerSettings(debounce_s=0.0, prelabel=False, assist_first=3,
                                                     assist_growth=2.0))
    captures = store.captures(env.id)
    label(store, captures[:3], truth)
    triggers.sync()
    (job,) = [j for j in queue.jobs(states=["queued"]) if j.kind == "assist"]
    assert job.payload["labelled"] == 3
    claimed = queue.claim("w1", kinds=["assist"])
    assert claimed.id == job.id
    label(store, captures[3:6], truth)
    triggers.sync()
    assert queue.get(job.id).state == "cancelled"
    (newer,) = [j for j in queue.jobs(states=["queued"]) if j.kind == "assist"]
    assert newer.payload["labelled"] == 6
    # The queue runs a qualified row before an assist model.
    assert triggers_priority("qualify") < triggers_priority("assist")


def test_a_running_assist_model_steps_aside_for_a_due_row_and_resumes_after_it(store, env):
    truth = add_scenes(store, env.id, 16, seed=13)
    tiny_general(store)
    # One assist model, long enough to be running when the rows fall due; no newer one after it.
    tiny_settings(store, assist=True, assist_first=3, assist_growth=100.0, assist_epochs=40)
    label(store, store.captures(env.id, quarter=2)[:3], truth)   # no row's quarter
    queue = JobQueue(store)
    with WorkerThread(store):
        assist = wait_for(lambda: training_assist_job(queue))
        # Labelled while it trains: the running job's own look at the labels queues the rows.
        label_quarter(store, env.id, 4, truth)
        label_quarter(store, env.id, 1, truth)
        wait_for(lambda: queue.get(assist.id).state == "done" or None)
    done = queue.get(assist.id)
    rows = {j.kind: j for j in queue.jobs() if j.kind in ("evaluate", "qualify")}
    assert set(rows) == {"evaluate", "qualify"} and all(j.state == "done" for j in rows.values())
    assert all(j.finished < done.finished for j in rows.values())  # neither waited for the assist model
    assert done.result["resumed_from"] is not None                  # it went on from where it stepped aside
    assert done.result["train_images"] == 3                         # on the captures it started with
    assert done.attempts == 1                                       # stepping aside is not a failed try
    assert Results(store).assist_model(env.id).train_images == 3


def test_a_single_worker_cancels_its_running_assist_model_when_a_newer_one_falls_due(store, env):
    truth = add_scenes(store, env.id, 16, seed=14)
    tiny_general(store)
    tiny_settings(store, assist=True, assist_first=3, assist_growth=2.0, assist_epochs=30)
    pool = store.captures(env.id, quarter=2) + store.captures(env.id, quarter=3)
    label(store, pool[:3], truth)
    queue = JobQueue(store)
    with WorkerThread(store):
        first = wait_for(lambda: training_assist_job(queue))
        label(store, pool[3:6], truth)  # 6 labels: 3 x 2 is due while the first trains
        newer = wait_for(lambda: next((j for j in queue.jobs(kind="assist", states=["done"])), None))
    assert queue.get(first.id).state == "cancelled"  # by the worker's own look at the labels
    assert newer.id != first.id and newer.result["train_images"] == 6
    assert [m.train_images for m in Results(store).models(environment_id=env.id, kind="assist")] == [6]


def training_assist_job(queue):
    """The running assist job once it has reported progress (it is training), else None."""
    return next((j for j in queue.jobs(states=["running"]) if j.kind == "assist" and j.progress > 0), None)


def wait_for(found, timeout_s: float = 240.0):
    deadline = time.monotonic() + timeout_s
    while (value := found()) is None:
        assert time.monotonic() < deadline, "the worker did not get there in time"
        time.sleep(0.05)
    return value


def triggers_priority(kind: str) -> int:
    from app.worker.triggers import PRIORITY

    return PRIORITY[kind]


def test_the_labelling_tab_names_an_assist_model_by_its_labels_and_age(store, env, tmp_path):
    results = Results(store)
    path = store.data_dir / "models" / "assist.pt"
    path.parent.mkdir(exist_ok=True)
    path.write_bytes(b"weights")
    model = results.add_model("assist", path, environment_id=env.id, name="assist", train_images=24)
    later = datetime.fromisoformat(model.created) + timedelta(minutes=3, seconds=10)
    assert suggestion_source(store, env.id, model.label, now=later) == "assist model, 24 labels, 3 min ago"
    assert suggestion_source(store, env.id, "QD25@abc", now=later) == "model `QD25@abc`"
    assert suggestion_source(store, env.id, model.label, now=later + timedelta(hours=5)).endswith("5 h ago")
    assert datetime.fromisoformat(model.created).tzinfo == timezone.utc


def test_suggestions_come_from_the_model_that_trained_on_more_labels(store, env):
    results = Results(store)
    path = store.data_dir / "models" / "m.pt"
    path.parent.mkdir(exist_ok=True)
    path.write_bytes(b"weights")
    tiny_general(store)
    triggers = Triggers(store, JobQueue(store), WorkerSettings())
    general = triggers.general()
    assert triggers.suggestion_model(env.id, general).id == general.id
    assist = results.add_model("assist", path, environment_id=env.id, parent_id=general.id, name="assist",
                               train_images=12)
    assert triggers.suggestion_model(env.id, general).id == assist.id
    qd = results.add_model("qualified", path, environment_id=env.id, fraction=25, parent_id=general.id,
                           train_images=10)
    assert triggers.suggestion_model(env.id, general).id == assist.id      # 12 labels beat 10
    qd50 = results.add_model("qualified", path, environment_id=env.id, fraction=50, parent_id=general.id,
                             train_images=20)
    assert triggers.suggestion_model(env.id, general).id == qd50.id
    results.add_model("qualified", path, environment_id=env.id, fraction=75, parent_id=general.id)
    assert triggers.suggestion_model(env.id, general).kind == "qualified"  # no count recorded: it wins
    off = Triggers(store, JobQueue(store), WorkerSettings(assist=False))
    results.mark_model_stale(qd50.id)
    assert off.suggestion_model(env.id, off.general()).kind == "qualified" and qd.id
