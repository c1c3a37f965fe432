"""Experiment: where an assist model's loose suggestions miss their doors.

    .venv/bin/python docs/experiments/loose_boxes.py --coco DIR [--general CKPT] [--labels 93]
        [--score 0.2] [--threads 1]

The captures of the test quarter and quarter 1 of a COCO folder, imported as one environment in
the protocol's order (docs/experiments/assist_actions.py). The first `--labels` of them are
labelled with their true doors and one assist model is trained on them as the worker's job
trains it (`assist_samples`, `assist_recipe`, from the general detector). On every later
capture its suggestions shown from `--score` are sorted as the scripted technician sorts them
(tests/technician.py: kept, wrong status, loose, no door). For each sort the error of each side
(suggested minus true, over the door's width for left and right, its height for top and
bottom) and the door's size over the image's: mean, standard deviation and quartiles. A loose
box whose sides are off by a few pixels is what tightening or box averaging could fix; one
whose width is off by a third of the door is not.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "osmesa")

COLUMNS = ("left", "top", "right", "bottom", "door width", "door height")


def xyxy(box) -> np.ndarray:
    return np.array([box.x1, box.y1, box.x2, box.y2], float)


def errors_and_size(box, door, width: int, height: int) -> list[float]:
    """box_reach.side_errors of `box` against `door`, then the door's size relative to the image."""
    from box_reach import side_errors

    return [*side_errors(xyxy(box), xyxy(door)), (door.x2 - door.x1) / width, (door.y2 - door.y1) / height]


def run(coco_dir: Path, general_path: Path, labels: int, score: float, threads: int) -> dict:
    import torch

    from app.ui.geometry import ImagePlane
    from app.ui.session import shown_suggestions
    from app.ui.suggestions import suggestions_from
    from app.worker.run import assist_recipe
    from app.worker.settings import WorkerSettings
    from app.worker.training_sets import assist_samples
    from assist_actions import imported
    from box_reach import quartiles
    from models import Detector
    from models.protocol import fine_tune
    from tests.technician import sort_suggestions

    torch.set_num_threads(threads)
    settings = WorkerSettings()
    store, env, captures, truth = imported(coco_dir)
    for capture in captures[:labels]:
        store.save_boxes(capture.id, truth[capture.id], author="technician", base_version=capture.version)
    general = Detector.load(general_path)
    model = fine_tune(general, assist_samples(store, env.id), assist_recipe(general, settings),
                      tempfile.mkdtemp(prefix="doorqual-assist-"), threads=threads, seed=settings.seed)
    rows: dict[str, list[list[float]]] = {"kept": [], "status": [], "loose": []}
    for capture in captures[labels:]:
        found = model.predict(store.image(capture.id))
        shown = [s.box for s in shown_suggestions(suggestions_from(found, capture.width, capture.height, "m", score), [])]
        plane = ImagePlane.for_image(capture.width, capture.height)
        kept, wrong, loose, _, _ = sort_suggestions(shown, truth[capture.id], plane)
        for name, matched in (("kept", kept), ("status", wrong), ("loose", {i: d for i, (d, _) in loose.items()})):
            rows[name] += [errors_and_size(shown[i], door, capture.width, capture.height) for i, door in matched.items()]
    summary = {}
    for name, found in rows.items():
        found = np.array(found).reshape(-1, len(COLUMNS))
        summary[name] = {"boxes": len(found), **{
            column: {"mean": round(float(found[:, j].mean()), 3), "std": round(float(found[:, j].std()), 3),
                     "quartiles": quartiles(found[:, j])}
            for j, column in enumerate(COLUMNS)}} if len(found) else {"boxes": 0}
    return {"coco": str(coco_dir), "general": str(general_path), "labels": labels, "score": score,
            "captures": len(captures) - labels, "sorts": summary}


if __name__ == "__main__":
    import json

    from models.weights import shipped_general_path

    parser = argparse.ArgumentParser()
    parser.add_argument("--coco", required=True, help="a COCO folder (annotations.json, images/) to label")
    parser.add_argument("--general", help="general detector checkpoint (default: the shipped one)")
    parser.add_argument("--labels", type=int, default=93, help="captures labelled before the assist model trains")
    parser.add_argument("--score", type=float, default=0.2, help="the score suggestions are shown from")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    print(json.dumps(run(Path(args.coco).resolve(), Path(args.general or shipped_general_path()).resolve(),
                         args.labels, args.score, args.threads), indent=1))
