"""The compute of the worker's evaluate and qualify jobs: a detector and samples in, a trained
detector and an evaluation out. No store, no queue: the worker reads what a job needs, hands
it here (in its own process, `LocalCompute`) or to a Ray task (app/cluster.py), and writes the
rows itself.

    evaluation = evaluate_samples(detector, test, start=0.0, report=print)
    detector, evaluation = qualify_samples(general, training, test, recipe, workdir, seed=0,
                                           threads=1, report=print, unlabelled=others)

`report` receives a `Step` after each batch or training step; raising models.train.Stop from
it ends the compute (training saves its checkpoint first).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:
    from models import Detector, Sample
    from models.recipes import Recipe
    from models.train import Progress

TRAINING_SHARE = 0.9  # of a qualify job's progress bar; evaluation is the rest


@dataclass(frozen=True)
class Step:
    """How far a job's compute is: what JobContext.report writes to the job's row."""

    fraction: float                # 0..1 of the whole job
    epoch: int | None = None
    epochs: int | None = None
    loss: float | None = None
    eta_s: float | None = None
    force: bool = False            # write it now, not at the next heartbeat
    checkpointed: bool = False     # an epoch ended and its checkpoint is in the work directory
    checkpoint: str = "last.pt"    # that checkpoint's path inside the work directory


StepReport = Callable[[Step], None]


@dataclass(frozen=True)
class EvaluateWork:
    """An evaluate job's compute: a model file scored on the test quarter."""

    model_file: Path
    test: list[Sample]
    test_tags: list[str] | None = None   # each test sample's lighting, when day and night both are


@dataclass(frozen=True)
class QualifyWork:
    """A qualify (or deploy) job's compute: the general detector fine-tuned, then scored."""

    parent: Detector          # loaded by the worker (its config picked the recipe)
    parent_file: Path         # the same weights as a file: what a Ray task is sent
    training: list[Sample]
    test: list[Sample]
    recipe: Recipe
    seed: int
    workdir: Path             # this job's epoch checkpoints on the worker's machine
    out: Path                 # where the qualified model's checkpoint goes
    meta: dict[str, Any]      # written into that checkpoint
    test_tags: list[str] | None = None
    unlabelled: list[Sample] = field(default_factory=list)  # training captures outside the row, to pseudo-label


def evaluate_samples(detector: Detector, test: list[Sample], *, start: float, report: StepReport,
                     tags: list[str] | None = None) -> dict[str, Any]:
    """models.evaluation's score of `detector` on `test` (split by `tags`, one per sample, when
    given), reporting progress from `start` to 1 after each batch. Returns the evaluation (both
    modes, robot metrics, the sweep)."""
    from models import evaluation

    report(Step(start, force=True))

    def on_batch(done: int, total: int) -> None:
        report(Step(start + (1 - start) * done / total))

    predictions = evaluation.predict_samples(detector, test, callback=on_batch)
    return evaluation.score(predictions, evaluation.ground_truth(test), tags=tags)


def qualify_samples(parent: Detector, training: list[Sample], test: list[Sample], recipe: Recipe, workdir: Path, *,
                    seed: int, threads: int | None, report: StepReport, tags: list[str] | None = None,
                    device: str = "cpu", unlabelled: list[Sample] = ()) -> tuple[Detector, dict[str, Any] | None]:
    """Fine-tune a copy of `parent` on `training` on `device` (epoch checkpoints in `workdir`,
    resumed from there), then evaluate it on `test`. Returns (the qualified detector, its
    evaluation); with no `test` (an assist model: it trained on the test quarter too) nothing is
    evaluated and the evaluation is None.

    With `unlabelled` captures and a recipe whose `pseudo_share` is above 0, it is
    models.self_training.self_train (a teacher in workdir/teacher, students in workdir/student,
    student2, ...), whose last student is the qualified detector."""
    from models.protocol import fine_tune
    from models.self_training import self_train, self_trains

    def relay(folder: str, start: float, share: float) -> Callable[[Progress], None]:
        """Progress of one fine-tuning that is `share` of the training, after `start` of it."""
        checkpoint, after = (f"{folder}/last.pt" if folder else "last.pt"), 1 - start - share

        def on_progress(progress: Progress) -> None:
            if progress.last_step_of_epoch:
                return  # its epoch's end, checkpoint saved, is reported (and can stop the job) next
            # The ETA counts the fine-tuning still to come after this one, at this one's speed.
            stage_s = progress.eta_s / (1 - progress.fraction) if progress.fraction < 1 else 0.0
            report(Step(TRAINING_SHARE * (start + share * progress.fraction), progress.epoch, progress.epochs,
                        progress.loss, progress.eta_s + stage_s * after / share, force=progress.epoch_done,
                        checkpointed=progress.epoch_done, checkpoint=checkpoint))
        return on_progress

    if self_trains(recipe, unlabelled):
        detector = self_train(parent, training, unlabelled, recipe, workdir, stage_callback=relay, threads=threads,
                              seed=seed, device=device)
    else:
        detector = fine_tune(parent, training, recipe, workdir, callback=relay("", 0.0, 1.0), threads=threads,
                             seed=seed, device=device)
    if not test:
        report(Step(1.0, force=True))
        return detector, None
    return detector, evaluate_samples(detector, test, start=TRAINING_SHARE, report=report, tags=tags)


class LocalCompute:
    """Runs a job's compute in the worker's own process, on its torch threads and `device`
    (models.device: auto takes a CUDA GPU when there is one)."""

    def __init__(self, threads: int | None = None, device: str = "auto"):
        self.threads = threads
        self.device = device

    def evaluate(self, work: EvaluateWork, report: StepReport, check: Callable[[], None]) -> dict[str, Any]:
        """The evaluation of the model file on the test samples."""
        from models import Detector

        return evaluate_samples(Detector.load(work.model_file).to(self.device), work.test, start=0.0,
                                report=report, tags=work.test_tags)

    def qualify(self, work: QualifyWork, report: StepReport, check: Callable[[], None]) -> dict[str, Any]:
        """Fine-tunes in the job's work directory, saves the model to `work.out`; returns its
        evaluation."""
        detector, evaluation = qualify_samples(work.parent, work.training, work.test, work.recipe, work.workdir,
                                               seed=work.seed, threads=self.threads, report=report,
                                               tags=work.test_tags, device=self.device, unlabelled=work.unlabelled)
        detector.save(work.out, work.meta)
        return evaluation

    def close(self) -> None:
        """Nothing to let go of."""
