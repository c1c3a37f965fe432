"""The paper's qualification protocol on one environment (Section IV-B and Table I).

Quarter 4 is the test set. The general detector GD is evaluated on it; then GD is fine-tuned on
quarter 1, on quarters 1-2 and on 1-3 (always from the GD weights, with a fresh optimizer),
giving QD25, QD50, QD75, each evaluated on quarter 4. The table has AP per status, the increment
over the row above, and TP / FP / BFD at rho_c.

Each step is its own function so that the worker can run it as its own job and store its result:

    detector = fine_tune(general, training_samples(quarters, "QD25"), recipe, workdir / "QD25")
    evaluation = evaluate_on_test(detector, quarters[TEST_QUARTER])
    document = table({"GD": gd_eval, "QD25": evaluation, ...})    # models.table

and `qualify` runs them all in order. The rows' arithmetic (shares, which rows an order has) is
models/rows.py; the table and its text, models/table.py.

An environment may instead label its training captures in the active order (the test quarter
still first and random): its table has rows by labelled share of the building, QD15, QD25, QD50
and QD75, each fine-tuned on the first captures labelled (`share_size` of them), and each row
says which order picked its captures. The protocol's rows and quarters stay as they are.
"""
from __future__ import annotations

import copy
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from models import metrics
from models.config import ModelError
from models.data import Sample
from models.detector import Detector
from models.evaluation import evaluate_detector
from models.recipes import Recipe
from models.table import table
from models.train import Progress, Stop, train
from vocabulary import IOU, QUARTERS, RHO_C, ROW_ORDER, TEST_QUARTER, TRAINING_QUARTERS

# callback(row, progress): progress is the training Progress of that row's fine-tuning, or
# None when the row's evaluation on the test quarter starts.
ProtocolCallback = Callable[[str, "Progress | None"], None]


def training_samples(quarters: Mapping[int, Sequence[Sample]], row: str) -> list[Sample]:
    """The samples a qualified row is fine-tuned on (quarters 1..k, in quarter order)."""
    if row not in TRAINING_QUARTERS:
        raise ModelError(f"unknown qualified row {row!r}; use one of {sorted(TRAINING_QUARTERS)}")
    return [sample for quarter in TRAINING_QUARTERS[row] for sample in quarters.get(quarter, ())]


def ready_rows(quarters: Mapping[int, Sequence[Sample]], rows: Sequence[str] = ROW_ORDER) -> tuple[str, ...]:
    """The rows of `rows` whose training quarters all hold at least one labelled image."""
    return tuple(row for row in rows if all(quarters.get(q) for q in TRAINING_QUARTERS.get(row, ())))


def _check_quarters(quarters: Mapping[int, Sequence[Sample]], rows: Sequence[str]) -> None:
    unknown = sorted(set(quarters) - set(QUARTERS))
    if unknown:
        raise ModelError(f"quarters {unknown} do not exist; quarters are 1, 2, 3 and 4 (the test quarter)")
    if not quarters.get(TEST_QUARTER):
        raise ModelError("the test quarter (4) is empty; label quarter 4 first, the protocol tests on it")
    for row in rows:
        empty = [q for q in TRAINING_QUARTERS.get(row, ()) if not quarters.get(q)]
        if empty:
            raise ModelError(f"{row} trains on quarters {', '.join(map(str, TRAINING_QUARTERS[row]))} but quarter "
                             f"{empty[0]} has no labelled image; label it first or leave the row out")


def fine_tune(general: Detector, samples: Sequence[Sample], recipe: Recipe, workdir: "str | Path", *,
              callback: Callable[[Progress], None] | None = None, threads: int | None = None,
              seed: int = 0, device: "str | None" = None, pseudo: Sequence[Sample] = ()) -> Detector:
    """A qualified detector: a copy of `general` trained on `samples`; `general` is untouched.

    Starts from `general`'s weights (the GD's; a self-training student's teacher's, by the
    recipe's `pseudo_student`) with a fresh optimizer (the paper's recipe); `workdir`
    keeps the epoch checkpoints, so a stopped fine-tuning resumes there. A callback raising
    models.train.Stop ends it after saving, and Stop is raised again here so that nobody
    mistakes a half-trained model for a finished one. `pseudo`: pseudo-labelled captures
    (models.pseudo_labels), taking the recipe's `pseudo_share` of every batch when it is above 0,
    their boxes doors of no status when its `pseudo_statuses` is False;
    an epoch stays one pass over `samples`.
    """
    if not samples:
        raise ModelError("no training samples for fine-tuning; label at least one image of quarter 1")
    pseudo = list(pseudo) if recipe.pseudo_share > 0 else []
    if pseudo:  # the labelled captures and the pseudo-labelled ones share each batch as renders and real photos do
        recipe = recipe.with_(mixed_share=recipe.pseudo_share, mixed_statuses=recipe.pseudo_statuses)
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    detector = Detector(copy.deepcopy(general.model), copy.deepcopy(general.meta))
    stopped = []

    def relay(progress: Progress) -> None:
        if callback is None:
            return
        try:
            callback(progress)
        except Stop:
            stopped.append(progress)
            raise

    started = time.monotonic()
    detector = train(detector, list(samples), recipe, workdir=workdir, callback=relay, threads=threads, seed=seed,
                     device=device or general.device, mixed_samples=pseudo)
    if stopped:
        raise Stop(f"fine-tuning stopped at epoch {stopped[0].epoch}; run it again with {workdir} to resume")
    detector.meta.update({
        "kind": "qualified",
        "parent": general.meta.get("init") or general.meta.get("kind", "general"),
        "fine_tune_seconds": round(time.monotonic() - started, 1),
        "pseudo_images": detector.meta.pop("mixed_images", 0),  # the mixed-in samples were the pseudo-labelled
    })
    return detector


def evaluate_on_test(detector: Detector, test: Sequence[Sample], *, iou: float = IOU, rho_c: float = RHO_C,
                     threads: int | None = None, device: "str | None" = None,
                     tags: Sequence[str] | None = None) -> dict[str, Any]:
    """One row's evaluation on the test quarter: models.evaluation.evaluate_detector (split by
    `tags`, one per test sample, when given)."""
    if not test:
        raise ModelError("the test quarter (4) is empty; label quarter 4 first, the protocol tests on it")
    return evaluate_detector(detector, test, iou=iou, rho_c=rho_c, threads=threads, device=device, tags=tags)


def qualify(general: Detector, quarters: Mapping[int, Sequence[Sample]], *, recipe: Recipe,
            workdir: "str | Path", callback: ProtocolCallback | None = None, rows: Sequence[str] = ROW_ORDER[:4],
            mode: str = "paper", iou: float = IOU, rho_c: float = RHO_C, threads: int | None = None,
            seed: int = 0, label_hours: Mapping[int, float] | None = None,
            device: "str | None" = None, test_tags: Sequence[str] | None = None) -> dict[str, Any]:
    """The whole protocol: evaluate GD on quarter 4, fine-tune and evaluate each qualified row.

    quarters: {1: [Sample], 2: ..., 3: ..., 4: test}. rows: which rows to produce (default GD,
    QD25, QD50, QD75; add "QD100" for the deployed model). Each fine-tuning keeps its epoch
    checkpoints in workdir/<row>/ and its final weights in workdir/<row>.pt, so running again
    with the same workdir resumes instead of starting over. device: where to fine-tune and
    evaluate (models.device; default where `general` is). test_tags: one per test sample (e.g.
    its lighting); every row is then also scored per tag ("by_tag").
    Returns table(...) plus "checkpoints" {row: path} and "evaluations" {row: full evaluation}.
    """
    unknown = [row for row in rows if row not in ROW_ORDER]
    if unknown:
        raise ModelError(f"unknown table rows {unknown}; rows are {list(ROW_ORDER)}")
    if mode not in metrics.MODES:
        raise ModelError(f"unknown evaluation mode {mode!r}; use 'paper' or 'standard'")
    _check_quarters(quarters, rows)
    workdir = Path(workdir)
    test = list(quarters[TEST_QUARTER])
    if test_tags is not None and len(test_tags) != len(test):
        raise ModelError(f"{len(test_tags)} test tags for {len(test)} test samples; give one tag per test sample")
    evaluations: dict[str, dict[str, Any]] = {}
    checkpoints: dict[str, str] = {}
    sizes: dict[str, int] = {}
    for row in (r for r in ROW_ORDER if r in rows):
        if row == "GD":
            detector = general
        else:
            samples = training_samples(quarters, row)
            sizes[row] = len(samples)
            progress = (lambda p, row=row: callback(row, p)) if callback else None
            detector = fine_tune(general, samples, recipe, workdir / row, callback=progress,
                                 threads=threads, seed=seed, device=device)
            checkpoints[row] = str(detector.save(workdir / f"{row}.pt", {"row": row, "train_images": len(samples)}))
        if callback:
            callback(row, None)
        evaluations[row] = evaluate_on_test(detector, test, iou=iou, rho_c=rho_c, threads=threads, device=device,
                                            tags=test_tags)
    document = table(evaluations, mode=mode, label_hours=label_hours, train_images=sizes)
    document["recipe"] = recipe.to_dict()
    document["checkpoints"] = checkpoints
    document["evaluations"] = evaluations
    return document


