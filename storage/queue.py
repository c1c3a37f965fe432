"""`JobQueue`: the `jobs` table as a durable work queue shared by any number of workers.

    queue = JobQueue(store)
    job = queue.enqueue("evaluate", {"environment_id": 1}, key="evaluate:1:7")
    job = queue.claim("worker-a")                 # atomic: no two workers get the same job
    queue.progress(job.id, "worker-a", fraction=0.5, epoch=2, epochs=4, loss=1.3, eta_s=40)
    queue.finish(job.id, "worker-a", {"model_id": 3})

A running job carries its worker's heartbeat; `requeue_stale` puts a job whose worker stopped
beating back in the queue (its training resumes from the last epoch checkpoint). Every claim is
an attempt; the `max_attempts`-th failure (an error or a dead worker) leaves the job `failed` with
its error text. A cancelled running job is noticed by its worker at the next heartbeat. Jobs with
a `key` are unique among queued and running jobs, so triggers in several workers don't pile up
duplicates.
"""
from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from typing import Any, Iterable

from storage.clock import utc
from storage.errors import AlreadyExists, StoreError
from vocabulary import JOB_STATES as STATES
from vocabulary import LIVE_STATES
MAX_ATTEMPTS = 3
STALE_AFTER_S = 60.0  # a worker beats every few seconds; a minute of silence means it is gone


class LostJob(StoreError):
    """The job is no longer this worker's: cancelled, or re-queued after a missed heartbeat."""


@dataclass(frozen=True)
class Job:
    id: int
    kind: str
    payload: dict[str, Any]
    state: str
    progress: float
    epoch: int | None
    epochs: int | None
    loss: float | None
    eta_s: float | None
    heartbeat: str | None
    attempts: int
    error: str | None
    worker: str | None
    result: dict[str, Any] | None
    stale: bool
    created: str
    started: str | None
    finished: str | None
    key: str | None
    run_after: str | None
    priority: int

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class JobQueue:
    def __init__(self, store, *, max_attempts: int = MAX_ATTEMPTS, stale_after_s: float = STALE_AFTER_S):
        self.store = store
        self.max_attempts = max_attempts
        self.stale_after_s = stale_after_s

    # --- producing --------------------------------------------------------------------------

    def enqueue(self, kind: str, payload: dict[str, Any] | None = None, *, key: str | None = None,
                run_after: str | None = None, priority: int = 0) -> Job:
        """Queue a job. With `key`, a live (queued or running) job of that key is refused."""
        if not isinstance(kind, str) or not kind:
            raise StoreError("a job needs a kind, e.g. 'evaluate'")
        text = _json(payload or {}, "payload")
        try:
            with self.store.transaction() as db:
                cursor = db.execute(
                    "INSERT INTO jobs (kind, payload, state, key, run_after, priority, created)"
                    " VALUES (?, ?, 'queued', ?, ?, ?, ?)",
                    [kind, text, key, run_after, int(priority), utc()])
                job_id = cursor.lastrowid
        except sqlite3.IntegrityError:
            raise AlreadyExists(f"a job with key {key!r} is already queued or running; "
                             "cancel it first or wait for it") from None
        return self.get(job_id)

    def reschedule(self, job_id: int, payload: dict[str, Any], run_after: str | None) -> bool:
        """Replace a still-queued job's payload and start time (a debounced re-run); False when
        it is no longer queued."""
        with self.store.transaction() as db:
            cursor = db.execute(
                "UPDATE jobs SET payload = ?, run_after = ? WHERE id = ? AND state = 'queued'",
                [_json(payload, "payload"), run_after, int(job_id)])
            return cursor.rowcount == 1

    # --- consuming --------------------------------------------------------------------------

    def claim(self, worker: str, *, kinds: Iterable[str] | None = None) -> Job | None:
        """Take the next due queued job (lowest priority number, then oldest) for `worker`, or
        None. One UPDATE picks and takes it, so two workers never get the same job."""
        stamp = utc()
        where, params = ["state = 'queued'", "(run_after IS NULL OR run_after <= ?)"], [stamp]
        if kinds is not None:
            kinds = list(kinds)
            where.append(f"kind IN ({', '.join('?' * len(kinds))})")
            params += kinds
        with self.store.transaction() as db:
            row = db.execute(
                "UPDATE jobs SET state = 'running', worker = ?, heartbeat = ?, started = ?,"
                " attempts = attempts + 1, error = NULL"
                f" WHERE id = (SELECT id FROM jobs WHERE {' AND '.join(where)}"
                " ORDER BY priority, id LIMIT 1) RETURNING id",
                [worker, stamp, stamp, *params]).fetchone()
        return None if row is None else self.get(row[0])

    def heartbeat(self, job_id: int, worker: str) -> bool:
        """Say `worker` is still on the job; False when the job is no longer its own (then stop)."""
        with self.store.transaction() as db:
            cursor = db.execute(
                "UPDATE jobs SET heartbeat = ? WHERE id = ? AND state = 'running' AND worker = ?",
                [utc(), int(job_id), worker])
            return cursor.rowcount == 1

    def progress(self, job_id: int, worker: str, *, fraction: float, epoch: int | None = None,
                 epochs: int | None = None, loss: float | None = None, eta_s: float | None = None) -> bool:
        """Record progress (fraction 0..1) and beat; False when the job is no longer its own.
        Epoch, epochs and loss left None keep their last values (an evaluation after training)."""
        fraction = min(1.0, max(0.0, float(fraction)))
        with self.store.transaction() as db:
            cursor = db.execute(
                "UPDATE jobs SET progress = ?, epoch = COALESCE(?, epoch), epochs = COALESCE(?, epochs),"
                " loss = COALESCE(?, loss), eta_s = ?, heartbeat = ?"
                " WHERE id = ? AND state = 'running' AND worker = ?",
                [fraction, epoch, epochs, loss, eta_s, utc(), int(job_id), worker])
            return cursor.rowcount == 1

    def finish(self, job_id: int, worker: str, result: dict[str, Any] | None = None) -> Job:
        """Mark the job done with its result. Raises LostJob when it is no longer `worker`'s, so a
        caller that writes results in the same transaction writes nothing."""
        with self.store.transaction() as db:
            cursor = db.execute(
                "UPDATE jobs SET state = 'done', progress = 1, result = ?, finished = ?, eta_s = 0"
                " WHERE id = ? AND state = 'running' AND worker = ?",
                [_json(result or {}, "result"), utc(), int(job_id), worker])
            if cursor.rowcount != 1:
                raise LostJob(f"job {job_id} is no longer run by {worker} (cancelled or re-queued)")
        return self.get(job_id)

    def fail(self, job_id: int, worker: str, error: str, *, retry: bool = True) -> Job:
        """Record an error. The job goes back to the queue unless it has had its attempts (or
        `retry` is False: an error that another try cannot fix), then it is `failed`."""
        with self.store.transaction() as db:
            job = self.get(job_id)
            if job.state != "running" or job.worker != worker:
                raise LostJob(f"job {job_id} is no longer run by {worker} (cancelled or re-queued)")
            final = not retry or job.attempts >= self.max_attempts
            db.execute(
                "UPDATE jobs SET state = ?, error = ?, worker = NULL, finished = ? WHERE id = ?",
                ["failed" if final else "queued", str(error), utc() if final else None, job.id])
        return self.get(job_id)

    def release(self, job_id: int, worker: str) -> bool:
        """Put a job this worker is stopping on (SIGTERM) back in the queue; the attempt is not
        counted, the checkpoint stays, the next worker resumes. False when it was not its own."""
        with self.store.transaction() as db:
            cursor = db.execute(
                "UPDATE jobs SET state = 'queued', worker = NULL, attempts = MAX(0, attempts - 1)"
                " WHERE id = ? AND state = 'running' AND worker = ?", [int(job_id), worker])
            return cursor.rowcount == 1

    def waiting(self, kinds: Iterable[str], *, for_s: float) -> Job | None:
        """The oldest queued job of `kinds` that has been due for `for_s` seconds and is still
        unclaimed (so no worker is free to take it), or None."""
        kinds = list(kinds)
        rows = list(self.store.db["jobs"].rows_where(
            f"state = 'queued' AND kind IN ({', '.join('?' * len(kinds))}) AND COALESCE(run_after, created) <= ?",
            [*kinds, utc(-for_s)], order_by="priority, id", limit=1))
        return _job(rows[0]) if rows else None

    # --- managing ---------------------------------------------------------------------------

    def cancel(self, job_id: int) -> Job:
        """Cancel a queued or running job (its worker stops at the next heartbeat)."""
        with self.store.transaction() as db:
            job = self.get(job_id)
            if job.state not in LIVE_STATES:
                raise StoreError(f"job {job_id} is {job.state} already; only queued or running jobs "
                                 "can be cancelled")
            db.execute("UPDATE jobs SET state = 'cancelled', finished = ? WHERE id = ?", [utc(), job.id])
        return self.get(job_id)

    def requeue_stale(self) -> list[Job]:
        """Jobs whose worker has not beaten for `stale_after_s` go back to the queue (or to
        `failed` when that was their last attempt). Returns the jobs changed."""
        cutoff = utc(-self.stale_after_s)
        changed = []
        with self.store.transaction() as db:
            rows = db.execute(
                "SELECT id, worker, heartbeat, attempts FROM jobs WHERE state = 'running'"
                " AND (heartbeat IS NULL OR heartbeat < ?)", [cutoff]).fetchall()
            for job_id, worker, heartbeat, attempts in rows:
                final = attempts >= self.max_attempts
                error = (f"worker {worker} stopped sending heartbeats (last at {heartbeat}); "
                         f"attempt {attempts} of {self.max_attempts}")
                db.execute(
                    "UPDATE jobs SET state = ?, worker = NULL, error = ?, finished = ? WHERE id = ?",
                    ["failed" if final else "queued", error, utc() if final else None, job_id])
                changed.append(job_id)
        return [self.get(job_id) for job_id in changed]

    def mark_stale(self, job_id: int) -> None:
        """Flag a done job's result as made from labels that have changed since."""
        with self.store.transaction() as db:
            db.execute("UPDATE jobs SET stale = 1 WHERE id = ?", [int(job_id)])

    # --- reading ----------------------------------------------------------------------------

    def get(self, job_id: int) -> Job:
        """The job with this id; StoreError when there is none."""
        job = self.find(job_id)
        if job is None:
            raise StoreError(f"no job with id {job_id}; list them with `doorqual jobs`")
        return job

    def find(self, job_id: int) -> Job | None:
        """The job with this id, or None when there is none."""
        rows = list(self.store.db["jobs"].rows_where("id = ?", [int(job_id)]))
        return _job(rows[0]) if rows else None

    def recent(self, limit: int) -> list[Job]:
        """At most `limit` jobs: running ones first, then queued ones, then the finished
        (done, failed, cancelled); newest first within each."""
        rows = self.store.db["jobs"].rows_where(
            order_by="CASE state WHEN 'running' THEN 0 WHEN 'queued' THEN 1 ELSE 2 END, id DESC",
            limit=int(limit))
        return [_job(row) for row in rows]

    def jobs(self, *, states: Iterable[str] | None = None, key: str | None = None,
             kind: str | None = None) -> list[Job]:
        """Jobs, oldest first, optionally of some states, one key or one kind."""
        where, params = [], []
        if states is not None:
            states = list(states)
            unknown = sorted(set(states) - set(STATES))
            if unknown:
                raise StoreError(f"unknown job states {unknown}; known: {', '.join(STATES)}")
            where.append(f"state IN ({', '.join('?' * len(states))})")
            params += states
        if key is not None:
            where.append("key = ?")
            params.append(key)
        if kind is not None:
            where.append("kind = ?")
            params.append(kind)
        rows = self.store.db["jobs"].rows_where(" AND ".join(where) or None, params, order_by="id")
        return [_job(row) for row in rows]

    def latest(self, key: str) -> Job | None:
        """The newest job with `key`, whatever its state."""
        rows = list(self.store.db["jobs"].rows_where("key = ?", [key], order_by="id DESC", limit=1))
        return _job(rows[0]) if rows else None


def _json(value: Any, what: str) -> str:
    try:
        return json.dumps(value, sort_keys=True)
    except (TypeError, ValueError) as error:
        raise StoreError(f"a job's {what} must be JSON-able ({error})") from None


def _job(row: dict) -> Job:
    return Job(
        id=row["id"], kind=row["kind"], payload=json.loads(row["payload"] or "{}"), state=row["state"],
        progress=row["progress"], epoch=row["epoch"], epochs=row["epochs"], loss=row["loss"],
        eta_s=row["eta_s"], heartbeat=row["heartbeat"], attempts=row["attempts"], error=row["error"],
        worker=row["worker"], result=json.loads(row["result"]) if row["result"] else None,
        stale=bool(row["stale"]), created=row["created"], started=row["started"],
        finished=row["finished"], key=row["key"], run_after=row["run_after"], priority=row["priority"],
    )
