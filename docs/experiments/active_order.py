"""Experiment: AP against the labelled share of a building, its training captures labelled at
random (the protocol's quarters) or in the active order (app/active_order.py).

    .venv/bin/python docs/experiments/active_order.py --general models/weights/general-small.pt \\
        [--dataset building_08 building_09 real-val | PATH ...] [--order random active] \\
        [--share 15 25 50 75] [--seeds 0 1 2] [--epochs N] [--max-images N] [--threads 1] \\
        [--ranking WEIGHT:COVERAGE] [--pseudo [ROUNDS] [--pseudo-share F] [--pseudo-min-score S] \\
        [--pseudo-statuses yes|no] [--student-from general|teacher]] [--device auto] \\
        [--work runs/active-order] [--out FILE.json] [--table-only]

For each dataset (a COCO folder: the held-out simulated buildings 08 and 09 by default, and the
real validation photos) and seed, the images are split into the quarters `doorqual import` gives
them in an environment of that seed. Quarter 4 is the test set; the general detector (GD) is
scored on it. The training captures are then labelled in one of two orders:

- random: the protocol's rows, QD25 = quarter 1, QD50 = 1-2, QD75 = 1-3 (each quarter in its
  ingest order); QD15 is the first `share_size(15, N)` captures of that order;
- active: for each share in turn (15, 25, 50, 75) the latest model (GD, then QD15, ...) runs on
  the unlabelled training captures, its detections kept down to the worker's
  `prelabel_min_score` as the `prelabel` job stores them, and `app.active_order.rank` (the UI's
  ranking: uncertainty of the detections, distance on the map from what is labelled, with the
  images' poses; photos have none) picks the captures that complete the share. The model that
  ranks the next share is the one just fine-tuned on this one (in the UI it arrives when its job
  is done; here at once). By default the uncertainty weight is the app's
  (`uncertainty_weight`: 0 for the first 15 %, then `UNCERTAINTY_WEIGHT`); `--ranking
  0.5:facility` fixes the weight and picks the coverage (`rank`'s `weight` and `coverage`). The
  rows are named by these settings, e.g. `active-cover15-w0.5-nearest`, `active-w0-facility`.

Each row fine-tunes the GD on its captures with the qualified recipe of its configuration
(`models.protocol.fine_tune`, what the worker runs; `--epochs` overrides its epochs) and scores
it on the test quarter, with the same seed for both orders. Row sizes are `share_size` of the
training captures, so QD75 is every one of them in both orders: the same captures, given in the
same order, make the same model, which is trained once and used for both.

With --pseudo each order also has a self-trained row, named e.g. `random+pseudo0.5@0.7`
(share of each batch @ the score the boxes need): the same captures, the row's model (the
teacher) pseudo-labels every other training capture (models.pseudo_labels), and the GD is
fine-tuned on both, as the worker's active rows are (app.worker.compute.qualify_samples). With
--pseudo 2, `random+pseudo0.5@0.7+pseudo0.5@0.7` is the same again with that self-trained
model as the teacher (rows measured with the pseudo-label rules "distinct" and "mirrored",
removed since, are named `-distinct` / `-mirrored` after the score). With pseudo-labels of no status (--pseudo-statuses no, the
`small-qd` recipe's: the pseudo boxes train "a door", statuses left to the labelled captures)
`-doors` follows, and with students starting from their teacher's weights (--student-from
teacher, `small-qd`'s; general: from the GD's) `-fromteacher`, e.g.
`random+pseudo0.5@0.7-doors-fromteacher`. --pseudo-statuses yes --student-from general are the
rows named without either, as they were first measured.

Every fine-tuning, evaluation and selection is kept under --work (by general detector, recipe
and --max-images), so the measurement runs in parts: one dataset, one order, one share, one
seed at a time, in any order; an active share first makes the shares below it when they are
not kept yet. Each run prints the table of everything kept so far and writes it as JSON (--out,
default WORK/results.json): per dataset, order and share the mean and sigma over seeds of AP
per status (paper and standard mode) and TP / FP / BFD %, and whether the active order reaches
random QD25's AP (mean of closed and open, paper mode) with 15 % of the building labelled.
--table-only prints and writes it without running anything.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

DATASETS = {
    "building_08": ROOT / "datasets/sim-base/building_08",
    "building_09": ROOT / "datasets/sim-base/building_09",
    "real-val": ROOT / "datasets/real/val",
}
ORDERS = ("random", "active")
SHARES = (15, 25, 50, 75)
PREDICT_BATCH = 8


@dataclass
class Building:
    """One dataset split by one seed: its samples, their poses, the test and training indices."""

    name: str
    samples: list
    poses: list
    test: list[int]
    pool: list[int]  # the training captures in the protocol's order: quarter 1, 2, 3, each as ingested
    quarter: list[int]


def load_building(name: str, folder: Path, seed: int, max_images: int | None) -> Building:
    """The dataset's images (the first `max_images`) in the quarters of an environment of `seed`."""
    from labeling.quarters import ingest_order, split
    from models.data import load_coco_folder

    samples = load_coco_folder(folder)
    images = json.loads((folder / "annotations.json").read_text())["images"]
    poses = [tuple(float(v) for v in img["pose"][:3]) if img.get("pose") else None for img in images]
    if max_images:
        samples, poses = samples[:max_images], poses[:max_images]
    shas = [hashlib.sha256(Path(s.image).read_bytes()).hexdigest() for s in samples]
    quarter = split(seed, shas)
    ingested = ingest_order(seed, shas)  # a batch import's capture ids follow this
    test = [i for i in ingested if quarter[i] == 4]
    pool = [i for q in (1, 2, 3) for i in ingested if quarter[i] == q]
    return Building(name, samples, poses, test, pool, quarter)


class Run:
    """The kept results of one general detector, recipe and image limit (the --work tree)."""

    def __init__(self, args, general, recipe):
        self.args, self.general, self.recipe = args, general, recipe
        sha = hashlib.sha256(Path(args.general).read_bytes()).hexdigest()
        # Named by the fields set away from Recipe's defaults, so a field added later keeps the tree.
        fields = {k: v for k, v in recipe.to_dict().items() if v != getattr(type(recipe), k)}
        recipe_tag = hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()
        self.tag = f"gd{sha[:8]}-recipe{recipe_tag[:6]}-n{args.max_images or 'all'}"
        self.root = Path(args.work) / self.tag
        self.weight, self.coverage = args.ranking
        self.active = active_name(self.weight, self.coverage)

    def place(self, building: Building, seed: int) -> Path:
        path = self.root / building.name / f"seed{seed}"
        path.mkdir(parents=True, exist_ok=True)
        return path

    # --- rows ---------------------------------------------------------------------------------

    def gd(self, building: Building, seed: int) -> dict:
        """The GD row: the general detector on the test quarter (kept)."""
        path = self.place(building, seed) / "GD.json"
        if not path.is_file():
            print(f"  {building.name} seed {seed}: GD on {len(building.test)} test images", flush=True)
            path.write_text(json.dumps(self.evaluate(self.general, building), indent=1))
        return json.loads(path.read_text())

    def row(self, building: Building, seed: int, order: str, share: int) -> dict:
        """One order's row at `share`: its selection, then its fine-tuning and evaluation (kept)."""
        path = self.place(building, seed) / f"{order}-QD{share}.json"
        if path.is_file():
            return json.loads(path.read_text())
        base, plus, _ = order.rpartition("+")
        if plus:  # the base row's captures, then its model's pseudo-labels of the rest
            labelled = self.row(building, seed, base, share)
            by_name = {Path(building.samples[i].image).name: i for i in building.pool}
            chosen = [by_name[name] for name in labelled["selection"]]
            fitted = self.fit(building, seed, chosen, teacher=labelled["fit"])
        else:
            chosen = (self.random_selection(building, share) if order == "random"
                      else self.active_selection(building, seed, share))
            fitted = self.fit(building, seed, chosen)
        result = {"dataset": building.name, "seed": seed, "order": order, "share": share,
                  "selection": [Path(building.samples[i].image).name for i in chosen], **fitted}
        path.write_text(json.dumps(result, indent=1))
        return result

    def random_selection(self, building: Building, share: int) -> list[int]:
        """The protocol's rows: quarters 1, 1-2, 1-3; QD15 the first of quarter 1's captures."""
        from models.rows import share_size
        from vocabulary import TRAINING_QUARTERS

        row = f"QD{share}"
        if row in TRAINING_QUARTERS:
            return [i for i in building.pool if building.quarter[i] in TRAINING_QUARTERS[row]]
        return building.pool[:share_size(share, len(building.pool))]

    def active_selection(self, building: Building, seed: int, share: int) -> list[int]:
        """The share below's captures plus those the latest model's ranking adds to complete it."""
        from app.active_order import rank, uncertainty_weight
        from models import Detector
        from models.rows import share_size

        below = [s for s in SHARES if s < share]
        if below:
            previous = self.row(building, seed, self.active, below[-1])
            by_name = {Path(building.samples[i].image).name: i for i in building.pool}
            labelled = [by_name[name] for name in previous["selection"]]
            model = Detector.load(self.root / building.name / f"seed{seed}" / f"fit-{previous['fit']}.pt")
            ranker = f"QD{below[-1]}"
        else:
            labelled, model, ranker = [], self.general, "GD"
        needed = share_size(share, len(building.pool)) - len(labelled)
        taken = set(labelled)
        pending = [i for i in building.pool if i not in taken]
        if needed >= len(pending):
            return labelled + pending
        candidates = self.candidates(model, building, pending)
        poses = [building.poses[i] for i in labelled if building.poses[i] is not None]
        weight = uncertainty_weight(len(labelled), len(building.pool)) if self.weight is None else self.weight
        picked = rank(candidates, poses, greedy=needed, weight=weight, coverage=self.coverage)[:needed]
        print(f"  {building.name} seed {seed}: {self.active} QD{share} adds {len(picked)} captures ranked by "
              f"the {ranker} model", flush=True)
        return labelled + picked

    def candidates(self, model, building: Building, pending: list[int]) -> list:
        """The pending captures as the ranking sees them: pose and the model's uncertainty."""
        from PIL import Image

        from app.active_order import Candidate, query_uncertainty
        from app.worker.settings import WorkerSettings
        from app.ui.suggestions import suggestions_from

        floor = WorkerSettings().prelabel_min_score
        model.to(self.args.device)
        out = []
        for start in range(0, len(pending), PREDICT_BATCH):
            chunk = pending[start:start + PREDICT_BATCH]
            pixels = [np.asarray(Image.open(building.samples[i].image).convert("RGB")) for i in chunk]
            for i, rgb, found in zip(chunk, pixels, model.predict_batch(pixels, floor)):
                kept = suggestions_from(found, rgb.shape[1], rgb.shape[0], None, floor)
                out.append(Candidate(i, building.poses[i], query_uncertainty(s.score for s in kept)))
        return out

    def fit(self, building: Building, seed: int, chosen: list[int], teacher: str | None = None) -> dict:
        """GD fine-tuned on `chosen` (given in the protocol's order, so equal sets give equal
        models) and scored on the test quarter; kept by the set, shared between orders. With
        `teacher` (a kept fit on the same captures), the other training captures are added as
        that model's pseudo-labels at the --pseudo settings: one round of the worker's
        self-training (models.self_training), the kept fit as its teacher."""
        from models import Detector
        from models.protocol import fine_tune
        from models.self_training import self_train

        ordered = sorted(chosen, key=building.pool.index)
        names = [Path(building.samples[i].image).name for i in ordered]
        recipe = self.recipe
        if teacher:
            recipe = recipe.with_(pseudo_share=self.args.pseudo_share, pseudo_min_score=self.args.pseudo_min_score,
                                  pseudo_statuses=self.args.pseudo_statuses,
                                  pseudo_student=self.args.student_from)
            names += [teacher, recipe.pseudo_share, recipe.pseudo_min_score]
            # What the rows before these settings had is left out, so that their fits keep their names.
            if not recipe.pseudo_statuses:
                names.append("doors")
            if recipe.pseudo_student == "teacher":
                names.append("from-teacher")
        key = hashlib.sha256(json.dumps(names).encode()).hexdigest()[:12]
        place = self.place(building, seed)
        scores, weights = place / f"fit-{key}.json", place / f"fit-{key}.pt"
        if not scores.is_file():
            started = time.monotonic()
            labelled = [building.samples[i] for i in ordered]
            print(f"  {building.name} seed {seed}: fine-tuning on {len(ordered)} captures ({recipe.epochs} epochs)"
                  + (f", self-trained by fit {teacher}" if teacher else ""), flush=True)
            if teacher:
                taken = set(chosen)
                rest = [building.samples[i] for i in building.pool if i not in taken]
                detector = self_train(self.general, labelled, rest, recipe.with_(pseudo_rounds=1), place / f"work-{key}",
                                      teacher=Detector.load(place / f"fit-{teacher}.pt").to(self.args.device),
                                      threads=self.args.threads, seed=seed, device=self.args.device)
            else:
                detector = fine_tune(self.general, labelled, recipe, place / f"work-{key}", threads=self.args.threads,
                                     seed=seed, device=self.args.device)
            minutes = (time.monotonic() - started) / 60
            detector.save(weights, {"train_images": len(ordered)})
            shutil.rmtree(place / f"work-{key}", ignore_errors=True)  # epoch checkpoints: the weights are kept
            extra = {k: detector.meta[k] for k in ("pseudo_images", "pseudo_boxes")} if teacher else {}
            scores.write_text(json.dumps({**self.evaluate(detector, building), "train_minutes": round(minutes, 2),
                                          **extra}, indent=1))
        return {"fit": key, "train_images": len(ordered), **json.loads(scores.read_text())}

    def evaluate(self, detector, building: Building) -> dict:
        from models.protocol import evaluate_on_test

        e = evaluate_on_test(detector, [building.samples[i] for i in building.test], threads=self.args.threads,
                             device=self.args.device)
        return {"test_images": e["images"], "gt": e["robot"]["gt"], "ap_paper": e["paper"]["ap"],
                "ap_standard": e["standard"]["ap"],
                **{k: e["robot"][k] for k in ("tp_pct", "fp_pct", "bfd_pct")}}


# --- the table ----------------------------------------------------------------------------------

def mean_ap(ap: dict) -> float | None:
    values = [v for v in ap.values() if v is not None]
    return float(np.mean(values)) if values else None


def spread(values) -> tuple[float | None, float | None]:
    values = [v for v in values if v is not None]
    return (float(np.mean(values)), float(np.std(values))) if values else (None, None)


def active_name(weight: float | None, coverage: str) -> str:
    """The rows' order name of an active ranking, by its settings, so that rows kept under one
    default stay named right when the default changes: "active-w0-nearest" for a fixed weight,
    "active-cover15-w0.5-nearest" for the app's (coverage alone for the first 15 %)."""
    from app.active_order import COVERAGE_FIRST_SHARE, UNCERTAINTY_WEIGHT

    if weight is None:
        return f"active-cover{COVERAGE_FIRST_SHARE}-w{UNCERTAINTY_WEIGHT:g}-{coverage}"
    return f"active-w{weight:g}-{coverage}"


def ranking(text: str) -> tuple[float, str]:
    """--ranking WEIGHT:COVERAGE, e.g. 0:facility."""
    from app.active_order import COVERAGES

    weight, _, coverage = text.partition(":")
    if coverage not in COVERAGES:
        raise argparse.ArgumentTypeError(f"{text!r}: write WEIGHT:COVERAGE, COVERAGE one of {', '.join(COVERAGES)}")
    return float(weight), coverage


def order_key(order: str) -> tuple[int, str]:
    return (ORDERS.index(order) if order in ORDERS else len(ORDERS), order)


def collect(root: Path) -> list[dict]:
    """Every kept row under `root` (one --work tag), the GD rows as share 0 of every order."""
    rows, gd = [], []
    for path in sorted(root.glob("*/seed*/*.json")):
        if path.name.startswith("fit-"):
            continue
        data = json.loads(path.read_text())
        if path.name == "GD.json":
            gd.append({**data, "dataset": path.parent.parent.name, "seed": int(path.parent.name[4:]),
                       "share": 0, "train_images": 0})
        else:
            rows.append({k: v for k, v in data.items() if k != "selection"})
    orders = {"random"} | {r["order"] for r in rows}
    return rows + [{**data, "order": order} for data in gd for order in sorted(orders, key=order_key)]


def summarise(rows: list[dict]) -> dict:
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault((r["dataset"], r["order"], r["share"]), []).append(r)
    summary = []
    for (dataset, order, share), found in sorted(groups.items(), key=lambda g: (g[0][0], order_key(g[0][1]), g[0][2])):
        entry = {"dataset": dataset, "order": order, "share": share, "row": "GD" if share == 0 else f"QD{share}",
                 "seeds": sorted(r["seed"] for r in found), "train_images": spread(r["train_images"] for r in found)[0]}
        for mode in ("paper", "standard"):
            for status in ("closed", "open"):
                entry[f"ap_{mode}_{status}"] = spread(r[f"ap_{mode}"][status] for r in found)
            entry[f"ap_{mode}_mean"] = spread(mean_ap(r[f"ap_{mode}"]) for r in found)
        for kind in ("tp_pct", "fp_pct", "bfd_pct"):
            entry[kind] = spread(r[kind] for r in found)
        summary.append(entry)
    targets = []
    for (dataset, order, share), found in sorted(groups.items(), key=lambda g: (g[0][0], order_key(g[0][1]))):
        target = groups.get((dataset, "random", 25))
        if order == "random" or share != 15 or not target:
            continue
        # Over the seeds both rows have, so that an easy or a hard seed counts on both sides.
        by_seed = [{r["seed"]: mean_ap(r["ap_paper"]) for r in rows} for rows in (found, target)]
        seeds = sorted(set(by_seed[0]) & set(by_seed[1]))
        if not seeds:
            continue
        active, random = (float(np.mean([values[k] for k in seeds])) for values in by_seed)
        targets.append({"dataset": dataset, "order": order, "seeds": seeds, "active_qd15": active,
                        "random_qd25": random, "reached": active >= random})
    return {"summary": summary, "target": targets}


def pct(pair) -> str:
    mean, std = pair
    return "--" if mean is None else f"{100 * mean:.0f}±{100 * std:.0f}"


def points(value: float | None) -> str:
    return "--" if value is None else f"{100 * value:.1f}"


def table_text(document: dict) -> str:
    lines = [f"{'dataset':12} {'order':20} {'row':5} {'images':>6} {'seeds':>5}  {'paper closed':>12} "
             f"{'open':>7} {'mean':>7}  {'std closed':>10} {'open':>7} {'mean':>7}  {'TP%':>6} {'FP%':>6} {'BFD%':>6}"]
    for s in document["summary"]:
        lines.append(f"{s['dataset']:12} {s['order']:20} {s['row']:5} {s['train_images'] or 0:>6.0f} "
                     f"{len(s['seeds']):>5}  {pct(s['ap_paper_closed']):>12} {pct(s['ap_paper_open']):>7} "
                     f"{pct(s['ap_paper_mean']):>7}  {pct(s['ap_standard_closed']):>10} "
                     f"{pct(s['ap_standard_open']):>7} {pct(s['ap_standard_mean']):>7}  "
                     + " ".join(f"{'--' if s[k][0] is None else f'{s[k][0]:.0f}':>6}"
                                for k in ("tp_pct", "fp_pct", "bfd_pct")))
    for t in document["target"]:
        lines.append(f"{t['dataset']}: {t['order']} QD15 {points(t['active_qd15'])} vs random QD25 "
                     f"{points(t['random_qd25'])} (AP %, mean of closed and open, paper mode, over seeds "
                     f"{', '.join(map(str, t['seeds']))}): "
                     f"{'reached' if t['reached'] else 'not reached'}")
    return "\n".join(lines)


def main(argv=None) -> int:
    from models.pseudo_labels import PSEUDO_STUDENTS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--general", required=True, help="the general detector checkpoint every row starts from")
    parser.add_argument("--dataset", nargs="+", default=list(DATASETS),
                        help=f"COCO folders, or the names {', '.join(DATASETS)} (default all three)")
    parser.add_argument("--order", nargs="+", choices=ORDERS, default=list(ORDERS))
    parser.add_argument("--share", nargs="+", type=int, choices=SHARES, default=list(SHARES))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--epochs", type=int, default=None, help="override the qualified recipe's epochs")
    parser.add_argument("--max-images", type=int, default=None, help="only each dataset's first N images (a check)")
    parser.add_argument("--ranking", type=ranking, default=None, metavar="WEIGHT:COVERAGE",
                        help="the active ranking's uncertainty weight and coverage (default the app's)")
    parser.add_argument("--pseudo", type=int, nargs="?", const=1, default=0, metavar="ROUNDS",
                        help="also each order with its model's pseudo-labels of the other training captures; "
                             "ROUNDS > 1: again with the self-trained model as the teacher (default 1)")
    parser.add_argument("--pseudo-share", type=float, default=None,
                        help="their share of every batch (default the recipe's)")
    parser.add_argument("--pseudo-min-score", type=float, default=None,
                        help="the score their boxes need (default the recipe's)")
    parser.add_argument("--pseudo-statuses", choices=("yes", "no"), default=None,
                        help="no: the pseudo boxes train 'a door', status from the labelled captures only "
                             "(default the recipe's pseudo_statuses)")
    parser.add_argument("--student-from", choices=PSEUDO_STUDENTS, default=None,
                        help="the weights each student starts from (default the recipe's pseudo_student)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--work", default=str(ROOT / "runs/active-order"))
    parser.add_argument("--out", default=None, help="the JSON results (default WORK/TAG/results.json)")
    parser.add_argument("--table-only", action="store_true", help="print and write what is kept; run nothing")
    args = parser.parse_args(argv)

    import torch

    from models import Detector
    from models.recipes import qualified_recipe

    from app.active_order import COVERAGE

    args.ranking = args.ranking or (None, COVERAGE)
    torch.set_num_threads(args.threads)
    general = Detector.load(args.general).to(args.device)
    recipe = qualified_recipe(general.config)
    if args.epochs is not None:
        recipe = recipe.with_(epochs=args.epochs)
    args.pseudo_share = recipe.pseudo_share if args.pseudo_share is None else args.pseudo_share
    if args.pseudo_min_score is None:
        args.pseudo_min_score = recipe.pseudo_min_score
    args.pseudo_statuses = recipe.pseudo_statuses if args.pseudo_statuses is None else args.pseudo_statuses == "yes"
    args.student_from = args.student_from or recipe.pseudo_student
    run = Run(args, general, recipe)
    started = time.monotonic()
    if not args.table_only:
        for name in args.dataset:
            folder = DATASETS.get(name, Path(name))
            label = name if name in DATASETS else Path(name).name
            for seed in args.seeds:
                building = load_building(label, Path(folder), seed, args.max_images)
                print(f"{label} seed {seed}: {len(building.test)} test, {len(building.pool)} training images",
                      flush=True)
                run.gd(building, seed)
                orders = [run.active if o == "active" else o for o in args.order]
                suffix = f"+pseudo{args.pseudo_share:g}@{args.pseudo_min_score:g}"
                suffix += "" if args.pseudo_statuses else "-doors"
                suffix += "" if args.student_from == "general" else "-fromteacher"
                orders = [o + suffix * rounds for o in orders for rounds in range(args.pseudo + 1)]
                for order in orders:
                    for share in sorted(args.share):
                        row = run.row(building, seed, order, share)
                        print(f"  {label} seed {seed} {order} QD{share}: {row['train_images']} images, AP paper "
                              f"{row['ap_paper']} standard {row['ap_standard']}", flush=True)
    document = {"general": str(args.general), "recipe": recipe.to_dict(), "max_images": args.max_images,
                "work": str(run.root), **summarise(collect(run.root)), "runs": collect(run.root)}
    out = Path(args.out) if args.out else run.root / "results.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(document, indent=1) + "\n")
    print(table_text(document))
    print(f"wrote {out} ({(time.monotonic() - started) / 60:.1f} min)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
