"""The background worker: runs the qualification protocol by itself while the technician labels.

    run_worker("doorqual-data", threads=1)        # `doorqual worker --threads 1`
    run_worker("doorqual-data", ray_address="auto")  # `doorqual worker --ray auto`

Each poll it re-queues jobs of dead workers, runs the triggers (app/worker/triggers.py) and claims the
next due job. While a job runs, a thread beats its heartbeat; training writes progress (epoch,
loss, ETA) every few seconds and saves a checkpoint every epoch. SIGTERM (or `stop_event`) stops
the job at the next step, saves where it was and hands the job back to the queue; a cancelled
job stops the same way. A SIGKILLed worker's job is re-queued once its heartbeat is stale and
resumes from the last epoch checkpoint. Results (model and evaluation rows) are written in the
same transaction that marks the job done, so a job makes its rows exactly once.

The compute of evaluate and qualify jobs (app/worker/compute.py) runs in this process, or with
`ray_address` as a Ray task on a cluster (app/worker/cluster.py); the queue, the heartbeats and the
rows stay here either way.

Job kinds (payloads as the triggers write them):
- `evaluate` {environment_id, model_id}: the model on the environment's test quarter;
- `qualify` {environment_id, fraction, general_id}: fine-tune the general detector on quarters
  1..k (QD25/50/75), evaluate on the test quarter; with "order": "active", on the share of the
  building labelled first instead (QD15/25/50/75, app.worker.training_sets.share_captures), and on
  pseudo-labels of the other training captures when the recipe's `pseudo_share` is above 0
  (app.worker.compute.qualify_samples);
- `deploy`: the same at fraction 100 (QD100, all quarters: no honest test set);
- `assist` {environment_id, general_id, labelled}: an assist model, the newest one (else the
  general detector) fine-tuned on every capture labelled so far, for suggestions only, kept
  only where its suggestions would cost the technician no more actions than the general
  detector's, and not clearly more than its start's, on the newest labels, held out of its
  training (`assist_offered`);
  it steps aside for a row that falls due (YIELDS_TO) and resumes after it;
- `prelabel` {environment_id, model_id}: the model's detections on unlabelled captures, stored
  as suggestions for the UI.
"""
from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import signal
import socket
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np
import torch

from app.datasets import environment_lighting, environment_samples, lighting_tags
from app.errors import UsageError
from app.label_order import capture_order
from app.worker.compute import EvaluateWork, LocalCompute, QualifyWork, Step, StepReport
from app.worker.settings import WorkerSettings, general_checkpoint
from app.worker.training_sets import (FRACTION_QUARTERS, assist_check_split, assist_samples, picks_captures,
                                      training_fingerprint, training_label_hours, training_samples,
                                      unlabelled_samples)
from app.worker.triggers import Triggers
from app.ui.geometry import ImagePlane
from app.ui.session import shown_suggestions
from app.ui.suggestion_costs import suggestion_actions
from app.ui.suggestions import shown_from, suggestions_from
from labeling import Box
from models import Detector, ModelError, Sample
from models import checkpoint
from models.recipes import Recipe, qualified_recipe
from models.self_training import SELF_TRAINING_COUNTS
from models.train import Stop
from storage import Store, StoreError
from storage.quarters import TEST_QUARTER
from storage.queue import Job, JobQueue, LostJob
from storage.results import ASSIST_NAME, MODES, ModelRecord, Results
from vocabulary import PROTOCOL, QUARTERS, TEST_SPLIT

log = logging.getLogger("doorqual.worker")

WORK_DIR = Path("models") / "work"      # epoch checkpoints of running jobs, inside the data dir
PREDICT_BATCH = 8
# A running job of these kinds steps aside (saves where it is, goes back to the queue, resumes
# later) when a job of the listed kinds is due and no worker is free for it: a row of the table
# never waits for an assist model.
YIELDS_TO = {"assist": ("evaluate", "qualify", "deploy")}


class Compute(Protocol):
    """Where a job's compute runs: app.worker.compute.LocalCompute or app.worker.cluster.RayCompute."""

    def evaluate(self, work: EvaluateWork, report: StepReport, check: Callable[[], None]) -> dict[str, Any]: ...

    def qualify(self, work: QualifyWork, report: StepReport, check: Callable[[], None]) -> dict[str, Any]: ...

    def close(self) -> None: ...


class Interrupted(Stop):
    """The job must stop now: the worker is stopping, or the job was cancelled or taken away.
    A models.train.Stop, so training saves where it is before it ends."""


def default_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"


def default_threads() -> int:
    """All cores but one, which stays with the UI and the server (on a busy 2-core machine one
    thread also trains faster than two fighting the UI for the cores: docs/worker.md)."""
    return max(1, (os.cpu_count() or 2) - 1)


def run_worker(data_dir: str | Path, *, threads: int | None = None, stop_event: threading.Event | None = None,
               name: str | None = None, exit_when_idle: bool = False, max_jobs: int | None = None,
               ray_address: str | None = None, device: str = "auto") -> int:
    """Run jobs from the data directory's queue until SIGTERM / `stop_event` (or, with
    `exit_when_idle`, until no job is queued or running; with `max_jobs`, after that many).
    `threads` caps torch's threads so a UI on the same machine stays responsive (default: all
    cores but one). With `ray_address` ("auto", HOST:PORT), evaluate and qualify jobs run as
    Ray tasks of `threads` CPUs each (default 1) on that cluster. `device` is where the compute
    runs (models.device; with Ray: "auto" or "cuda" asks each task for a GPU when the cluster
    has one). Returns the number of jobs this worker finished, failed or handed back."""
    if threads is not None and threads < 1:
        raise UsageError(f"--threads must be at least 1, got {threads}")
    compute: Compute
    if ray_address is None:
        from models.device import resolve_device

        resolve_device(device)   # a device that is not here fails now, not in the first job
        compute = LocalCompute(threads or default_threads(), device)
    else:
        from app.worker.cluster import RayCompute

        compute = RayCompute.connect(ray_address, cpus=threads or 1, device=device)
    threads = threads or default_threads()  # with Ray, for the jobs that stay here (pre-labels)
    stop = stop_event or threading.Event()
    try:
        store = Store.open(data_dir)
    except BaseException:
        compute.close()
        raise
    restore, previous_threads = _stop_on_sigterm(stop), torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return Worker(store, name or default_name(), threads, compute).loop(stop, exit_when_idle, max_jobs)
    finally:
        torch.set_num_threads(previous_threads)
        restore()
        store.close()
        compute.close()


def _stop_on_sigterm(stop: threading.Event) -> Callable[[], None]:
    """SIGTERM and Ctrl-C set `stop` (the job saves and goes back to the queue); returns the undo."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous = {sig: signal.signal(sig, lambda signum, frame: stop.set()) for sig in (signal.SIGTERM, signal.SIGINT)}

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return restore


class Worker:
    def __init__(self, store: Store, name: str, threads: int | None = None, compute: Compute | None = None):
        self.store, self.name, self.threads = store, name, threads
        self.compute = compute or LocalCompute(threads)
        self._triggers: Triggers | None = None

    def loop(self, stop: threading.Event, exit_when_idle: bool = False, max_jobs: int | None = None) -> int:
        handled = 0
        log.info("worker %s on %s", self.name, self.store.data_dir)
        while not stop.is_set():
            settings = WorkerSettings.load(self.store)  # read each poll: settings may change
            queue = JobQueue(self.store, stale_after_s=settings.stale_after_s)
            try:
                self.housekeeping(queue, settings)
            except Exception:  # one environment's trouble must not stop the others' jobs
                log.exception("worker %s: looking for work failed; trying again", self.name)
            job = queue.claim(self.name)
            if job is None:
                if exit_when_idle and not queue.jobs(states=["queued", "running"]):
                    break
                stop.wait(settings.poll_s)
                continue
            self.run(job, queue, settings, stop)
            handled += 1
            if max_jobs is not None and handled >= max_jobs:
                break
        return handled

    def housekeeping(self, queue: JobQueue, settings: WorkerSettings) -> None:
        """Re-queue dead workers' jobs, queue what the labels call for, drop old checkpoints."""
        for job in queue.requeue_stale():
            log.warning("job %s (%s) %s: %s", job.id, job.kind, job.state, job.error)
        self.triggers(queue, settings).sync()
        self._clean_work_dirs(queue)

    def triggers(self, queue: JobQueue, settings: WorkerSettings) -> Triggers:
        if self._triggers is None or self._triggers.settings != settings:
            self._triggers = Triggers(self.store, queue, settings)
        self._triggers.queue = queue
        return self._triggers

    def run(self, job: Job, queue: JobQueue, settings: WorkerSettings, stop: threading.Event) -> None:
        """Run one claimed job to done / failed / handed back."""
        log.info("job %s: %s %s (attempt %s)", job.id, job.kind, job.payload, job.attempts)
        context = JobContext(self.store, queue, job, self.name, settings, self.threads, stop, self.compute,
                             look_around=lambda: self.triggers(queue, settings).sync())
        handler = HANDLERS.get(job.kind)
        try:
            with Heartbeat(queue, job.id, self.name, settings.heartbeat_s, context.lost):
                if handler is None:
                    raise UsageError(f"unknown job kind {job.kind!r}; kinds are {', '.join(sorted(HANDLERS))}")
                handler(context)
        except (Interrupted, Stop, LostJob):
            if context.lost.is_set():
                log.info("job %s was cancelled or taken over; dropped it", job.id)
            elif queue.release(job.id, self.name):
                reason = f"job {context.yielded_to} is due" if context.yielded_to else "the worker is stopping"
                log.info("job %s handed back to the queue: %s (it resumes from its checkpoint)", job.id, reason)
        except (UsageError, ModelError, StoreError) as error:  # another try would fail the same way
            self._fail(queue, job, _one_line(error), retry=False)
        except Exception as error:  # a bug or a passing problem (disk, memory): try again
            log.exception("job %s failed", job.id)
            self._fail(queue, job, f"{type(error).__name__}: {_one_line(error)}", retry=True)

    def _fail(self, queue: JobQueue, job: Job, error: str, *, retry: bool) -> None:
        try:
            after = queue.fail(job.id, self.name, error, retry=retry)
            log.warning("job %s %s: %s", job.id, "failed" if after.state == "failed" else "will be retried", error)
        except LostJob:
            pass

    def _clean_work_dirs(self, queue: JobQueue) -> None:
        """Remove epoch checkpoints of jobs that will not resume (done, failed, cancelled)."""
        root = self.store.data_dir / WORK_DIR
        if not root.is_dir():
            return
        for path in root.iterdir():
            job_id = path.name.split("-")[1] if path.name.startswith("job-") else ""
            if job_id.isdigit():
                job = queue.find(int(job_id))
                if job is None or job.state not in ("queued", "running"):
                    shutil.rmtree(path, ignore_errors=True)


@dataclass
class JobContext:
    """What a handler needs: the job, where to report, when to stop."""

    store: Store
    queue: JobQueue
    job: Job
    worker: str
    settings: WorkerSettings
    threads: int | None
    stop: threading.Event
    compute: Compute = field(default_factory=LocalCompute)
    lost: threading.Event = field(default_factory=threading.Event)
    look_around: Callable[[], Any] | None = None  # the worker's triggers: what the labels call for now
    yielded_to: int | None = None  # the id of the due job this one stepped aside for
    _last_report: float = 0.0

    @property
    def results(self) -> Results:
        return Results(self.store)

    def check(self) -> None:
        """Raise Interrupted when the job must stop."""
        if self.stop.is_set() or self.lost.is_set():
            raise Interrupted()

    def report(self, fraction: float, *, epoch: int | None = None, epochs: int | None = None,
               loss: float | None = None, eta_s: float | None = None, force: bool = False) -> None:
        """Write progress at most every heartbeat_s (or when forced); stop if the job is gone."""
        self.check()
        now = time.monotonic()
        if not force and now - self._last_report < self.settings.heartbeat_s:
            return
        self._last_report = now
        if not self.queue.progress(self.job.id, self.worker, fraction=fraction, epoch=epoch, epochs=epochs,
                                   loss=loss, eta_s=eta_s):
            self.lost.set()
            raise Interrupted()
        if self.job.kind in YIELDS_TO:
            # The labels may have moved on while it runs: the triggers queue the rows now due,
            # and cancel this job when a newer one supersedes it (noticed at the next report).
            if self.look_around is not None:
                try:
                    self.look_around()
                except Exception:  # the job goes on; the worker looks again at its next poll
                    log.exception("job %s: looking at the labels failed", self.job.id)
            # Due for two polls and still queued: every worker is busy, this one steps aside.
            due = self.queue.waiting(YIELDS_TO[self.job.kind], for_s=2 * self.settings.poll_s)
            if due is not None:
                self.yielded_to = due.id
                raise Interrupted()

    def report_step(self, step: Step) -> None:
        """`report` of a compute's Step."""
        self.report(step.fraction, epoch=step.epoch, epochs=step.epochs, loss=step.loss, eta_s=step.eta_s,
                    force=step.force)


class Heartbeat:
    """A thread that beats the job's heartbeat every `every_s`; sets `lost` when the job is no
    longer this worker's (cancelled, or re-queued after the worker looked dead)."""

    def __init__(self, queue: JobQueue, job_id: int, worker: str, every_s: float, lost: threading.Event):
        self.queue, self.job_id, self.worker, self.every_s, self.lost = queue, job_id, worker, every_s, lost
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._beat, name=f"heartbeat-{job_id}", daemon=True)

    def _beat(self) -> None:
        while not self._done.wait(self.every_s):
            try:
                if not self.queue.heartbeat(self.job_id, self.worker):
                    self.lost.set()
                    return
            except Exception:  # a locked database for a moment: beat again next time
                log.exception("heartbeat of job %s", self.job_id)

    def __enter__(self) -> "Heartbeat":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join()


# --- data from the store ------------------------------------------------------------------------

def test_set(store: Store, env_id: int) -> tuple[list[Sample], str, list[str] | None]:
    """The test quarter's samples, the fingerprint of their labels (read together) and each
    sample's lighting when the quarter has day and night captures (else None)."""
    with store.transaction():
        found = environment_samples(store, env_id, (TEST_QUARTER,))
        fingerprint = store.label_fingerprint(env_id, (TEST_QUARTER,))
        tags = lighting_tags(found, environment_lighting(store, env_id))
    if not found:
        raise UsageError(f"the test quarter (4) of environment {env_id} has no labelled image; "
                         "label some of its captures instead of skipping them all")
    return found, fingerprint, tags


def model_file(results: Results, model: ModelRecord) -> Path:
    """The model's checkpoint file (UsageError when it is missing)."""
    path = results.resolve(model.path)
    if not path.is_file():
        raise UsageError(f"the checkpoint of model {model.id} ({model.row_name}) is missing: {path}")
    return path


def load_detector(results: Results, model: ModelRecord) -> Detector:
    return Detector.load(model_file(results, model))


def resume_point(workdir: Path) -> tuple[int, int] | None:
    """(epochs done, steps done in the next) of the work directory's latest checkpoint (a
    self-training job's stages each keep theirs in a folder of it), or None."""
    saved = list(workdir.glob("**/last.pt"))
    if not saved:
        return None
    run = checkpoint.load_file(max(saved, key=lambda p: p.stat().st_mtime_ns)).get("train", {})
    return int(run.get("epoch", 0)), int(run.get("step_in_epoch", 0))


def pinned_captures(workdir: Path, due: int, training: list[Sample], trained_on: str) -> tuple[list[Sample], str]:
    """The captures an assist job for `due` labels trains on, and their fingerprint: when it
    resumes, those it started with (their labels as they are now; the ones labelled since wait
    for the next assist model), so stepping aside for a row loses no training; else, or when one
    of them is no longer labelled or the job now stands for a later count, those labelled now
    (pinned in `workdir`, which starts afresh)."""
    pin = workdir / "captures.json"
    if pin.exists():
        saved = json.loads(pin.read_text())
        kept = [s for s in training if s.image_id in set(saved["captures"])]
        if saved["due"] == due and len(kept) == len(saved["captures"]):
            return kept, saved["fingerprint"]
        shutil.rmtree(workdir, ignore_errors=True)
    workdir.mkdir(parents=True, exist_ok=True)
    pin.write_text(json.dumps({"due": due, "captures": [s.image_id for s in training], "fingerprint": trained_on}))
    return training, trained_on


def recipe_for(detector: Detector, settings: WorkerSettings) -> Recipe:
    """The config's qualified recipe with the settings' overrides (unknown fields are refused)."""
    return Recipe.from_dict({**qualified_recipe(detector.config).to_dict(), **settings.qualified_recipe})


# The backbone's layers past this stride train in an assist model, whatever the qualified recipe
# freezes (`mnv2-oid-qd-frozen` freezes them all).
ASSIST_FROZEN_STRIDE = 8


def assist_recipe(detector: Detector, settings: WorkerSettings) -> Recipe:
    """An assist model's recipe: the qualified one for the settings' `assist_epochs`, without
    pseudo-labels (a teacher and a student would double the minutes it must be quick in), and
    the backbone past stride 8 learning at the rate of the rest: a general detector that is weak
    in a building is weak first in its features, and an assist model has a few minutes to mend
    them."""
    recipe = recipe_for(detector, settings)
    return recipe.with_(epochs=settings.assist_epochs, pseudo_share=0.0, lr_backbone=recipe.lr,
                        frozen_stride=min(recipe.frozen_stride, ASSIST_FROZEN_STRIDE))


@dataclass(frozen=True)
class CheckCapture:
    """A held-out capture an assist model is checked on, read once for every model it checks."""

    rgb: np.ndarray
    doors: list[Box]
    plane: ImagePlane

    @classmethod
    def of(cls, sample: Sample) -> "CheckCapture":
        rgb = sample.rgb()
        doors = [Box(*box, int(status)) for box, status in zip(sample.boxes, sample.labels)]
        return cls(rgb, doors, ImagePlane.for_image(rgb.shape[1], rgb.shape[0]))


def check_actions(detector: Detector, label: str, check: list[CheckCapture]) -> int:
    """The technician's actions (app.ui.suggestion_costs) over the check captures had they been
    labelled with `detector`'s suggestions, shown as the labelling tab shows a model named
    `label`: from its cut (`shown_from`), near-duplicates left out."""
    cut, total = shown_from(label), 0
    for i in range(0, len(check), PREDICT_BATCH):
        chunk = check[i:i + PREDICT_BATCH]
        for capture, found in zip(chunk, detector.predict_batch([c.rgb for c in chunk], cut)):
            height, width = capture.rgb.shape[:2]
            shown = shown_suggestions(suggestions_from(found, width, height, label, cut), [])
            total += suggestion_actions([s.box for s in shown], capture.doors, capture.plane)[0]
    return total


# A new assist model has trained on more of this building's labels than the assist model it
# started from, and a few actions over a few dozen check captures are noise (with a weak
# general detector, four assist models in ten lost to their start by 1 to 8 actions), so only
# a clear loss turns it down: more than a tenth more actions. The general detector, trained
# elsewhere, it must match outright, so a chain of assist models cannot drift below it.
ASSIST_START_SLACK = 0.1


def assist_offered(actions: int | None, start: int | None = None, general: int | None = None) -> bool:
    """Whether an assist model whose suggestions cost `actions` on the check captures (labels
    none of them trained on) becomes the suggestions' source: at most ASSIST_START_SLACK more
    than the assist model it started from (`start`, None when it started from the general
    detector) and no more than the general detector (`general`). With no check captures there
    is nothing to judge by: it does."""
    if actions is None:
        return True
    return ((start is None or actions <= start * (1 + ASSIST_START_SLACK))
            and (general is None or actions <= general))


# --- job kinds ----------------------------------------------------------------------------------

def evaluate_job(ctx: JobContext) -> None:
    payload, results = ctx.job.payload, ctx.results
    env = ctx.store.environment(int(payload["environment_id"]))
    if payload.get("model_id") is None:
        general_checkpoint(ctx.store, ctx.settings)  # raises the reason when none is configured
        raise UsageError("this baseline job was queued while no general detector was configured; "
                         "it is queued again by itself now that there is one")
    model = results.model(int(payload["model_id"]))
    test, fingerprint, tags = test_set(ctx.store, env.id)
    evaluation = ctx.compute.evaluate(EvaluateWork(model_file(results, model), test, tags), ctx.report_step,
                                      ctx.check)
    with ctx.store.transaction():
        ids = _record_evaluation(results, model, env.id, evaluation, fingerprint, ctx.job.id)
        ctx.queue.finish(ctx.job.id, ctx.worker, {"model_id": model.id, "evaluations": ids,
                                                   "fingerprint": fingerprint})
    log.info("job %s: %s on %s: AP %s", ctx.job.id, model.row_name, env.name, evaluation["paper"]["ap"])


def qualify_job(ctx: JobContext) -> None:
    payload, results, store = ctx.job.payload, ctx.results, ctx.store
    env = store.environment(int(payload["environment_id"]))
    fraction = int(payload["fraction"])
    order = payload.get("order", PROTOCOL)
    if fraction not in FRACTION_QUARTERS and not picks_captures(order, fraction):
        raise UsageError(f"training fraction must be one of {sorted(FRACTION_QUARTERS)}, got {fraction}")
    general = results.model(int(payload["general_id"]))
    with store.transaction():  # the training labels and their fingerprint, read together
        training = training_samples(store, env.id, fraction, order)
        unlabelled = unlabelled_samples(store, env.id, fraction, order)
        trained_on = training_fingerprint(store, env.id, general, fraction, order)
    if trained_on is None:
        raise UsageError(f"the {fraction} % share of environment {env.name} is no longer complete (new captures "
                         "arrived); it is queued again once enough of them are labelled")
    test, tested_on, tags = test_set(store, env.id)
    parent = load_detector(results, general)
    recipe = recipe_for(parent, ctx.settings)
    others = unlabelled if recipe.pseudo_share > 0 else []  # what a self-training row pseudo-labels
    # One work directory per job, labels and recipe (and the captures it pseudo-labels): a retry
    # resumes; a change starts afresh.
    run = json.dumps([trained_on, recipe.to_dict(), ctx.settings.seed]
                     + ([[s.image_id for s in others]] if others else []), sort_keys=True)
    tag = hashlib.sha256(run.encode()).hexdigest()[:10]
    workdir = store.data_dir / WORK_DIR / f"job-{ctx.job.id}-{tag}"
    resumed = resume_point(workdir)
    if resumed:
        log.info("job %s: resuming %s at epoch %s, step %s", ctx.job.id, workdir.name, *resumed)
    name = f"QD{fraction}"
    path = store.data_dir / "models" / f"env-{env.id}" / f"{name.lower()}-job{ctx.job.id}.pt"
    work = QualifyWork(parent, model_file(results, general), training, test, recipe, ctx.settings.seed, workdir,
                       path, {"row": name, "environment": env.name, "train_images": len(training),
                              "fingerprint": trained_on}, tags, others)
    evaluation = ctx.compute.qualify(work, ctx.report_step, ctx.check)
    self_training = {}
    if others:  # a self-trained row: what its teacher pseudo-labelled, as the saved model records it
        trained = checkpoint.load_file(path)["meta"]
        self_training = {key: trained[key] for key in SELF_TRAINING_COUNTS}
    hours = training_label_hours(store, env.id, fraction, order)
    with store.transaction():
        model = results.add_model("qualified", path, environment_id=env.id, fraction=fraction,
                                  parent_id=general.id, name=name, recipe=recipe.to_dict(),
                                  fingerprint=trained_on, label_hours=hours, job_id=ctx.job.id,
                                  train_images=len(training),
                                  label_order=order if picks_captures(order, fraction) else PROTOCOL)
        ids = _record_evaluation(results, model, env.id, evaluation, tested_on, ctx.job.id)
        ctx.queue.finish(ctx.job.id, ctx.worker, {"model_id": model.id, "evaluations": ids,
                                                   "fingerprint": trained_on, "train_images": len(training),
                                                   "resumed_from": resumed, **self_training})
    shutil.rmtree(workdir, ignore_errors=True)
    log.info("job %s: %s on %s (%s images): AP %s", ctx.job.id, name, env.name, len(training),
             evaluation["paper"]["ap"])


def assist_job(ctx: JobContext) -> None:
    """An assist model: the newest one (else the general detector) fine-tuned for the settings'
    `assist_epochs` on every capture labelled when it started but the newest fifth, for
    suggestions only: no evaluation, no row. On that fifth its suggestions are charged the
    technician's actions against those of the general detector and of the assist model it
    started from, and it is recorded only when it costs no more than the first and not clearly
    more than the second (`assist_offered`). It steps aside for a due row
    (YIELDS_TO) and resumes where it was."""
    payload, results, store = ctx.job.payload, ctx.results, ctx.store
    env = store.environment(int(payload["environment_id"]))
    general = results.model(int(payload["general_id"]))
    with store.transaction():  # the labels and their fingerprint, read together
        training = assist_samples(store, env.id)
        trained_on = store.label_fingerprint(env.id, QUARTERS)
    if not training:
        raise UsageError(f"environment {env.name} has no labelled capture to train an assist model on")
    previous = results.assist_model(env.id, parent_id=general.id)
    start = previous if previous is not None and previous.train_images < len(training) else general
    parent = load_detector(results, start)
    recipe = assist_recipe(parent, ctx.settings)
    run = json.dumps([start.id, recipe.to_dict(), ctx.settings.seed], sort_keys=True)
    workdir = store.data_dir / WORK_DIR / f"job-{ctx.job.id}-{hashlib.sha256(run.encode()).hexdigest()[:10]}"
    training, trained_on = pinned_captures(workdir, int(payload.get("labelled", 0)), training, trained_on)
    fitted, held_out = assist_check_split(store, env.id, training)
    check = [CheckCapture.of(sample) for sample in held_out]
    # What it must match on the check captures, counted first (seconds): the general detector,
    # and the assist model it starts from, if it does.
    rivals = {}
    if check:
        rivals = {"general": general} if start.id == general.id else {"start": start, "general": general}
    rival_actions = {name: check_actions(parent if model.id == start.id else load_detector(results, model),
                                         model.label, check) for name, model in rivals.items()}
    resumed = resume_point(workdir)
    path = store.data_dir / "models" / f"env-{env.id}" / f"assist-job{ctx.job.id}.pt"
    work = QualifyWork(parent, model_file(results, start), fitted, [], recipe, ctx.settings.seed, workdir, path,
                       {"row": ASSIST_NAME, "environment": env.name, "train_images": len(fitted),
                        "fingerprint": trained_on})
    ctx.compute.qualify(work, ctx.report_step, ctx.check)
    actions = check_actions(Detector.load(path), ASSIST_NAME, check) if check else None
    offered = assist_offered(actions, rival_actions.get("start"), rival_actions.get("general"))
    outcome = {"train_images": len(fitted), "started_from": start.id, "fingerprint": trained_on,
               "resumed_from": resumed, "offered": offered,
               "check": {"captures": len(check), "doors": sum(len(c.doors) for c in check), "actions": actions,
                         **{f"{name}_actions": value for name, value in rival_actions.items()}}}
    with store.transaction():
        if offered:
            model = results.add_model("assist", path, environment_id=env.id, parent_id=general.id,
                                      name=ASSIST_NAME, recipe=recipe.to_dict(), fingerprint=trained_on,
                                      job_id=ctx.job.id, train_images=len(fitted))
            outcome["model_id"] = model.id
        ctx.queue.finish(ctx.job.id, ctx.worker, outcome)
    if not offered:  # the suggestions stay with the model it started from
        path.unlink(missing_ok=True)
    shutil.rmtree(workdir, ignore_errors=True)
    log.info("job %s: assist model of %s on %s labelled captures, checked on %s: %s (%s)", ctx.job.id, env.name,
             len(fitted), len(check), outcome["check"], "offered" if offered else "not offered")


def prelabel_job(ctx: JobContext) -> None:
    payload, results, store = ctx.job.payload, ctx.results, ctx.store
    env = store.environment(int(payload["environment_id"]))
    model = results.model(int(payload["model_id"]))
    detector = load_detector(results, model).to(ctx.compute.device)
    # In the order the technician is offered them: the next captures to label get the newest
    # model's suggestions first, not after the rest of the building.
    place = {capture_id: i for i, capture_id in enumerate(capture_order(store, env.id, env.label_order))}
    pending = sorted(store.captures_to_prelabel(env.id, model.label), key=lambda c: place.get(c.id, len(place)))
    for start in range(0, len(pending), PREDICT_BATCH):
        ctx.report(start / max(1, len(pending)))
        chunk = pending[start:start + PREDICT_BATCH]
        found = detector.predict_batch([store.image(c.id) for c in chunk], ctx.settings.prelabel_min_score)
        for capture, detections in zip(chunk, found):
            proposals = suggestions_from(detections, capture.width, capture.height, model.label,
                                         ctx.settings.prelabel_min_score)
            with store.transaction():
                if store.capture(capture.id).state != "unlabelled":
                    continue  # labelled meanwhile: a suggestion would only be noise
                store.save_suggestions(capture.id, proposals, model=model.label)
                store.mark_prelabelled(capture.id, model.label)
    ctx.queue.finish(ctx.job.id, ctx.worker, {"model_id": model.id, "captures": len(pending)})
    log.info("job %s: %s pre-labelled %s captures of %s", ctx.job.id, model.label, len(pending), env.name)


HANDLERS: dict[str, Callable[[JobContext], None]] = {
    "evaluate": evaluate_job,
    "qualify": qualify_job,
    "deploy": qualify_job,  # QD100: the same steps on all four quarters
    "prelabel": prelabel_job,
    "assist": assist_job,
}


# --- helpers ------------------------------------------------------------------------------------

def _record_evaluation(results: Results, model: ModelRecord, env_id: int, evaluation: dict[str, Any],
                       fingerprint: str, job_id: int) -> list[int]:
    """One evaluations row per mode (the sweep with the paper row)."""
    return [results.add_evaluation(model.id, env_id, TEST_SPLIT, evaluation[mode],
                                   sweep=evaluation["sweep"] if mode == "paper" else None,
                                   fingerprint=fingerprint, job_id=job_id).id
            for mode in MODES]


def _one_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__
