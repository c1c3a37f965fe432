"""A held-out score on a whole set from models that each trained on part of it (k-fold).

    .venv/bin/python docs/experiments/cross_fold.py \\
        --fold runs/p9/P8-b.pt=datasets/real/val-a runs/p8/P8-a.pt=datasets/real/val-b \\
        --name P8 [--threads 1] [--out runs/cross-fold.jsonl]

Each --fold pairs a model with the part it did not train on (`prepare-real`'s val-a and val-b
make up val/). Every part is predicted by its own model, the detections are pooled and scored as
one evaluation, as if one model had scored the whole set without having seen any of it: the
standard estimate of what the recipe gives on the whole set. The parts' own scores are printed
too. One JSON line per call is appended to --out.

Each image is scored as the robot sees it, unpadded (`Detector.predict_batch`), so a set cut
in parts scores as the whole set does.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from models import Detector  # noqa: E402
from models.data import load_coco_folder  # noqa: E402
from models.evaluation import ground_truth, predict_samples, score  # noqa: E402


def pair(ap: dict) -> str:
    return " / ".join("—" if ap[k] is None else f"{ap[k]:.3f}" for k in ("closed", "open"))


def summary(report: dict) -> dict:
    return {"standard": report["standard"]["ap"], "paper": report["paper"]["ap"], "door": report["door_ap"],
            "images": report["images"]}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--fold", nargs="+", required=True, metavar="MODEL=HELD_OUT_DIR")
    parser.add_argument("--name", required=True, help="what the folds are of (a recipe), for the record")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--out", default="runs/cross-fold.jsonl")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    pooled, truth, parts = {}, {}, []
    for item in args.fold:
        model, folder = item.split("=", 1)
        samples = load_coco_folder(folder)
        found = predict_samples(Detector.load(model), samples)
        own_truth = ground_truth(samples)
        part = {"model": model, "folder": folder, **summary(score(found, own_truth))}
        parts.append(part)
        print(f"{args.name} {model} on {folder}: standard {pair(part['standard'])}  paper {pair(part['paper'])}",
              flush=True)
        offset = len(truth)
        pooled.update({offset + i: d for i, d in found.items()})
        truth.update({offset + i: t for i, t in own_truth.items()})
    whole = summary(score(pooled, truth))
    print(f"{args.name} cross-fold over {whole['images']} images: standard {pair(whole['standard'])}  "
          f"paper {pair(whole['paper'])}  door {whole['door']['standard']:.3f}", flush=True)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "a") as log:
        log.write(json.dumps({"name": args.name, "whole": whole, "folds": parts,
                              "date": time.strftime("%Y-%m-%d %H:%M")}) + "\n")


if __name__ == "__main__":
    main()
