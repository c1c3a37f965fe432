"""`RayCompute`: a job's compute as a Ray task, for `doorqual worker --ray auto|ADDRESS`.

    compute = RayCompute.connect("auto", cpus=1)   # the cluster `ray start --head` made here
    evaluation = compute.qualify(work, report, check)

The worker keeps the queue: it claims the job, beats its heartbeat, reads the labels and writes
the rows, all on the server. Only the compute goes to the cluster, as data: the image files'
bytes with their boxes and labels, the starting checkpoint's bytes, the recipe as a dict, the
seed and (on a retry) the job's last epoch checkpoint. The task rebuilds the files in a scratch
folder of its node and streams back `Step`s, each epoch's `last.pt` and at the end the
qualified checkpoint's bytes and the evaluation. The worker writes every epoch checkpoint into
the job's work directory, where a local worker keeps its own, so a retry (on any node, or by a
local worker) resumes from the last epoch that reached the server.

Ray's own task retries are off: a retry by Ray would start again from the checkpoint sent with
the first try. A task that dies (its process killed, its node gone) fails the job's attempt and
the queue retries it, from the newest epoch checkpoint, up to its max_attempts like any other
failure. Cancel and SIGTERM cancel the task (Ray raises KeyboardInterrupt in it, training stops
at its next step); the steps of the epoch under way are lost.

Every node runs the same doorqual install as the server: Ray sends the task by reference to
this module.
"""
from __future__ import annotations

import logging
import queue
import tempfile
import threading
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import ray

from app.errors import UsageError
from app.worker.compute import EvaluateWork, QualifyWork, Step, StepReport, evaluate_samples, qualify_samples
from storage.filesystems import write_atomically

log = logging.getLogger("doorqual.cluster")

STREAM_WAIT_S = 0.5      # the worker looks for a cancel this often while a task is silent
STOP_GRACE_S = 30.0      # a cancelled task's training gets this long to reach its next step


class ComputeLost(RuntimeError):
    """The Ray task died before it finished (its process or node is gone, or the cluster): the
    attempt failed, another one can succeed."""


@dataclass(frozen=True)
class ShippedSample:
    """A labelled image as it travels to a node: the file's bytes, not its path."""

    data: bytes
    suffix: str           # ".jpg", ".png": the stored file's extension
    boxes: np.ndarray
    labels: np.ndarray
    image_id: int | str


@dataclass(frozen=True)
class EpochCheckpoint:
    """A checkpoint of the work directory (`path` inside it, e.g. last.pt) after an epoch,
    streamed back from the task."""

    epoch: int
    data: bytes
    path: str = "last.pt"


@dataclass(frozen=True)
class Finished:
    """A task's last message: the evaluation and, for a qualify task, the model's checkpoint."""

    evaluation: dict[str, Any]
    weights: bytes | None = None


def task_options(cpus: int, gpu: bool = False) -> dict[str, Any]:
    """The Ray resources a job's task asks for: `cpus` CPUs, and one GPU when the compute runs
    on CUDA (Ray then places the task on a node with a free GPU and shows it that one only)."""
    return {"num_cpus": cpus, "num_gpus": 1 if gpu else 0, "max_retries": 0, "retry_exceptions": False}


# --- the worker's side --------------------------------------------------------------------------

class RayCompute:
    """Runs a job's compute as a Ray task on the cluster this process is connected to."""

    def __init__(self, cpus: int = 1, *, owns_connection: bool = False, gpu: bool = False):
        self.cpus = cpus
        self.owns_connection = owns_connection
        self.gpu = gpu                               # each task asks for a GPU and trains on it
        self.device = "cuda" if gpu else "cpu"       # what the tasks run on, and pre-labels here

    @classmethod
    def connect(cls, address: str, *, cpus: int = 1, device: str = "auto") -> "RayCompute":
        """Join the Ray cluster at `address` ("auto": the one started on this machine by `ray
        start --head`; else HOST:PORT or ray://HOST:PORT). A process already connected (a test's
        `ray.init`) keeps its connection. `device`: "cuda" (or "cuda:N") asks each task for a
        GPU, "auto" does when the cluster has any, "cpu" never. Returns the engine; UsageError
        when no cluster answers."""
        if cpus < 1:
            raise UsageError(f"a Ray task needs at least 1 CPU, got {cpus}")
        if device not in ("auto", "cpu") and not device.startswith("cuda"):
            raise UsageError(f"--device {device}: on a Ray cluster use auto, cpu or cuda")
        if ray.is_initialized():
            return cls(cpus, gpu=_wants_gpu(device))
        try:
            ray.init(address=address, namespace="doorqual", log_to_driver=True)
        except (ConnectionError, RuntimeError, ValueError) as error:
            raise UsageError(f"no Ray cluster at {address!r} ({_first_line(error)}); start one with "
                             "`ray start --head` on this machine and `ray start --address HOST:6379` on "
                             "each GPU node (docs/worker.md)") from None
        resources = ray.cluster_resources()
        log.info("connected to Ray at %s: %s CPUs, %s GPUs", address, resources.get("CPU", 0), resources.get("GPU", 0))
        return cls(cpus, owns_connection=True, gpu=_wants_gpu(device))

    def evaluate(self, work: EvaluateWork, report: StepReport, check: Callable[[], None]) -> dict[str, Any]:
        """The evaluation of the model file on the test samples, computed on the cluster."""
        stream = evaluate_task.options(**task_options(self.cpus, self.gpu)).remote(
            work.model_file.read_bytes(), ship(work.test), self.cpus, work.test_tags, self.device)
        with closing(_events(stream, check)) as events:
            for event in events:
                if isinstance(event, Step):
                    report(event)
                elif isinstance(event, Finished):
                    return event.evaluation
        raise ComputeLost("the Ray task ended without its evaluation")

    def qualify(self, work: QualifyWork, report: StepReport, check: Callable[[], None]) -> dict[str, Any]:
        """Fine-tunes on the cluster, resuming from the job's last epoch checkpoint; writes each
        epoch checkpoint into the job's work directory and the model to `work.out`. Returns
        its evaluation."""
        resume = {str(p.relative_to(work.workdir)): p.read_bytes() for p in work.workdir.glob("**/last.pt")}
        stream = qualify_task.options(**task_options(self.cpus, self.gpu)).remote(
            work.parent_file.read_bytes(), ship(work.training), ship(work.test), work.recipe.to_dict(),
            work.seed, self.cpus, resume or None, work.meta, work.test_tags, self.device, ship(work.unlabelled))
        with closing(_events(stream, check)) as events:
            for event in events:
                if isinstance(event, Step):
                    report(event)
                elif isinstance(event, EpochCheckpoint):
                    write_atomically(work.workdir / event.path, event.data)
                elif isinstance(event, Finished):
                    write_atomically(work.out, event.weights)
                    return event.evaluation
        raise ComputeLost("the Ray task ended without its model")

    def close(self) -> None:
        """Leave the cluster when this engine joined it."""
        if self.owns_connection and ray.is_initialized():
            ray.shutdown()


def _wants_gpu(device: str) -> bool:
    if device.startswith("cuda"):
        return True
    return device == "auto" and ray.cluster_resources().get("GPU", 0) > 0


def ship(samples) -> list[ShippedSample]:
    """Samples whose images are files here, as data for a node."""
    return [ShippedSample(Path(s.image).read_bytes(), Path(s.image).suffix, s.boxes, s.labels, s.image_id)
            for s in samples]


def _events(stream, check: Callable[[], None]) -> Iterator[Any]:
    """The task's messages as they come, with `check()` at least every STREAM_WAIT_S. Closed
    before the task's Finished (check or a report raised, an error), it cancels the task."""
    finished = False
    try:
        while True:
            check()
            ready, _ = ray.wait([stream], timeout=STREAM_WAIT_S)
            if not ready:
                continue
            try:
                ref = next(stream)
            except StopIteration:
                finished = True
                return
            message = _get(ref)
            finished = isinstance(message, Finished)
            yield message
    finally:
        if not finished:
            _cancel(stream)


def _get(ref) -> Any:
    """The message behind `ref`; an error the task raised is raised as itself (a ModelError
    stays a ModelError), the death of the task as ComputeLost."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as error:
        cause = error.cause
        if isinstance(cause, ray.exceptions.TaskCancelledError) or not isinstance(cause, Exception):
            raise ComputeLost(f"the Ray task ended early ({_first_line(cause or error)})") from None
        # The cause itself, so that its message is the job's error (not Ray's header line);
        # the node's traceback goes to the log.
        log.error("the Ray task raised %s", error)
        raise cause from None
    except ray.exceptions.RayError as error:  # worker crashed, node died, object lost, ...
        raise ComputeLost(f"the Ray task died ({type(error).__name__}: {_first_line(error)})") from None


def _cancel(stream) -> None:
    try:
        ray.cancel(stream)
    except Exception:  # already ended, or the cluster is gone: nothing left to stop
        log.debug("cancelling a Ray task", exc_info=True)


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


# --- the node's side ----------------------------------------------------------------------------

@ray.remote
def evaluate_task(weights: bytes, test: list[ShippedSample], threads: int, tags: list[str] | None = None,
                  device: str = "cpu") -> Iterator[Any]:
    """Streams `Step`s, then `Finished(evaluation)`."""
    from models import Detector

    with tempfile.TemporaryDirectory(prefix="doorqual-evaluate-") as scratch:
        root = Path(scratch)
        detector = Detector.load(_write(root / "model.pt", weights)).to(device)
        samples = _unpack(test, root / "test")

        def compute(report: StepReport) -> Finished:
            return Finished(evaluate_samples(detector, samples, start=0.0, report=report, tags=tags))

        yield from _run_streaming(compute, threads, lambda step: None)


@ray.remote
def qualify_task(parent: bytes, training: list[ShippedSample], test: list[ShippedSample], recipe: dict[str, Any],
                 seed: int, threads: int, resume: dict[str, bytes] | None, meta: dict[str, Any],
                 tags: list[str] | None = None, device: str = "cpu",
                 unlabelled: list[ShippedSample] = ()) -> Iterator[Any]:
    """Streams `Step`s and an `EpochCheckpoint` after each epoch, then `Finished(evaluation,
    weights)`: the qualified detector's checkpoint file with `meta`. `resume`: the job's work
    directory's checkpoints so far, by their paths in it."""
    from models import Detector
    from models.recipes import Recipe

    with tempfile.TemporaryDirectory(prefix="doorqual-qualify-") as scratch:
        root = Path(scratch)
        general = Detector.load(_write(root / "parent.pt", parent))
        # Image files again, not decoded arrays: training fingerprints its set by the files'
        # bytes, so a checkpoint resumes here and on a local worker alike.
        train_samples, test_samples = _unpack(training, root / "train"), _unpack(test, root / "test")
        others = _unpack(list(unlabelled), root / "unlabelled")
        workdir = root / "work"
        for path, data in (resume or {}).items():
            _write(workdir / path, data)

        def compute(report: StepReport) -> Finished:
            detector, evaluation = qualify_samples(general, train_samples, test_samples, Recipe.from_dict(recipe),
                                                   workdir, seed=seed, threads=threads, report=report, tags=tags,
                                                   device=device, unlabelled=others)
            return Finished(evaluation, detector.save(root / "qualified.pt", meta).read_bytes())

        def checkpoint_of(step: Step) -> EpochCheckpoint | None:
            if not step.checkpointed:
                return None
            return EpochCheckpoint(step.epoch, (workdir / step.checkpoint).read_bytes(), step.checkpoint)

        yield from _run_streaming(compute, threads, checkpoint_of)


def _run_streaming(compute: Callable[[StepReport], Finished], threads: int,
                   extra: Callable[[Step], Any]) -> Iterator[Any]:
    """Run `compute` in a thread and yield its steps (each after `extra(step)` when that is not
    None), then its Finished. A generator cannot yield from inside the training's
    callback, hence the thread; when Ray cancels the task (KeyboardInterrupt here) the next
    step raises Stop in the thread, so training ends instead of running on unseen."""
    import torch

    from models.train import Stop

    torch.set_num_threads(threads)
    messages: queue.Queue = queue.Queue()
    stop = threading.Event()
    outcome: list[Any] = []

    def report(step: Step) -> None:
        if stop.is_set():
            raise Stop("the Ray task was cancelled")
        more = extra(step)
        if more is not None:  # first, so the worker has the checkpoint before it hears of the epoch's end
            messages.put(more)
        messages.put(step)

    def run() -> None:
        try:
            outcome.append(compute(report))
        except BaseException as error:  # handed to the task's thread, which raises it to Ray
            outcome.append(error)
        finally:
            messages.put(None)

    thread = threading.Thread(target=run, name="doorqual-compute", daemon=True)
    thread.start()
    try:
        while True:
            try:
                message = messages.get(timeout=STREAM_WAIT_S)
            except queue.Empty:
                continue
            if message is None:
                break
            yield message
    except BaseException:
        stop.set()
        thread.join(STOP_GRACE_S)
        raise
    thread.join()
    if isinstance(outcome[0], BaseException):
        raise outcome[0]
    yield outcome[0]


def _write(path: Path, data: bytes) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def _unpack(shipped: list[ShippedSample], folder: Path) -> list:
    """The shipped images as files in `folder`, as samples."""
    from models import Sample

    # Copies of the arrays: Ray hands them over read-only, straight from its object store.
    return [Sample(str(_write(folder / f"{i}{s.suffix}", s.data)), np.array(s.boxes), np.array(s.labels), s.image_id)
            for i, s in enumerate(shipped)]
