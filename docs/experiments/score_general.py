"""Score general detectors on held-out sets, both modes, for the model card's tables.

    .venv/bin/python docs/experiments/score_general.py MODEL... \\
        --set real=datasets/real/val b08=datasets/sim-base/building_08 \\
              fresh00=datasets/fresh/building_00 ... [--threads 1] [--out runs/scores.jsonl]

For every model and set: AP@0.5 per status in standard and paper mode (ρc 0.75), door AP (every
box one class), TP / FP / BFD % of the doors at ρc, and the images per second it ran at. One
JSON line per (model, set) is appended to --out; a table is printed. Sets whose name starts
with "fresh" are also averaged (the card's headline: buildings no choice looked at).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from models import Detector  # noqa: E402
from models.data import load_coco_folder  # noqa: E402
from models.evaluation import evaluate_detector  # noqa: E402


def scores(detector: Detector, folder: str, threads: int | None) -> dict:
    samples = load_coco_folder(folder)
    started = time.monotonic()
    report = evaluate_detector(detector, samples, threads=threads)
    return {"paper": report["paper"]["ap"], "standard": report["standard"]["ap"], "door": report["door_ap"],
            "tp_pct": report["robot"]["tp_pct"], "fp_pct": report["robot"]["fp_pct"],
            "bfd_pct": report["robot"]["bfd_pct"], "images": len(samples),
            "images_per_s": round(len(samples) / (time.monotonic() - started), 1)}


def pair(ap: dict) -> str:
    return " / ".join("—" if ap[k] is None else f"{ap[k]:.3f}" for k in ("closed", "open"))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("models", nargs="+")
    parser.add_argument("--set", nargs="+", required=True, metavar="NAME=DIR")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--out", default="runs/scores.jsonl")
    args = parser.parse_args()
    sets = dict(item.split("=", 1) for item in args.set)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for model in args.models:
        detector = Detector.load(model)
        fresh = []
        for name, folder in sets.items():
            result = {"model": model, "set": name, "folder": folder, **scores(detector, folder, args.threads),
                      "date": time.strftime("%Y-%m-%d %H:%M")}
            with open(out, "a") as log:
                log.write(json.dumps(result) + "\n")
            if name.startswith("fresh"):
                fresh.append(result)
            print(f"{model} {name}: standard {pair(result['standard'])}  paper {pair(result['paper'])}  "
                  f"door {result['door']['standard']:.3f}  TP/FP/BFD {result['tp_pct']:.1f}/{result['fp_pct']:.1f}/"
                  f"{result['bfd_pct']:.1f}  ({result['images_per_s']} images/s)", flush=True)
        if fresh:
            mean = {mode: {k: float(np.mean([r[mode][k] for r in fresh])) for k in ("closed", "open")}
                    for mode in ("standard", "paper")}
            print(f"{model} mean of {len(fresh)} fresh buildings: standard {pair(mean['standard'])}  "
                  f"paper {pair(mean['paper'])}", flush=True)


if __name__ == "__main__":
    main()
