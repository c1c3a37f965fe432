"""Experiment: from which score an assist model's suggestions are worth showing.

    .venv/bin/python docs/experiments/assist_thresholds.py --coco DIR [--general CKPT]
        [--upto N] [--settings JSON] [--threads 1] [--json OUT]

Offline, without the worker's clock (docs/experiments/assist_actions.py has it): the captures of
the test quarter and quarter 1 of a COCO folder imported as one environment, in the protocol's
order. At each labelled count the worker's schedule names (`assist_threshold`: 8, 12, 18, 27,
...) an assist model is trained as the worker's job trains it (`assist_samples`, `assist_recipe`,
starting from the previous assist model, else the general detector), and the scripted
technician's actions are counted on the captures labelled until the next one, with its
detections shown from each of several scores. The first captures, before any assist model, get
the general detector's suggestions at the tab's MIN_SCORE. `--settings` changes worker settings
(for instance '{"assist_epochs": 20, "qualified_recipe": {"lr": 2e-4}}'); `--upto` stops after
the assist model of that many labels.

Prints, per assist model, its count, training seconds and actions per capture at each score, and
the running mean over every capture counted so far, against labelling from scratch.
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


def run(coco_dir: Path, general_path: Path, upto: int, settings_json: dict, threads: int) -> dict:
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

    def actions(detector, chunk, scores) -> dict[float, int]:
        total = dict.fromkeys(scores, 0)
        for capture in chunk:
            found = detector.predict(store.image(capture.id))
            plane = ImagePlane.for_image(capture.width, capture.height)
            for score in scores:
                shown = shown_suggestions(suggestions_from(found, capture.width, capture.height, "m", score), [])
                total[score] += actions_with([s.box for s in shown], truth[capture.id], plane)[0]
        return total

    general = Detector.load(general_path)
    counts = sorted({assist_threshold(n, settings.assist_first, settings.assist_growth)
                     for n in range(settings.assist_first, len(captures) + 1)})
    before = actions(general, captures[:counts[0]], (MIN_SCORE,))[MIN_SCORE]
    totals, counted, previous, models = dict.fromkeys(SCORES, before), counts[0], general, []
    for i, count in enumerate(counts):
        if count > upto:
            break
        for capture in captures[counts[i - 1] if i else 0:count]:  # the labels since the last model
            store.save_boxes(capture.id, truth[capture.id], author="technician", base_version=capture.version)
        began = time.perf_counter()
        previous = fine_tune(previous, assist_samples(store, env.id), assist_recipe(previous, settings),
                             tempfile.mkdtemp(prefix="doorqual-assist-"), threads=threads, seed=settings.seed)
        seconds = time.perf_counter() - began
        chunk = captures[count:counts[i + 1] if i + 1 < len(counts) else len(captures)]
        found = actions(previous, chunk, SCORES)
        counted += len(chunk)
        for score in SCORES:
            totals[score] += found[score]
        models.append({"labels": count, "train_s": round(seconds, 1), "captures": len(chunk),
                       "from_scratch": mean([1 + 3 * len(truth[c.id]) for c in chunk]),
                       "actions_per_capture": {str(s): round(found[s] / max(1, len(chunk)), 3) for s in SCORES},
                       "running_mean": {str(s): round(totals[s] / counted, 3) for s in SCORES}})
        print(json.dumps(models[-1]), flush=True)
    return {"coco": str(coco_dir), "general": str(general_path), "settings": settings.to_dict(),
            "captures": counted, "from_scratch": mean([1 + 3 * len(truth[c.id]) for c in captures[:counted]]),
            "general_alone_first": round(before / counts[0], 3), "models": models}


if __name__ == "__main__":
    from models.weights import shipped_general_path

    parser = argparse.ArgumentParser()
    parser.add_argument("--coco", required=True, help="a COCO folder (annotations.json, images/) to label")
    parser.add_argument("--general", help="general detector checkpoint (default: the shipped one)")
    parser.add_argument("--upto", type=int, default=10**9, help="stop after the assist model of this many labels")
    parser.add_argument("--settings", default="{}", help="worker settings to change, as JSON")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", help="append the full result to this JSON-lines file")
    args = parser.parse_args()
    result = run(Path(args.coco).resolve(), Path(args.general or shipped_general_path()).resolve(), args.upto,
                 json.loads(args.settings), args.threads)
    last = result["models"][-1]["running_mean"] if result["models"] else {}
    print(f"{result['coco']}: {result['captures']} captures, from scratch {result['from_scratch']:.2f} per capture;"
          f" with assist models shown from each score: {last}", flush=True)
    if args.json:
        with open(args.json, "a") as out:
            out.write(json.dumps(result) + "\n")
