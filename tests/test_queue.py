"""The job queue over a real SQLite store: order, atomic claims across processes, heartbeats,
attempts, cancel, release, keys."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import pytest

from storage import AlreadyExists, Store, StoreError
from storage.clock import utc
from storage.queue import JobQueue, LostJob


@pytest.fixture
def store(tmp_path):
    with Store.open(tmp_path / "data") as store:
        yield store


def test_claims_by_priority_then_age_and_waits_for_run_after(store):
    queue = JobQueue(store)
    late = queue.enqueue("qualify", {"k": 1}, priority=2)
    early = queue.enqueue("evaluate", {"m": 1}, priority=1)
    later = queue.enqueue("evaluate", {"m": 2}, priority=1, run_after=utc(3600))
    assert queue.claim("w").id == early.id
    assert queue.claim("w").id == late.id
    assert queue.claim("w") is None  # `later` is not due
    assert queue.get(later.id).state == "queued"
    queue.reschedule(later.id, {"m": 3}, None)
    job = queue.claim("w")
    assert (job.id, job.payload, job.state, job.attempts, job.worker) == (later.id, {"m": 3}, "running", 1, "w")


def test_claim_by_kind(store):
    queue = JobQueue(store)
    queue.enqueue("qualify")
    wanted = queue.enqueue("prelabel")
    assert queue.claim("w", kinds=["prelabel"]).id == wanted.id
    assert queue.claim("w", kinds=["prelabel"]) is None


def test_waiting_finds_a_due_job_no_worker_took(store):
    queue = JobQueue(store)
    queue.enqueue("qualify", run_after=utc(3600))                 # not due
    queue.enqueue("prelabel", run_after=utc(-60))                 # another kind
    assert queue.waiting(["qualify"], for_s=1.0) is None
    fresh = queue.enqueue("qualify")
    assert queue.waiting(["qualify"], for_s=30.0) is None         # due for less than 30 s
    assert queue.waiting(["qualify", "deploy"], for_s=0.0).id == fresh.id
    overdue = queue.enqueue("deploy", run_after=utc(-60))
    assert queue.waiting(["qualify", "deploy"], for_s=30.0).id == overdue.id
    queue.claim("w", kinds=["deploy"])                            # a worker took it
    assert queue.waiting(["deploy"], for_s=0.0) is None


def test_progress_and_finish_record_what_happened(store):
    queue = JobQueue(store)
    queue.enqueue("qualify")
    job = queue.claim("w")
    assert queue.progress(job.id, "w", fraction=0.5, epoch=2, epochs=4, loss=1.25, eta_s=30.0)
    seen = queue.get(job.id)
    assert (seen.progress, seen.epoch, seen.epochs, seen.loss, seen.eta_s) == (0.5, 2, 4, 1.25, 30.0)
    assert not queue.progress(job.id, "someone-else", fraction=0.9)
    done = queue.finish(job.id, "w", {"model_id": 7})
    assert (done.state, done.progress, done.result) == ("done", 1.0, {"model_id": 7})
    assert done.finished is not None
    with pytest.raises(LostJob):
        queue.finish(job.id, "w", {})


def test_a_failing_job_is_retried_then_failed_with_its_error(store):
    queue = JobQueue(store, max_attempts=3)
    job = queue.enqueue("qualify")
    for attempt in (1, 2, 3):
        claimed = queue.claim("w")
        assert (claimed.id, claimed.attempts) == (job.id, attempt)
        after = queue.fail(job.id, "w", f"boom {attempt}")
    assert (after.state, after.error, after.attempts) == ("failed", "boom 3", 3)
    assert queue.claim("w") is None


def test_a_permanent_error_fails_at_once(store):
    queue = JobQueue(store)
    job = queue.enqueue("evaluate")
    queue.claim("w")
    assert queue.fail(job.id, "w", "no general detector", retry=False).state == "failed"


def test_cancel_stops_a_running_job_and_its_results(store):
    queue = JobQueue(store)
    job = queue.enqueue("qualify")
    queue.claim("w")
    assert queue.heartbeat(job.id, "w")
    assert queue.cancel(job.id).state == "cancelled"
    assert not queue.heartbeat(job.id, "w")
    # A worker that writes its results with finish() in one transaction writes nothing.
    with pytest.raises(LostJob):
        with store.transaction() as db:
            db.execute("INSERT INTO environments (name, seed, created) VALUES ('x', 1, 'now')")
            queue.finish(job.id, "w", {})
    assert store.db["environments"].count == 0
    with pytest.raises(StoreError, match="cancelled already"):
        queue.cancel(job.id)


def test_stale_jobs_go_back_to_the_queue_and_fail_after_their_attempts(store):
    queue = JobQueue(store, max_attempts=2, stale_after_s=0.05)
    job = queue.enqueue("qualify")
    queue.claim("dead-1")
    time.sleep(0.1)
    [requeued] = queue.requeue_stale()
    assert (requeued.state, requeued.worker) == ("queued", None)
    assert "dead-1 stopped sending heartbeats" in requeued.error
    assert not queue.heartbeat(job.id, "dead-1")  # the old worker, if alive after all, stops
    queue.claim("dead-2")
    time.sleep(0.1)
    [failed] = queue.requeue_stale()
    assert (failed.state, failed.attempts) == ("failed", 2)


def test_a_beating_job_is_not_stale(store):
    queue = JobQueue(store, stale_after_s=0.3)
    job = queue.enqueue("qualify")
    queue.claim("w")
    for _ in range(4):
        time.sleep(0.1)
        queue.heartbeat(job.id, "w")
        assert queue.requeue_stale() == []


def test_release_hands_the_job_back_without_using_an_attempt(store):
    queue = JobQueue(store)
    job = queue.enqueue("qualify")
    queue.claim("w")
    assert queue.release(job.id, "w")
    back = queue.get(job.id)
    assert (back.state, back.attempts, back.worker) == ("queued", 0, None)
    assert queue.claim("v").attempts == 1


def test_one_live_job_per_key(store):
    queue = JobQueue(store)
    first = queue.enqueue("qualify", {"k": 1}, key="qualify:1:1")
    with pytest.raises(AlreadyExists, match="already queued or running"):
        queue.enqueue("qualify", {"k": 1}, key="qualify:1:1")
    queue.claim("w")
    queue.finish(first.id, "w")
    second = queue.enqueue("qualify", {"k": 1}, key="qualify:1:1")  # done jobs don't block
    assert queue.latest("qualify:1:1").id == second.id
    assert [j.id for j in queue.jobs(key="qualify:1:1")] == [first.id, second.id]


def test_bad_input_is_refused_with_a_reason(store):
    queue = JobQueue(store)
    with pytest.raises(StoreError, match="JSON-able"):
        queue.enqueue("qualify", {"x": object()})
    with pytest.raises(StoreError, match="needs a kind"):
        queue.enqueue("")
    with pytest.raises(StoreError, match="no job with id 99"):
        queue.get(99)
    with pytest.raises(StoreError, match="unknown job states"):
        queue.jobs(states=["runing"])
    assert store.db["jobs"].count == 0


def test_find_and_recent(store):
    queue = JobQueue(store)
    assert queue.find(1) is None and queue.recent(6) == []
    done, failed, cancelled, queued, later, running = (queue.enqueue("evaluate", {"n": n}) for n in range(6))
    assert queue.claim("w").id == done.id
    queue.finish(done.id, "w", {"train_images": 3})
    assert queue.claim("w").id == failed.id
    queue.fail(failed.id, "w", "broken", retry=False)
    queue.cancel(cancelled.id)
    for job in (queued, later):  # not due: the next claim takes `running`
        queue.reschedule(job.id, job.payload, utc(3600))
    assert queue.claim("w").id == running.id
    assert queue.find(done.id) == queue.get(done.id) and queue.find(done.id).result == {"train_images": 3}
    assert queue.find(running.id + 1) is None
    order = [running.id, later.id, queued.id, cancelled.id, failed.id, done.id]
    assert [j.id for j in queue.recent(10)] == order
    assert [j.id for j in queue.recent(3)] == order[:3]
    assert queue.recent(1)[0].state == "running"


CLAIMER = textwrap.dedent("""
    import os, sys, time
    from storage import Store
    from storage.queue import JobQueue
    store = Store.open(sys.argv[1])
    queue = JobQueue(store)
    name = sys.argv[2]
    print("ready", flush=True)
    while not os.path.exists(sys.argv[3]):  # both start claiming together
        time.sleep(0.01)
    while True:
        job = queue.claim(name)
        if job is None:
            break
        queue.finish(job.id, name, {"by": name})
        print(job.id, flush=True)
        time.sleep(0.005)  # a job's work: without it one claimer can hold the write lock throughout
""")


def test_two_processes_never_claim_the_same_job(store, tmp_path):
    queue = JobQueue(store)
    ids = [queue.enqueue("evaluate", {"n": n}).id for n in range(150)]
    go = tmp_path / "go"
    workers = [subprocess.Popen([sys.executable, "-c", CLAIMER, str(store.data_dir), name, str(go)],
                                stdout=subprocess.PIPE, text=True) for name in ("a", "b")]
    for process in workers:
        assert process.stdout.readline() == "ready\n"
    go.write_text("")
    claimed = {}
    for process, name in zip(workers, ("a", "b")):
        out, _ = process.communicate(timeout=120)
        assert process.returncode == 0
        claimed[name] = [int(line) for line in out.split()]
    everything = claimed["a"] + claimed["b"]
    assert sorted(everything) == ids  # each exactly once
    assert claimed["a"] and claimed["b"]  # both really took part
    for job in queue.jobs():
        assert job.state == "done" and job.attempts == 1
        assert job.id in claimed[job.result["by"]]


def test_every_table_stamps_time_in_one_format(tmp_path):
    # Text order is time order only when every row writes the same format: UTC with microseconds.
    import re

    from storage import Store
    from storage.accounts import Accounts

    store = Store.open(tmp_path / "data")
    env = store.create_environment("floor")
    job = JobQueue(store).enqueue("evaluate", {"env": env.id})
    Accounts(store).add_user("ana", "a long password")
    stamp = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{6}\+00:00$")
    stamps = [env.created, job.created, store.db.execute("SELECT created FROM users").fetchone()[0], utc(at=0)]
    assert all(stamp.match(s) for s in stamps), stamps
    assert utc(at=0) == "1970-01-01T00:00:00.000000+00:00" and utc(60, at=0) < utc(61, at=0)
