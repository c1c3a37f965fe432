"""`doorqual worker --ray`: the jobs' compute as tasks on a local Ray instance (2 CPUs). The GD
evaluation and an 8-epoch QD25 run through Ray; the fine-tuning's task process is SIGKILLed
after its second epoch, the queue retries the job and the new task resumes from the epoch
checkpoint the first one streamed back. The rows are those a local worker writes, once per job;
each equals what the same model scores in this process, and the weights equal an uninterrupted
fine-tuning here. A stopped worker hands its job back, a cancelled job's task stops, an error
the task raises fails the job once with its message."""
from __future__ import annotations

import logging
import os
import signal
import time
from pathlib import Path

import pytest
import ray
import torch

from app.datasets import environment_samples
from app.worker.compute import evaluate_samples, qualify_samples
from app.worker.settings import WorkerSettings
from app.report import build_report
from app.worker import run as local_worker
from app.worker.run import WORK_DIR
from models import Detector
from storage.queue import JobQueue
from storage.results import MODES, Results
from tests.worker_support import WorkerThread, add_scenes, label_quarter, tiny_general, tiny_settings

torch.set_num_threads(1)
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not Path("/proc/self/cmdline").is_file(), reason="finds Ray's task processes in /proc")]
# Enough epochs after the second that the kill, which follows the job's progress row (written
# at the next heartbeat), lands before the task ends even on an idle machine.
EPOCHS = 8


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False)
    yield
    ray.shutdown()


@pytest.fixture
def qualifying(store, env):
    """Quarters 4 and 1 labelled, a tiny GD, an 8-epoch recipe: a GD evaluation and a QD25."""
    truth = add_scenes(store, env.id, 16, seed=8)
    for quarter in (4, 1):
        label_quarter(store, env.id, quarter, truth)
    tiny_general(store)
    tiny_settings(store, epochs=EPOCHS)
    return env


def task_processes(function: str) -> list[int]:
    """Processes running the Ray task `function` (Ray titles them `ray::function`)."""
    found = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and (entry / "cmdline").read_bytes().startswith(f"ray::{function}".encode()):
                found.append(int(entry.name))
        except OSError:  # ended while we looked
            continue
    return found


def wait_until_no_task(function: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while task_processes(function):
        assert time.monotonic() < deadline, f"a Ray task {function} kept running"
        time.sleep(0.1)


def running_qualify(store, worker: WorkerThread, past_epoch: int, timeout: float = 90.0):
    """The qualify job once its progress is beyond `past_epoch` epochs (their checkpoint is in)."""
    queue, deadline = JobQueue(store), time.monotonic() + timeout
    while time.monotonic() < deadline:
        jobs = queue.jobs(kind="qualify", states=["running"])
        if jobs and jobs[0].epoch is not None and jobs[0].epoch > past_epoch:
            return jobs[0]
        assert worker.is_alive(), worker.error
        time.sleep(0.05)
    raise AssertionError(f"the qualify job did not get past epoch {past_epoch} in {timeout} s")


def kill_qualify_past(store, worker: WorkerThread, past_epoch: int, timeout: float = 90.0):
    """SIGKILL the qualify task as soon as its job's progress is beyond `past_epoch` epochs. The
    task's process is found while it trains, so the kill follows the progress row at once (a
    /proc scan after it could land an epoch later on a loaded machine); returns the job."""
    queue, deadline, pid = JobQueue(store), time.monotonic() + timeout, None
    while time.monotonic() < deadline:
        pid = pid or next(iter(task_processes("qualify_task")), None)
        jobs = queue.jobs(kind="qualify", states=["running"])
        if pid and jobs and jobs[0].epoch is not None and jobs[0].epoch > past_epoch:
            os.kill(pid, signal.SIGKILL)
            return jobs[0]
        assert worker.is_alive(), worker.error
        time.sleep(0.02)
    raise AssertionError(f"the qualify task did not get past epoch {past_epoch} in {timeout} s")


def test_jobs_run_as_ray_tasks_and_a_killed_task_resumes_from_its_epoch_checkpoint(store, qualifying, cluster,
                                                                                      caplog, tmp_path):
    caplog.set_level(logging.WARNING, logger="doorqual.worker")
    worker = WorkerThread(store, ray_address="auto", exit_when_idle=True)
    worker.start()
    running = kill_qualify_past(store, worker, past_epoch=2)
    [workdir] = (store.data_dir / WORK_DIR).iterdir()
    assert (workdir / "last.pt").is_file()  # streamed back by the task, kept on the server
    worker.finish()

    queue, results = JobQueue(store), Results(store)
    evaluate, qualify = queue.jobs()
    assert (evaluate.kind, evaluate.state, evaluate.attempts) == ("evaluate", "done", 1)
    assert (qualify.id, qualify.state, qualify.attempts) == (running.id, "done", 2)
    assert f"job {qualify.id} will be retried: ComputeLost: the Ray task died (WorkerCrashedError" in caplog.text
    resumed_epoch, _ = qualify.result["resumed_from"]
    assert 2 <= resumed_epoch < EPOCHS
    assert set(qualify.result) == {"model_id", "evaluations", "fingerprint", "train_images", "resumed_from"}
    assert not workdir.exists()

    # The rows a local worker writes: one qualified model (a checkpoint in the data directory)
    # and one evaluation per mode for each model, made by its job.
    gd = results.models(kind="general")[0]
    [qd] = results.models(kind="qualified")
    assert (qd.name, qd.fraction, qd.parent_id, qd.job_id) == ("QD25", 25, gd.id, qualify.id)
    trained = Detector.load(results.resolve(qd.path))
    assert trained.meta["row"] == "QD25" and trained.meta["train_images"] == qualify.result["train_images"]
    assert [h["epoch"] for h in trained.meta["history"]] == list(range(1, EPOCHS + 1))
    assert [r["name"] for r in build_report(store, qualifying)["rows"]] == ["GD", "QD25"]
    test, _, _ = local_worker.test_set(store, qualifying.id)
    for model, job in ((gd, evaluate), (qd, qualify)):
        rows = results.evaluations(model_id=model.id)
        assert sorted(r.mode for r in rows) == sorted(MODES) and {r.job_id for r in rows} == {job.id}
        here = evaluate_samples(Detector.load(results.resolve(model.path)), test, start=0.0, report=lambda step: None)
        for row in rows:
            assert row.ap == pytest.approx(here[row.mode]["ap"]) and (row.tp, row.fp) == (
                here[row.mode]["tp"], here[row.mode]["fp"])

    # The task got the same images, labels, weights and recipe, and the retry resumed where the
    # killed task's last epoch ended: the weights are an uninterrupted fine-tuning's.
    general = Detector.load(results.resolve(gd.path))
    recipe = local_worker.recipe_for(general, WorkerSettings.load(store))
    uninterrupted, _ = qualify_samples(general, environment_samples(store, qualifying.id, (1,)), test, recipe,
                                       tmp_path / "here", seed=0, threads=1, report=lambda step: None)
    ray_state = trained.model.state_dict()
    for name, tensor in uninterrupted.model.state_dict().items():
        assert torch.equal(tensor, ray_state[name]), name


def test_a_self_training_task_killed_in_its_student_resumes_there_and_equals_a_local_run(store, env, cluster,
                                                                                          tmp_path):
    from app.worker.training_sets import training_samples, unlabelled_samples

    truth = add_scenes(store, env.id, 16, seed=8)
    label_quarter(store, env.id, 4, truth)
    store.set_label_order(env.id, "active")
    pool = [c for c in store.captures(env.id) if c.quarter != 4]
    for capture in pool[:2]:  # QD15 of 12 training captures
        store.save_boxes(capture.id, truth[capture.id], author="ana", base_version=capture.version)
    tiny_general(store)
    tiny_settings(store, epochs=EPOCHS, batch_size=2, recipe={"pseudo_share": 0.5, "pseudo_min_score": 0.0})
    worker = WorkerThread(store, ray_address="auto", exit_when_idle=True)
    worker.start()
    deadline, pid, student = time.monotonic() + 120, None, None
    while student is None or not student.is_file():  # the student's first epoch, streamed back
        assert time.monotonic() < deadline and worker.is_alive(), worker.error
        pid = pid or next(iter(task_processes("qualify_task")), None)
        student = next(iter((store.data_dir / WORK_DIR).glob("*/student/last.pt")), None)
        time.sleep(0.02)
    os.kill(pid, signal.SIGKILL)
    worker.finish()

    [qualify] = JobQueue(store).jobs(kind="qualify")
    assert (qualify.state, qualify.attempts) == ("done", 2)
    assert qualify.result["resumed_from"][0] >= 1        # from the student's checkpoint, not the start
    results = Results(store)
    [qd] = results.models(kind="qualified")
    trained = Detector.load(results.resolve(qd.path))
    assert trained.meta["pseudo_images"] == trained.meta["unlabelled_images"] == len(pool) - 2
    general = Detector.load(results.resolve(results.models(kind="general")[0].path))
    test, _, _ = local_worker.test_set(store, env.id)
    here, _ = qualify_samples(general, training_samples(store, env.id, 15, "active"), test,
                              local_worker.recipe_for(general, WorkerSettings.load(store)), tmp_path / "here",
                              seed=0, threads=1, report=lambda step: None,
                              unlabelled=unlabelled_samples(store, env.id, 15, "active"))
    ray_state = trained.model.state_dict()
    for name, tensor in here.model.state_dict().items():
        assert torch.equal(tensor, ray_state[name]), name


def test_a_stopped_worker_hands_its_job_back_and_the_next_resumes_it(store, qualifying, cluster):
    worker = WorkerThread(store, ray_address="auto")
    worker.start()
    running = running_qualify(store, worker, past_epoch=1)
    worker.stop.set()  # what SIGTERM does
    worker.finish()
    back = JobQueue(store).get(running.id)
    assert (back.state, back.attempts, back.worker) == ("queued", 0, None)
    wait_until_no_task("qualify_task")

    again = WorkerThread(store, ray_address="auto", exit_when_idle=True)
    again.start()
    again.finish()
    done = JobQueue(store).get(running.id)
    assert (done.state, done.attempts) == ("done", 1)
    assert tuple(done.result["resumed_from"]) >= (1, 0)
    assert len(Results(store).models(kind="qualified")) == 1


def test_a_cancelled_job_cancels_its_task_and_leaves_no_model(store, qualifying, cluster):
    tiny_settings(store, epochs=50)  # long enough to be cancelled mid-way
    worker = WorkerThread(store, ray_address="auto")
    worker.start()
    running = running_qualify(store, worker, past_epoch=0)
    assert task_processes("qualify_task")
    JobQueue(store).cancel(running.id)
    wait_until_no_task("qualify_task")  # Ray stops the task: training ends at its next step
    worker.stop.set()
    worker.finish()
    assert JobQueue(store).get(running.id).state == "cancelled"
    assert Results(store).models(kind="qualified") == []
    assert JobQueue(store).jobs(states=["queued", "running"]) == []


def test_an_error_the_task_raises_fails_the_job_once_with_its_message(store, env, cluster):
    truth = add_scenes(store, env.id, 8, seed=9)
    label_quarter(store, env.id, 4, truth)
    tiny_settings(store)
    (store.data_dir / "models").mkdir(parents=True, exist_ok=True)
    (store.data_dir / "models" / "general.pt").write_bytes(b"not a checkpoint")  # read on the node only
    worker = WorkerThread(store, ray_address="auto", exit_when_idle=True)
    worker.start()
    worker.finish()
    [job] = JobQueue(store).jobs()
    assert (job.kind, job.state, job.attempts) == ("evaluate", "failed", 1)
    assert "is not a readable torch checkpoint" in job.error and "ray::" not in job.error
