"""Evaluation commands: `evaluate` (one model on labelled images) and `qualify` (the protocol now).

    doorqual evaluate --model CKPT --dataset DIR [--mode paper|standard] [--json]
    doorqual qualify --dataset DIR... [--model CKPT] [--json]  # COCO folders, each split in quarters
    doorqual qualify --env NAME [--model CKPT] [--json]        # an environment's labelled quarters

Registered from `app/commands/models.py` (`register_evaluation`). `qualify` runs every step in
this process and prints the paper's table; the worker runs the same steps as separate jobs.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import re
import sys
from pathlib import Path
from typing import Any

from app.commands.options import add_device_option, recipe_with
from app.datasets import (
    coco_folders,
    coco_lighting,
    coco_quarters,
    coco_samples,
    environment_lighting,
    environment_quarters,
    lighting_tags,
)
from app.errors import UsageError
from vocabulary import IOU, MODES, PAPER, RHO_C


def register(subparsers, common: argparse.ArgumentParser) -> None:
    evaluate = subparsers.add_parser("evaluate", parents=[common],
                                     help="score a model on labelled COCO folders (AP, TP/FP/BFD, rho_c sweep)")
    evaluate.add_argument("--model", metavar="CKPT", help="checkpoint (default: the shipped general detector)")
    evaluate.add_argument("--dataset", nargs="+", required=True, metavar="DIR",
                          help="COCO folders, or folders of them (doorqual simulate / export output)")
    _scoring_options(evaluate)
    evaluate.add_argument("--sweep", action="store_true", help="also print TP/FP/BFD for rho_c 0.05 ... 0.95")
    add_device_option(evaluate)
    evaluate.set_defaults(func=evaluate_command)

    qualify = subparsers.add_parser("qualify", parents=[common],
                                    help="run the qualification protocol now and print the table (GD, QD25, QD50, QD75)")
    source = qualify.add_mutually_exclusive_group(required=True)
    source.add_argument("--dataset", nargs="+", metavar="DIR",
                        help="buildings' COCO folders (or a folder of them), each split into seeded quarters; "
                             "with several, also the mean and sigma table (the paper's Table I)")
    source.add_argument("--env", metavar="NAME", help="an environment of --data: its labelled quarters")
    qualify.add_argument("--model", metavar="CKPT",
                         help="general detector (default: the worker's, else the shipped one)")
    _scoring_options(qualify)
    qualify.add_argument("--seed", type=int, default=0,
                         help="--dataset: seed of the quarter split; both: training seed (default 0)")
    qualify.add_argument("--epochs", type=int, help="override the qualified recipe's epochs (paper: 40)")
    qualify.add_argument("--recipe", metavar="NAME|JSON", default=None,
                         help='a qualified recipe by name (e.g. paper-qd) or fields to override, e.g. '
                              '\'{"p_crop": 0.5}\' (models/recipes.py)')
    qualify.add_argument("--full", action="store_true",
                         help="also train QD100 on all four quarters (the deployed model; no honest test)")
    qualify.add_argument("--workdir", metavar="DIR",
                         help="checkpoints and resume (default DATA/models/qualify/NAME-seedS-MODEL, "
                              "MODEL a hash of the general detector's file)")
    qualify.add_argument("--threads", type=int, help="torch threads (default: torch's)")
    add_device_option(qualify)
    qualify.set_defaults(func=qualify_command)


def _scoring_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mode", choices=list(MODES), default=PAPER,
                        help="AP as the paper's code (rho_c-filtered, default) or Pascal VOC over all detections")
    parser.add_argument("--iou", type=float, default=IOU, help=f"IoU threshold (default {IOU})")
    parser.add_argument("--rho-c", type=float, default=RHO_C, dest="rho_c",
                        help=f"confidence threshold rho_c (default {RHO_C})")


def _check_scoring(args) -> None:
    if not 0.0 < args.iou <= 1.0:
        raise UsageError(f"--iou must be in (0, 1], got {args.iou}; the paper uses {IOU}")
    if not 0.0 <= args.rho_c <= 1.0:
        raise UsageError(f"--rho-c must be in [0, 1], got {args.rho_c}; the paper uses {RHO_C}")
    if getattr(args, "threads", None) is not None and args.threads < 1:
        raise UsageError(f"--threads must be at least 1, got {args.threads}")


def _detector(path: str | None):
    from models import Detector
    from models.weights import shipped_general_path

    model = Path(path) if path else shipped_general_path()
    if not model.is_file():
        raise UsageError(f"--model {model} does not exist; give a checkpoint written by doorqual train-general")
    return model, Detector.load(model)


# --- evaluate ---------------------------------------------------------------------------------

def evaluate_command(args) -> int:
    from app.cli import emit
    from models.evaluation import evaluate_detector
    from models.table import format_row, row

    _check_scoring(args)
    samples = coco_samples(args.dataset)
    if not samples:
        raise UsageError(f"{' '.join(args.dataset)} holds no images; give a COCO folder with labelled images")
    model, detector = _detector(args.model)
    evaluation = evaluate_detector(detector, samples, iou=args.iou, rho_c=args.rho_c, device=args.device,
                                   tags=lighting_tags(samples, coco_lighting(args.dataset)))
    name = model.stem
    fields = row(name, evaluation, mode=args.mode)
    document: dict[str, Any] = {
        **fields,
        "model": str(model),
        "datasets": [str(p) for p in coco_folders(args.dataset)],
        "mode": args.mode,
        "iou": evaluation["iou"],
        "rho_c": evaluation["rho_c"],
        "images": evaluation["images"],
        "negative_images": evaluation["negative_images"],
        "duplicates": evaluation["robot"]["duplicates"],
        "classes": evaluation[args.mode]["classes"],
        "sweep": evaluation["sweep"],
    }
    text = format_row(name, evaluation, mode=args.mode)
    by_lighting = format_by_lighting({"rows": [fields], "mode": args.mode, "rho_c": evaluation["rho_c"]})
    if by_lighting:
        text += "\n\n" + by_lighting
    if args.sweep:
        text += "\n\n" + format_sweep(evaluation["sweep"])
    emit(args, document, text)
    return 0


def format_by_lighting(document: dict[str, Any]) -> str:
    """The rows' scores on day and night images apart (models.table.format_by_tag), or ""
    when the images were not split by lighting."""
    from models.table import format_by_tag

    return format_by_tag(document, "lighting")


def format_qualification(document: dict[str, Any]) -> str:
    """One building's table in the paper's layout, then its rows by lighting when split."""
    from models.table import format_table

    return "\n\n".join(part for part in (format_table(document), format_by_lighting(document)) if part)


def format_sweep(sweep: list[dict[str, Any]]) -> str:
    """The paper's Fig. 7 as a table: TP%, FP%, BFD% and paper AP for each rho_c."""
    lines = [f"{'rho_c':>5} {'TP%':>6} {'FP%':>6} {'BFD%':>6} {'AP closed':>10} {'AP open':>8}"]

    from models.table import percent

    def pct(value: float | None) -> str:
        return percent(value, scale=1)

    ap = percent
    for point in sweep:
        lines.append(f"{point['rho_c']:>5.2f} {pct(point['tp_pct']):>6} {pct(point['fp_pct']):>6} "
                     f"{pct(point['bfd_pct']):>6} {ap(point['ap']['closed']):>10} {ap(point['ap']['open']):>8}")
    return "\n".join(lines)


# --- qualify ----------------------------------------------------------------------------------

def qualify_command(args) -> int:
    from app.cli import emit
    from models.table import aggregate, format_aggregate
    from vocabulary import TEST_QUARTER

    _check_scoring(args)
    if args.epochs is not None and args.epochs < 1:
        raise UsageError(f"--epochs must be at least 1, got {args.epochs}")
    if args.env:
        from app.worker.settings import WorkerSettings, general_checkpoint
        from storage import Store

        store = Store.open(args.data)
        try:
            quarters, hours = environment_quarters(store, args.env)
            lighting = environment_lighting(store, store.environment(args.env).id)
            path = args.model or str(general_checkpoint(store, WorkerSettings.load(store)))
            data_dir = store.data_dir
        finally:
            store.close()
        if not quarters[TEST_QUARTER]:
            raise UsageError(f"environment {args.env!r} has no labelled image in the test quarter (4); "
                             "label quarter 4 first (the UI shows it first)")
        model, general = _detector(path)
        document = _qualify_one(args, _file_tag(model), general, quarters, args.env, data_dir, hours, lighting)
        document.update({"model": str(model), "source": {"env": args.env}})
        emit(args, document, format_qualification(document))
        return 0

    # One or more buildings' COCO folders, each qualified on its own seeded quarters.
    folders = coco_folders(args.dataset)
    if args.workdir and len(folders) > 1:
        raise UsageError("--workdir takes one building; leave it out to give each building its own")
    splits = {folder: coco_quarters(folder, args.seed) for folder in folders}  # all checked first
    lighting = coco_lighting([str(folder) for folder in folders])
    model, general = _detector(args.model)
    model_tag = _file_tag(model)
    documents = []
    for folder, quarters in splits.items():
        if len(folders) > 1:
            sys.stderr.write(f"== {folder.name}\n")
        document = _qualify_one(args, model_tag, general, quarters, folder.name, Path(args.data), None, lighting)
        document.update({"model": str(model), "source": {"dataset": str(folder)}})
        documents.append(document)
    if len(documents) == 1:
        emit(args, documents[0], format_qualification(documents[0]))
        return 0
    summary = {**aggregate(documents), "model": str(model), "seed": args.seed, "buildings": documents}
    text = "\n\n".join([f"== {Path(d['source']['dataset']).name}\n{format_qualification(d)}" for d in documents]
                       + [format_aggregate(summary)])
    emit(args, summary, text)
    return 0


def _file_tag(model: Path) -> str:
    """Short hash of the general detector's file: qualifying with another GD starts afresh."""
    from storage.results import file_sha256

    return file_sha256(model)[:10]


def _qualify_one(args, model_tag: str, general, quarters: dict[int, list], name: str, data_dir: Path,
                 label_hours: dict[int, float] | None, lighting: dict[str, str]) -> dict[str, Any]:
    """models.protocol.qualify on one environment's quarters, with progress on stderr; the test
    quarter is scored by lighting too when it holds day and night images (`lighting`: {image
    file: lighting})."""
    from models.protocol import qualify, ready_rows
    from vocabulary import ROW_ORDER, TEST_QUARTER
    from models.recipes import qualified_recipe
    from models.train import samples_digest

    rows = ROW_ORDER if args.full else ROW_ORDER[:4]
    # Leave out rows whose training quarters have no labelled image yet (an environment being
    # labelled); say so on stderr.
    ready = ready_rows(quarters, rows)
    if ready != rows:
        sys.stderr.write(f"skipping {', '.join(r for r in rows if r not in ready)}: "
                         "their quarters have no labelled image yet\n")
    recipe = qualified_recipe(general.config)
    if args.recipe:
        recipe = recipe_with(recipe, args.recipe)
    if args.epochs:
        recipe = recipe.with_(epochs=args.epochs)
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "-", name)
    # Keyed by the data's content and the recipe too: two buildings never share checkpoints
    # (even with the same folder name), the same building copied elsewhere resumes, and
    # another recipe starts afresh.
    data_tag = samples_digest([s for q in sorted(quarters) for s in quarters[q]]).hexdigest()[:10]
    recipe_tag = hashlib.sha256(json.dumps(recipe.to_dict(), sort_keys=True).encode()).hexdigest()[:6]
    default = data_dir / "models" / "qualify" / f"{safe}-seed{args.seed}-{model_tag}-{data_tag}-{recipe_tag}"
    workdir = Path(args.workdir) if args.workdir else default

    def report(row: str, progress) -> None:
        if progress is None:
            sys.stderr.write(f"{row}: evaluating on the test quarter\n")
        elif progress.epoch_done:
            sys.stderr.write(f"{row}: epoch {progress.epoch}/{progress.epochs} loss {progress.loss:.3f} "
                             f"eta {progress.eta_s / 60:.1f} min\n")

    document = qualify(general, quarters, recipe=recipe, workdir=workdir, callback=report, rows=ready,
                       device=args.device,
                       mode=args.mode, iou=args.iou, rho_c=args.rho_c, threads=args.threads, seed=args.seed,
                       label_hours=label_hours, test_tags=lighting_tags(quarters[TEST_QUARTER], lighting))
    evaluations = document.pop("evaluations")
    document.update({
        "name": name,
        "seed": args.seed,
        "quarters": {str(q): len(samples) for q, samples in quarters.items()},
        "workdir": str(workdir),
        "sweeps": {row: evaluation["sweep"] for row, evaluation in evaluations.items()},
    })
    return document
