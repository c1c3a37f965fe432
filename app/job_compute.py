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
# What a self-trained model records (and its job's result): the captures given pseudo-labels,
# of the other training captures offered.
SELF_TRAINING_COUNTS = ("pseudo_images", "unlabelled_images")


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
                    device: str = "cpu", unlabelled: list[Sample] = ()) -> tuple[Detector, dict[str, Any]]:
    """Fine-tune a copy of `parent` on `training` on `device` (epoch checkpoints in `workdir`,
    resumed from there), then evaluate it on `test`. Returns (the qualified detector, its
    evaluation).

    With `unlabelled` captures and a recipe whose `pseudo_share` is above 0, it is self-training:
    a teacher fine-tuned from `parent` on `training` alone (in workdir/teacher), whose confident
    detections of `unlabelled` become pseudo-labels (models.pseudo_labels), then a student on
    `training` with them (in workdir/student), fine-tuned from `parent` or, with the recipe's
    `pseudo_student` "teacher", from the teacher; with `pseudo_rounds` above 1 that student is
    the next round's teacher (workdir/student2, ...). The last student is the qualified detector."""
    from models.protocol import fine_tune
    from models.pseudo_labels import check_student, pseudo_samples, student_start

    def relay(start: float, share: float, folder: str) -> Callable[[Progress], None]:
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

    def tune(start_from: Detector, pseudo_labelled: list[Sample], run_recipe: Recipe, folder: str, start: float,
             share: float) -> Detector:
        return fine_tune(start_from, training, run_recipe, workdir / folder, callback=relay(start, share, folder),
                         threads=threads, seed=seed, device=device, pseudo=pseudo_labelled)

    if recipe.pseudo_share > 0 and unlabelled:
        # A student's epochs take 1 / (1 - pseudo_share) times the teacher's steps.
        work = [1.0] + [1 / (1 - recipe.pseudo_share)] * recipe.pseudo_rounds
        starts = [sum(work[:k]) / sum(work) for k in range(len(work))]
        check_student(recipe.pseudo_student)  # before the teacher's minutes, not after
        detector = tune(parent, [], recipe.with_(pseudo_share=0.0), "teacher", 0.0, work[0] / sum(work))
        for k in range(1, len(work)):
            pseudo = pseudo_samples(detector, unlabelled, min_score=recipe.pseudo_min_score,
                                    rule=recipe.pseudo_rule)
            detector = tune(student_start(recipe.pseudo_student, parent, detector), pseudo, recipe,
                            student_folder(k), starts[k], work[k] / sum(work))
        detector.meta.update(dict(zip(SELF_TRAINING_COUNTS, (len(pseudo), len(unlabelled)))))
    else:
        detector = tune(parent, [], recipe, "", 0.0, 1.0)
    return detector, evaluate_samples(detector, test, start=TRAINING_SHARE, report=report, tags=tags)


def student_folder(round_: int) -> str:
    """Where round `round_` (1, 2, ...) of self-training keeps its checkpoints in a job's work directory."""
    return "student" if round_ == 1 else f"student{round_}"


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
