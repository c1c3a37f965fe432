"""Benchmark: the `small` qualified-detector recipe against the paper's, on a held-out building.

    .venv/bin/python -m bench.qd_recipe [--dataset datasets/sim-v2/building_09] [--model CKPT]
                                        [--recipes paper-qd small-qd small-qd-20] [--threads T]

The `small` config may use a faster recipe than the paper's only where it reaches at least
the same AP. Here each recipe fine-tunes the same general detector (default: the shipped
one) on quarter 1 of a building it never saw (the protocol's QD25, quarters seeded as
`doorqual qualify` splits them) and is scored on quarter 4, in the same run, one after the
other: wall-clock and CPU minutes, minutes per 150 training images (target: <= 10 min),
AP@0.5 per status in both modes, and the ratio of each recipe's AP to the paper recipe's. The
GD's own row comes first. Recipes:

- paper-qd: the paper's released code (batch 1, AdamW 1e-5 / backbone 1e-6, constant, 40
  epochs, stem frozen, its scale augmentation up to 576 x 800);
- small-qd: `models.recipes.SMALL_QUALIFIED` (what `qualify` and the worker use for `small`);
  lite0-qd: `models.recipes.LITE0_QUALIFIED` (the same for `lite0`), or any recipe named in
  `models.recipes.NAMED`;
- NAME-N: that recipe with N epochs (a cheaper candidate); NAME-N:JSON (or NAME:JSON) with the
  fields of the JSON object changed too, e.g. `lite0-qd-20:{"frozen_stride": 32}`.

The building comes from `doorqual simulate` (datasets/ is not in git): the default is
building 9 of `doorqual simulate --out datasets/sim-v2 --buildings 10 --seed 0`, held out of
the shipped detector's training; when that folder is missing, the benchmark renders the same
building into a temporary folder first (a minute or two).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch

from app.datasets import coco_quarters
from bench._common import machine
from models import Detector
from models.protocol import evaluate_on_test, fine_tune
from models.recipes import NAMED, Recipe
from models.weights import shipped_general_path


DEFAULT_DATASET = Path("datasets/sim-v2/building_09")


def recipe_named(spec: str) -> Recipe:
    """NAME, NAME-N (N epochs) or either with :JSON (fields changed), NAME in models.recipes.NAMED."""
    name, _, changes = spec.partition(":")
    prefix, _, epochs = name.rpartition("-")
    if name in NAMED:
        recipe = NAMED[name]
    elif prefix in NAMED and epochs.isdigit():
        recipe = NAMED[prefix].with_(epochs=int(epochs))
    else:
        sys.exit(f"unknown recipe {name!r}; use one of {', '.join(sorted(NAMED))}, or NAME-N for N epochs")
    try:
        fields = json.loads(changes) if changes else {}
    except json.JSONDecodeError as error:
        sys.exit(f"{spec!r}: the part after ':' must be a JSON object of recipe fields ({error})")
    return Recipe.from_dict({**recipe.to_dict(), **fields, "name": spec})


def scores(evaluation: dict) -> dict:
    return {mode: evaluation[mode]["ap"] for mode in ("standard", "paper")}


def line(name: str, ap: dict, minutes: str = "") -> str:
    def pair(mode: str) -> str:
        return " / ".join("  -  " if ap[mode][s] is None else f"{ap[mode][s]:.3f}" for s in ("closed", "open"))
    return f"{name:<14} {minutes:>28}   standard {pair('standard')}   paper {pair('paper')}"


def default_building(scratch: Path) -> Path:
    """Building 9 of the seed-0 set: datasets/sim-v2's when it is there, else rendered now."""
    if (DEFAULT_DATASET / "annotations.json").is_file():
        return DEFAULT_DATASET
    from sim import simulate

    print(f"{DEFAULT_DATASET} is missing: rendering building 9 of seed 0 into {scratch}", flush=True)
    (folder,) = simulate(scratch, buildings=1, first_building=9, seed=0)
    return Path(folder)


def run(args: argparse.Namespace, folder: Path) -> None:
    if not (folder / "annotations.json").is_file():
        sys.exit(f"{folder} is not a COCO folder (no annotations.json); give a building folder that "
                 "`doorqual simulate` wrote")
    recipes = [recipe_named(spec) for arg in args.recipes for spec in (arg.split(",") if "{" not in arg else [arg])]
    if args.threads:
        torch.set_num_threads(args.threads)
    model = Path(args.model) if args.model else shipped_general_path()
    general = Detector.load(model)
    quarters = coco_quarters(folder, args.seed)
    train, test = quarters[1], quarters[4]
    print(f"machine: {machine(f'torch {torch.__version__} with {torch.get_num_threads()} threads')}")
    print(f"general detector {model} ({general.config.name}); {folder}: quarter 1 = {len(train)} "
          f"training images, quarter 4 = {len(test)} test images; AP@0.5 closed / open")
    results = {"GD": {"ap": scores(evaluate_on_test(general, test))}}
    print(line("GD", results["GD"]["ap"]))
    for recipe in recipes:
        with tempfile.TemporaryDirectory(prefix="bench-qd-") as workdir:
            wall, cpu = time.perf_counter(), time.process_time()
            detector = fine_tune(general, train, recipe, workdir, seed=args.seed)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        ap = scores(evaluate_on_test(detector, test))
        per_150 = wall / 60 / len(train) * 150
        results[recipe.name] = {"ap": ap, "wall_min": wall / 60, "cpu_min": cpu / 60,
                                "min_per_150": per_150, "recipe": recipe.to_dict()}
        print(line(recipe.name[:14], ap, f"{wall / 60:5.1f} min ({cpu / 60:5.1f} CPU), {per_150:4.1f}/150"))
    if "paper-qd" in results:
        base = results["paper-qd"]["ap"]["standard"]
        for name, result in results.items():
            mine = result["ap"]["standard"]
            ratio = {s: (mine[s] / base[s] if base[s] and mine[s] is not None else float("nan"))
                     for s in ("closed", "open")}
            print(f"{name:<14} AP (standard) / paper-qd's: closed {ratio['closed']:.2f}, open {ratio['open']:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default=None, help=f"COCO folder (default {DEFAULT_DATASET})")
    parser.add_argument("--model", default=None, help="general detector (default: the shipped one)")
    parser.add_argument("--recipes", nargs="+", default=["paper-qd", "small-qd", "small-qd-20"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--json", metavar="FILE", help="also write the figures here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-qd-building-") as rendered:
        run(args, Path(args.dataset) if args.dataset else default_building(Path(rendered)))


if __name__ == "__main__":
    main()
