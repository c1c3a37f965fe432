"""Ablations of the general detector's training for real cameras, on the real validation set.

Each variant fine-tunes the same starting detector for the same number of steps, with one
thing changed (the training data's look, real photos in the batches, their statuses, camera
effects), and is scored on the real validation photos and on a never-seen simulated building:

    python docs/experiments/real_gd_ablation.py NAME --init models/weights/general-small.pt \\
        --sim datasets/sim-base --real datasets/real/train --steps 1500 \\
        --recipe '{"mixed_share": 0.25}' --out runs/ablation

writes runs/ablation/NAME.json (recipe, minutes, AP per status in both modes, door AP) and
appends one line to runs/ablation/results.jsonl. Scratch runs leave out --init.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from app.commands.models import coco_folders, recipe_with  # noqa: E402
from models import Detector  # noqa: E402
from models.data import load_coco_folder  # noqa: E402
from models.evaluation import evaluate_detector  # noqa: E402
from models.recipes import general_recipe  # noqa: E402
from models.train import train  # noqa: E402


def scores(detector: Detector, folder: str) -> dict:
    report = evaluate_detector(detector, load_coco_folder(folder))
    return {"paper": report["paper"]["ap"], "standard": report["standard"]["ap"], "door": report["door_ap"],
            "tp_pct": report["robot"]["tp_pct"], "fp_pct": report["robot"]["fp_pct"],
            "bfd_pct": report["robot"]["bfd_pct"]}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("name")
    parser.add_argument("--init", help="starting checkpoint (default: random weights, config small)")
    parser.add_argument("--sim", nargs="+", required=True, help="simulated COCO folders (or folders of them)")
    parser.add_argument("--real", nargs="*", default=[], help="real photo COCO folders mixed into the batches")
    parser.add_argument("--steps", type=int, required=True, help="optimizer steps of the run")
    parser.add_argument("--recipe", default="{}", help="recipe overrides, JSON")
    parser.add_argument("--val-real", default="datasets/real/val")
    parser.add_argument("--val-sim", default="datasets/sim-base/building_09")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/ablation")
    args = parser.parse_args()

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    detector = Detector.load(args.init) if args.init else Detector.build("small", seed=args.seed)
    sim = [s for folder in coco_folders(args.sim) for s in load_coco_folder(folder)]
    real = [s for folder in coco_folders(args.real) for s in load_coco_folder(folder)] if args.real else None
    recipe = recipe_with(general_recipe("small"), args.recipe)
    # The step budget decides the epoch: a fixed number of steps whatever the data's size.
    per_step = recipe.batch_size - (round(recipe.batch_size * recipe.mixed_share) if real else 0)
    rng = np.random.default_rng(args.seed)
    order = np.concatenate([rng.permutation(len(sim)) for _ in range(-(-args.steps * per_step // len(sim)))])
    sim = [sim[i] for i in order[:args.steps * per_step]]   # cycled when the set is small
    recipe = recipe.with_(epochs=1)
    started = time.monotonic()
    detector = train(detector, sim, recipe, workdir=out / f"{args.name}.work", threads=args.threads,
                     seed=args.seed, mixed_samples=real,
                     callback=lambda p: p.step % 100 == 0 and print(f"{args.name} step {p.step}/{p.steps} "
                                                                    f"loss {p.loss:.2f}", flush=True))
    minutes = (time.monotonic() - started) / 60
    detector.save(out / f"{args.name}.pt")
    result = {"name": args.name, "init": args.init, "sim": args.sim, "real": args.real, "steps": args.steps,
              "sim_images": len(sim), "recipe": recipe.to_dict(), "minutes": round(minutes, 1),
              "real_val": scores(detector, args.val_real), "sim_val": scores(detector, args.val_sim),
              "date": time.strftime("%Y-%m-%d %H:%M")}
    (out / f"{args.name}.json").write_text(json.dumps(result, indent=1))
    with open(out / "results.jsonl", "a") as log:
        log.write(json.dumps(result) + "\n")
    r, s = result["real_val"], result["sim_val"]
    print(f"{args.name}: {minutes:.1f} min; real standard {r['standard']} paper {r['paper']} door {r['door']}; "
          f"sim standard {s['standard']}")


if __name__ == "__main__":
    main()
