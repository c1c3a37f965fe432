"""Crash recovery with real `doorqual worker` processes: SIGKILL mid-training (a new worker
resumes from the last epoch checkpoint, one model row), SIGTERM (the job is handed back and
resumed), cancel (the worker drops the job, no model), and jobs that cannot succeed."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from app.worker.settings import WorkerSettings
from app.worker.run import WORK_DIR, run_worker
from app.cli import main
from storage.queue import JobQueue
from storage.results import Results
from tests.worker_support import add_scenes, label_quarter, tiny_general, tiny_settings

torch.set_num_threads(1)
EPOCHS = 8


@pytest.fixture
def qualifying(store, env):
    """Quarters 4 and 1 labelled (4 images each), a GD, an 8-epoch recipe: one GD evaluation
    then one long-enough QD25 fine-tuning."""
    truth = add_scenes(store, env.id, 16, seed=8)
    for quarter in (4, 1):
        label_quarter(store, env.id, quarter, truth)
    tiny_general(store)
    tiny_settings(store, epochs=EPOCHS, stale_after_s=1.5)
    return env


def start_worker(store) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "app.cli", "worker", "--data", str(store.data_dir), "--threads", "1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def wait_for_epoch(store, process, epoch: int, timeout: float = 120.0):
    """The qualify job once its progress says `epoch` epochs are done (checkpoint saved)."""
    queue, deadline = JobQueue(store), time.monotonic() + timeout
    while time.monotonic() < deadline:
        jobs = queue.jobs(kind="qualify", states=["running"])
        if jobs and jobs[0].epoch is not None and jobs[0].epoch > epoch:
            return jobs[0]
        assert process.poll() is None, process.stderr.read()
        time.sleep(0.05)
    raise AssertionError(f"the worker did not reach epoch {epoch} in {timeout} s")


def stop(process, sig=signal.SIGTERM, timeout: float = 60.0) -> int:
    process.send_signal(sig)
    try:
        return process.wait(timeout)
    finally:
        if process.poll() is None:
            process.kill()


@pytest.mark.slow
def test_sigkill_mid_training_resumes_from_the_last_epoch_checkpoint(store, qualifying):
    worker = start_worker(store)
    running = wait_for_epoch(store, worker, 2)
    stop(worker, signal.SIGKILL)
    killed = JobQueue(store).get(running.id)
    assert killed.state == "running" and killed.epoch >= 2  # nobody has noticed yet
    [workdir] = (store.data_dir / WORK_DIR).iterdir()
    assert (workdir / "last.pt").is_file()

    run_worker(store.data_dir, threads=1, exit_when_idle=True)  # notices the stale heartbeat

    done = JobQueue(store).get(running.id)
    assert (done.state, done.attempts) == ("done", 2)
    assert "stopped sending heartbeats" not in (done.error or "")  # cleared when claimed again
    resumed_epoch, _ = done.result["resumed_from"]
    assert 2 <= resumed_epoch < EPOCHS
    models = Results(store).models(kind="qualified")
    assert [(m.fraction, m.job_id) for m in models] == [(25, running.id)]  # exactly one row
    assert JobQueue(store).jobs(states=["running", "queued"]) == []
    assert not workdir.exists()


@pytest.mark.slow
def test_sigterm_hands_the_job_back_and_the_next_worker_resumes_it(store, qualifying):
    worker = start_worker(store)
    running = wait_for_epoch(store, worker, 1)
    assert stop(worker, signal.SIGTERM) == 0  # a clean exit
    back = JobQueue(store).get(running.id)
    assert (back.state, back.attempts, back.worker) == ("queued", 0, None)

    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    done = JobQueue(store).get(running.id)
    assert (done.state, done.attempts) == ("done", 1)
    assert tuple(done.result["resumed_from"]) >= (1, 0)
    assert len(Results(store).models(kind="qualified")) == 1


@pytest.mark.slow
def test_a_cancelled_job_stops_and_leaves_no_model(store, qualifying, capsys):
    worker = start_worker(store)
    running = wait_for_epoch(store, worker, 0)
    assert main(["jobs", "cancel", str(running.id), "--data", str(store.data_dir)]) == 0
    assert "cancelled job" in capsys.readouterr().out
    deadline = time.monotonic() + 30
    while (store.data_dir / WORK_DIR).exists() and any((store.data_dir / WORK_DIR).iterdir()):
        assert time.monotonic() < deadline, "the worker kept the cancelled job's checkpoints"
        time.sleep(0.1)
    assert stop(worker) == 0
    assert JobQueue(store).get(running.id).state == "cancelled"
    assert Results(store).models(kind="qualified") == []
    # The triggers respect the cancel: nothing is queued again for the same labels.
    assert JobQueue(store).jobs(states=["queued", "running"]) == []


def test_no_general_detector_fails_the_baseline_once_with_the_reason(store, env):
    truth = add_scenes(store, env.id, 8, seed=9)
    label_quarter(store, env.id, 4, truth)
    tiny_settings(store, general=str(store.data_dir / "missing.pt"))
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    [job] = JobQueue(store).jobs()
    assert (job.kind, job.state, job.attempts) == ("evaluate", "failed", 1)
    assert "missing.pt does not exist" in job.error
    # Configuring one queues the baseline again by itself.
    tiny_general(store)
    WorkerSettings.load(store).with_(general=None).save(store)
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    assert [j.state for j in JobQueue(store).jobs()] == ["failed", "done"]


def test_an_unknown_job_kind_fails_with_a_message(store):
    tiny_settings(store)
    job = JobQueue(store).enqueue("retrain-everything")
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    failed = JobQueue(store).get(job.id)
    assert failed.state == "failed" and "unknown job kind 'retrain-everything'" in failed.error


def test_bad_threads_is_a_one_line_error(store, capsys):
    assert main(["worker", "--threads", "0", "--data", str(store.data_dir)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--threads must be at least 1" in err
    assert main(["jobs", "cancel", "99", "--data", str(store.data_dir)]) == 2
    assert "no job with id 99" in capsys.readouterr().err
    assert os.path.isdir(store.data_dir)
