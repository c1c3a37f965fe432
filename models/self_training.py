"""Self-training: a qualified detector that also learns from the captures nobody labelled.

    detector = self_train(general, labelled, unlabelled, recipe, workdir)

A teacher is fine-tuned from `general` on the labelled captures alone (workdir/teacher); its
confident detections of the unlabelled ones become pseudo-labels (models.pseudo_labels); a
student is fine-tuned on the labelled captures with them (workdir/student), starting from
`general` or from its teacher by the recipe's `pseudo_student`. With `pseudo_rounds` above 1
each student teaches the next (workdir/student2, ...). The last student is the result; its meta
records how many captures were pseudo-labelled of those offered (SELF_TRAINING_COUNTS).

The worker's qualify jobs and the experiments that measured the recipe both call this, so a
published figure of self-training comes from the shipped path.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

from models.data import Sample
from models.detector import Detector
from models.protocol import fine_tune
from models.pseudo_labels import check_student, pseudo_samples, student_start
from models.recipes import Recipe
from models.train import Progress

# What a self-trained model records in its meta: the captures given pseudo-labels, of the
# unlabelled captures offered.
SELF_TRAINING_COUNTS = ("pseudo_images", "unlabelled_images")

# stage_callback(folder, start, share) -> the training callback of the fine-tuning kept in
# workdir/folder, which is `share` of the whole run's work after `start` of it (both 0..1).
StageCallback = Callable[[str, float, float], "Callable[[Progress], None] | None"]


def stage_folder(stage: int) -> str:
    """Where stage `stage` keeps its checkpoints in the work directory: 0 is the teacher, then
    each round's student ("student", "student2", ...)."""
    return "teacher" if stage == 0 else "student" if stage == 1 else f"student{stage}"


def stage_work(recipe: Recipe) -> list[float]:
    """Each stage's share of the run's optimizer steps: a student's epochs take 1 / (1 -
    pseudo_share) times the teacher's steps (the pseudo-labelled captures fill part of each batch)."""
    work = [1.0] + [1 / (1 - recipe.pseudo_share)] * recipe.pseudo_rounds
    return [w / sum(work) for w in work]


def self_trains(recipe: Recipe, unlabelled: Sequence[Sample]) -> bool:
    """Whether a fine-tuning with `recipe` and these unlabelled captures is self-training."""
    return recipe.pseudo_share > 0 and len(unlabelled) > 0


def self_train(general: Detector, labelled: Sequence[Sample], unlabelled: Sequence[Sample], recipe: Recipe,
               workdir: "str | Path", *, teacher: Detector | None = None,
               stage_callback: StageCallback | None = None, threads: int | None = None, seed: int = 0,
               device: "str | None" = None) -> Detector:
    """The last student of self-training (see the module's docstring). `teacher`: a model
    already fine-tuned from `general` on `labelled` alone with this recipe, which then is the
    first round's teacher instead of being trained again."""
    check_student(recipe.pseudo_student)  # before the teacher's minutes, not after
    workdir = Path(workdir)
    shares = stage_work(recipe)
    starts = [sum(shares[:k]) for k in range(len(shares))]

    def tune(start_from: Detector, pseudo: list[Sample], stage_recipe: Recipe, stage: int) -> Detector:
        folder = stage_folder(stage)
        callback = stage_callback(folder, starts[stage], shares[stage]) if stage_callback else None
        return fine_tune(start_from, labelled, stage_recipe, workdir / folder, callback=callback, threads=threads,
                         seed=seed, device=device, pseudo=pseudo)

    detector = teacher if teacher is not None else tune(general, [], recipe.with_(pseudo_share=0.0), 0)
    pseudo: list[Sample] = []
    for stage in range(1, len(shares)):
        pseudo = pseudo_samples(detector, unlabelled, min_score=recipe.pseudo_min_score)
        detector = tune(student_start(recipe.pseudo_student, general, detector), pseudo, recipe, stage)
    detector.meta.update(dict(zip(SELF_TRAINING_COUNTS, (len(pseudo), len(unlabelled)))))
    detector.meta["pseudo_boxes"] = int(sum(len(s.labels) for s in pseudo))
    return detector
