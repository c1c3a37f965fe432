"""Experiment: from which score an assist model's suggestions are worth showing.

    .venv/bin/python docs/experiments/assist_thresholds.py --coco DIR [--general CKPT]
        [--upto N] [--settings JSON] [--scores S ...] [--filters F ...] [--input SHORTxLONGEST]
        [--threads 1] [--json OUT]

Offline, without the worker's clock (docs/experiments/assist_actions.py has it): the captures of
the test quarter and quarter 1 of a COCO folder imported as one environment, in the protocol's
order. At each labelled count the worker's schedule names (`assist_threshold`: 8, 12, 18, 27,
...) an assist model is trained as the worker's job trains it (`assist_samples`, `assist_recipe`,
starting from the previous assist model, else the general detector), and the scripted
technician's actions are counted on the captures labelled until the next one, with its
detections shown from each of several scores. The first captures, before any assist model, get
the general detector's suggestions at the tab's MIN_SCORE. `--settings` changes worker settings
(for instance '{"assist_epochs": 20, "qualified_recipe": {"lr": 2e-4}}'); `--upto` stops after
the assist model of that many labels; `--input` trains and runs the assist models at another
input size (the recipe's training scales scaled with it), the general detector's suggestions
staying at its own.

Prints, per assist model, its count, training seconds, actions per capture and suggestions
shown that are no door, at each score (and with each of `--filters`, FILTERS: further ways to
thin out or move the shown suggestions), and the running mean of the actions over every capture
counted so far, against labelling from scratch. `--json` also keeps every capture's actions, so
that schedules with different counts compare over the same captures.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "osmesa")

SCORES = (0.5, 0.4, 0.3, 0.2, 0.15, 0.1)


def _relative(share: float):
    """Only those scoring at least `share` of the capture's best (one confident door hides the
    faint fragments around it; a capture with no confident box keeps all of its faint ones)."""
    def keep(shown):
        return [s for s in shown if s.score >= share * shown[0].score] if shown else shown
    return keep


def _apart(iou: float):
    """Of boxes overlapping by `iou` or more, only the most confident (the tab's rule is 0.7)."""
    from app.ui.session import _covered

    def keep(shown):
        kept = []
        for s in shown:
            if not _covered(s.box, [k.box for k in kept], iou):
                kept.append(s)
        return kept
    return keep


def _moved(s, near):
    """Suggestion `s` with its box at the score-weighted mean of the boxes of `near`."""
    from labeling import Box
    from storage.records import Suggestion

    weight = sum(r.score for r in near)
    x1, y1, x2, y2 = (sum(r.score * getattr(r.box, side) for r in near) / weight
                      for side in ("x1", "y1", "x2", "y2"))
    return Suggestion(Box(x1, y1, x2, y2, s.box.status, s.box.source), s.score, s.model)


def _fused(iou: float):
    """Each shown box moved to the score-weighted mean of every detection (from a score of 0.05)
    overlapping it by `iou` or more: DETR's queries often place several boxes on one door."""
    from app.ui.session import _covered

    def keep(shown, raw):
        return [_moved(s, [r for r in raw if _covered(r.box, [s.box], iou)] or [s]) for s in shown]
    return keep


def _with_mirror(iou: float):
    """Each shown box averaged (score-weighted) with the best box the model finds at its place in
    the mirrored image, when that one overlaps it by `iou` or more: a test-time flip."""
    from tests.technician import iou as overlap

    def keep(shown, raw, mirrored):
        out = []
        for s in shown:
            m = max(mirrored, key=lambda m: overlap(m.box, s.box), default=None)
            out.append(s if m is None or overlap(m.box, s.box) < iou else _moved(s, [s, m]))
        return out
    return keep


def _shown_only(thin):
    return lambda shown, raw, mirrored: thin(shown)


def _raw(fuse):
    return lambda shown, raw, mirrored: fuse(shown, raw)


# What else, beyond the tab's rules, could change an assist model's suggestions: each takes the
# shown suggestions (most confident first), every detection from a score of 0.05, and those of the
# mirrored image (for "mirror" filters), and gives the suggestions to show.
FILTERS = {"shown": _shown_only(lambda shown: shown), "relative 0.3": _shown_only(_relative(0.3)),
           "relative 0.5": _shown_only(_relative(0.5)), "apart 0.5": _shown_only(_apart(0.5)),
           "apart 0.3": _shown_only(_apart(0.3)), "best 3": _shown_only(lambda shown: shown[:3]),
           "fused 0.5": _raw(_fused(0.5)), "fused 0.7": _raw(_fused(0.7)),
           "mirror 0.5": _with_mirror(0.5), "mirror 0.3": _with_mirror(0.3)}


def key(score: float, name: str) -> str:
    return str(score) if name == "shown" else f"{score} {name}"


def scaled(recipe, factor: float):
    """`recipe` with its training scales and their longest side times `factor`, to 16 px."""
    def to_16(px: int) -> int:
        return int(round(px * factor / 16)) * 16
    return recipe.with_(scales=tuple(map(to_16, recipe.scales)), max_size=to_16(recipe.max_size))


def at_input(detector, short: int, longest: int):
    """A copy of `detector` taking inputs of `short` x `longest` (pre-processing only: any
    weights take it)."""
    import copy

    from models import Detector

    resized = Detector(copy.deepcopy(detector.model), dict(detector.meta))
    resized.model.config = detector.config.with_(input_short=short, input_max=longest)
    return resized


def run(coco_dir: Path, general_path: Path, upto: int, settings_json: dict, threads: int,
        scores=SCORES, filters=("shown",), size: "tuple[int, int] | None" = None) -> dict:
    from dataclasses import replace

    import numpy as np
    import torch

    from app.ui.geometry import ImagePlane
    from app.ui.session import shown_suggestions
    from app.ui.suggestions import MIN_SCORE, suggestions_from
    from app.worker.run import assist_recipe
    from app.worker.settings import WorkerSettings
    from app.worker.training_sets import assist_samples, assist_threshold
    from assist_actions import imported, mean
    from models import Detector
    from models.protocol import fine_tune
    from suggestion_actions import actions_with

    torch.set_num_threads(threads)
    settings = WorkerSettings.from_dict(settings_json)
    store, env, captures, truth = imported(coco_dir)

    def actions(detector, chunk, scores, filters=("shown",)) -> tuple[dict[str, int], dict[str, int],
                                                                       dict[str, list[int]]]:
        """Actions on `chunk` at each score (and with each filter, keyed "SCORE FILTER"), in all and per
        capture, and the suggestions shown there that are no door."""
        each = {key(s, f): [] for s in scores for f in filters}  # actions per capture
        junk = dict.fromkeys(each, 0)
        for capture in chunk:
            rgb = store.image(capture.id)
            found = detector.predict(rgb)
            plane = ImagePlane.for_image(capture.width, capture.height)
            raw = suggestions_from(found, capture.width, capture.height, "m", 0.05)
            mirrored = []
            if any(name.startswith("mirror") for name in filters):
                flipped = detector.predict(np.ascontiguousarray(rgb[:, ::-1]))
                mirrored = [replace(d, x1=capture.width - d.x2, x2=capture.width - d.x1) for d in flipped]
                mirrored = suggestions_from(mirrored, capture.width, capture.height, "m", 0.05)
            for score in scores:
                shown = shown_suggestions(suggestions_from(found, capture.width, capture.height, "m", score), [])
                for name in filters:
                    kept = FILTERS[name](shown, raw, mirrored)
                    taken, sorts = actions_with([s.box for s in kept], truth[capture.id], plane)
                    each[key(score, name)].append(taken)
                    junk[key(score, name)] += sorts["not_a_door"]
        return {k: sum(v) for k, v in each.items()}, junk, each

    general = Detector.load(general_path)
    counts = sorted({assist_threshold(n, settings.assist_first, settings.assist_growth)
                     for n in range(settings.assist_first, len(captures) + 1)})
    _, _, first = actions(general, captures[:counts[0]], (MIN_SCORE,))
    before = sum(first[key(MIN_SCORE, "shown")])
    keys = [key(s, f) for s in scores for f in filters]
    totals, counted, previous, models = dict.fromkeys(keys, before), counts[0], general, []
    for i, count in enumerate(counts):
        if count > upto or count >= len(captures):  # the last one would have no capture left to suggest for
            break
        for capture in captures[counts[i - 1] if i else 0:count]:  # the labels since the last model
            store.save_boxes(capture.id, truth[capture.id], author="technician", base_version=capture.version)
        began = time.perf_counter()
        start, recipe = previous, assist_recipe(previous, settings)
        if size:
            recipe = scaled(recipe, size[0] / general.config.input_short)
            if (previous.config.input_short, previous.config.input_max) != size:
                start = at_input(previous, *size)
        previous = fine_tune(start, assist_samples(store, env.id), recipe,
                             tempfile.mkdtemp(prefix="doorqual-assist-"), threads=threads, seed=settings.seed)
        seconds = time.perf_counter() - began
        chunk = captures[count:counts[i + 1] if i + 1 < len(counts) else len(captures)]
        found, junk, each = actions(previous, chunk, scores, filters)
        counted += len(chunk)
        for k in keys:
            totals[k] += found[k]
        models.append({"labels": count, "train_s": round(seconds, 1), "captures": len(chunk),
                       "from_scratch": mean([1 + 3 * len(truth[c.id]) for c in chunk]),
                       "actions_per_capture": {k: round(found[k] / max(1, len(chunk)), 3) for k in keys},
                       "not_a_door_per_capture": {k: round(junk[k] / max(1, len(chunk)), 2) for k in keys},
                       "running_mean": {k: round(totals[k] / counted, 3) for k in keys}})
        print(json.dumps(models[-1]), flush=True)
        models[-1]["actions"] = each  # per capture, so that schedules compare over the same captures
    return {"coco": str(coco_dir), "general": str(general_path), "settings": settings.to_dict(),
            "input": list(size) if size else None,
            "captures": counted, "from_scratch": mean([1 + 3 * len(truth[c.id]) for c in captures[:counted]]),
            "general_alone_first": round(before / counts[0], 3),
            "general_alone_actions": first[key(MIN_SCORE, "shown")], "models": models}


if __name__ == "__main__":
    from app.commands.models import input_size
    from models.weights import shipped_general_path

    parser = argparse.ArgumentParser()
    parser.add_argument("--coco", required=True, help="a COCO folder (annotations.json, images/) to label")
    parser.add_argument("--general", help="general detector checkpoint (default: the shipped one)")
    parser.add_argument("--upto", type=int, default=10**9, help="stop after the assist model of this many labels")
    parser.add_argument("--settings", default="{}", help="worker settings to change, as JSON")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--scores", type=float, nargs="+", default=SCORES, help="the scores to show from")
    parser.add_argument("--filters", nargs="+", default=["shown"], choices=sorted(FILTERS),
                        help="filters of the shown suggestions to count too")
    parser.add_argument("--input", help="the assist models' input, SHORTxLONGEST (default: the general detector's)")
    parser.add_argument("--json", help="append the full result to this JSON-lines file")
    args = parser.parse_args()
    result = run(Path(args.coco).resolve(), Path(args.general or shipped_general_path()).resolve(), args.upto,
                 json.loads(args.settings), args.threads, tuple(args.scores), tuple(args.filters),
                 input_size(args.input) if args.input else None)
    last = result["models"][-1]["running_mean"] if result["models"] else {}
    print(f"{result['coco']}: {result['captures']} captures, from scratch {result['from_scratch']:.2f} per capture;"
          f" with assist models shown from each score: {last}", flush=True)
    if args.json:
        with open(args.json, "a") as out:
            out.write(json.dumps(result) + "\n")
