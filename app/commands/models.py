"""Model commands: train-general and predict (evaluate and qualify: app/commands/qualify.py).

Handlers turn command-line arguments into calls of `models` and print through `app.cli.emit`;
bad input raises `UsageError` / `ModelError`, which the CLI reports in one line (exit 2).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

# coco_folders and recipe_with stay importable from here: scripts import them from this module.
from app.commands.options import add_device_option, recipe_with
from app.datasets import coco_folders, coco_samples
from app.errors import UsageError



def register(subparsers, common: argparse.ArgumentParser) -> None:
    train = subparsers.add_parser("train-general", parents=[common],
                                  help="train a general detector on COCO folders (doorqual simulate output)")
    train.add_argument("--dataset", nargs="+", required=True, metavar="DIR",
                       help="COCO folders, or folders of them (building_NN/annotations.json)")
    train.add_argument("--out", required=True, metavar="CKPT", help="where to write the trained checkpoint")
    train.add_argument("--config", default=None, metavar="NAME",
                       help="model configuration for a fresh model: a name in models.config.CONFIGS (default small)")
    train.add_argument("--init", metavar="CKPT", help="start from our checkpoint or the official DETR .pth")
    train.add_argument("--transformer-from", metavar="CKPT", default=None,
                       help="start the transformer, queries and heads from this checkpoint's (same sizes; its "
                            "backbone is not used): a new backbone under a decoder that already finds doors")
    train.add_argument("--input", metavar="SHORTxLONGEST", default=None,
                       help="the detector's input: shorter image side and longest side in pixels, e.g. "
                            "288x384 (default: the config's, or the --init checkpoint's)")
    train.add_argument("--epochs", type=int, help="override the recipe's number of epochs")
    train.add_argument("--recipe", metavar="NAME|JSON", default=None,
                       help='a recipe by name (e.g. small-gd-real-finetune, after --init and with --real) or '
                            'fields to override, e.g. \'{"mixed_share": 0.25, "lr": 1e-4}\' (models/recipes.py)')
    train.add_argument("--real", nargs="*", default=[], metavar="DIR",
                       help="COCO folders of real photos (door boxes may have no status: category 'door'), "
                            "mixed into every batch at the recipe's mixed_share (doorqual prepare-real writes one)")
    train.add_argument("--val", nargs="*", default=[], metavar="DIR",
                       help="held-out COCO folders, each its own curve (loss, AP per epoch); the first picks best.pt")
    train.add_argument("--keep", choices=["last", "best"], default="last",
                       help="write the last epoch's weights (default), or with --val the epoch with the "
                            "best held-out AP (then --val is no longer an unseen test)")
    train.add_argument("--workdir", metavar="DIR", help="epoch checkpoints and resume (default CKPT.work/)")
    train.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    train.add_argument("--seed", type=int, default=0)
    add_device_option(train)
    train.set_defaults(func=train_general)

    predict = subparsers.add_parser("predict", parents=[common], help="detect doors in images")
    predict.add_argument("images", nargs="+", metavar="IMAGE")
    predict.add_argument("--model", metavar="CKPT",
                         help="checkpoint, or an ONNX file from export-model (default: the shipped general detector)")
    predict.add_argument("--min-score", type=float, default=0.5, help="hide detections below this score")
    add_device_option(predict)
    predict.set_defaults(func=predict_images)

    export = subparsers.add_parser("export-model", parents=[common],
                                   help="write a detector as a file a robot runs (ONNX), checked against torch")
    export.add_argument("--model", required=True, metavar="CKPT", help="our checkpoint (a GD or a QD)")
    export.add_argument("--format", choices=["onnx"], default="onnx")
    export.add_argument("--out", metavar="FILE", help="where to write it (default: CKPT with .onnx)")
    export.add_argument("--check", nargs="*", default=[], metavar="IMAGE",
                        help="images to compare ONNX Runtime with torch on (default: a few seeded noise images)")
    export.set_defaults(func=export_model)


def input_size(text: str) -> tuple[int, int]:
    """--input SHORTxLONGEST, e.g. 288x384."""
    short, _, longest = text.lower().partition("x")
    if not (short.isdigit() and longest.isdigit()) or not 32 <= int(short) <= int(longest):
        raise UsageError(f"--input {text!r}: write SHORTxLONGEST in pixels, the shorter side at least 32 "
                         "and at most the longest, e.g. 288x384")
    return int(short), int(longest)


def initial_detector(args):
    from models import Detector

    detector = Detector.build(args.config or "small", seed=args.seed) if not args.init else loaded_detector(args)
    if args.transformer_from:
        if not Path(args.transformer_from).is_file():
            raise UsageError(f"--transformer-from {args.transformer_from} does not exist; give a checkpoint "
                             "written by doorqual train-general")
        detector.take_transformer(Detector.load(args.transformer_from), Path(args.transformer_from).name)
    if args.input:  # the input size is pre-processing only: any weights take it
        short, longest = input_size(args.input)
        detector.model.config = detector.config.with_(input_short=short, input_max=longest)
    return detector


def loaded_detector(args):
    from models import Detector, ModelError

    try:
        detector = Detector.load(args.init)
    except ModelError as error:
        if "official DETR" not in str(error):
            raise
        detector = Detector.from_official(args.init)
    if args.config and args.config != detector.config.name:
        raise UsageError(f"--init {args.init} is a {detector.config.name} model but --config is {args.config}; "
                         "drop --config or pick a matching checkpoint")
    return detector


def train_general(args) -> int:
    from app.cli import emit
    from models import Detector
    from models.recipes import general_recipe
    from models.train import train

    if args.epochs is not None and args.epochs < 1:
        raise UsageError(f"--epochs must be at least 1, got {args.epochs}")
    if args.threads is not None and args.threads < 1:
        raise UsageError(f"--threads must be at least 1, got {args.threads}")
    if args.keep == "best" and not args.val:
        raise UsageError("--keep best picks the epoch by its held-out AP: give the held-out buildings with --val")
    samples = coco_samples(args.dataset)
    real = coco_samples(args.real) if args.real else None
    # Each --val folder is its own curve; the first one picks best.pt.
    val = {str(folder): coco_samples([str(folder)]) for folder in coco_folders(args.val)} if args.val else None
    detector = initial_detector(args)
    recipe = general_recipe(detector.config)
    if args.recipe:
        recipe = recipe_with(recipe, args.recipe)
    if args.epochs:
        recipe = recipe.with_(epochs=args.epochs)
    out = Path(args.out)
    workdir = Path(args.workdir) if args.workdir else out.with_name(out.name + ".work")
    started = time.monotonic()

    def report(p) -> None:
        if p.epoch_done or p.step % 50 == 0:
            val = f" val {p.val}" if p.val else ""
            sys.stderr.write(f"epoch {p.epoch}/{p.epochs} step {p.step}/{p.steps} loss {p.loss:.3f} "
                             f"eta {p.eta_s / 60:.1f} min{val}\n")

    detector = train(detector, samples, recipe, workdir=workdir, callback=report, threads=args.threads,
                     device=args.device,
                     seed=args.seed, val_samples=val, mixed_samples=real)
    seconds = time.monotonic() - started
    history, best = detector.meta.get("history", []), detector.meta.get("best")
    kept = f"epoch {recipe.epochs}"
    if args.keep == "best":  # the weights of best.pt, with the whole run's meta
        detector.model.load_state_dict(Detector.load(workdir / "best.pt").model.state_dict())
        kept = f"epoch {best['epoch']} (best held-out AP, mean {best['score']:.3f})"
    detector.save(out, {"kind": "general", "datasets": [str(p) for p in coco_folders(args.dataset)],
                        "real": [str(p) for p in coco_folders(args.real)] if args.real else [],
                        "train_seconds": round(seconds, 1), "kept": args.keep})
    document = {"out": str(out), "config": detector.config.name, "recipe": recipe.to_dict(),
                "images": len(samples), "real_images": len(real or []), "epochs": recipe.epochs, "seconds": round(seconds, 1),
                "final_loss": history[-1]["loss"] if history else None, "history": history,
                "kept": args.keep, "best": best}
    emit(args, document, f"trained {detector.config.name} on {len(samples)} images for {recipe.epochs} epochs "
                         f"in {seconds / 60:.1f} min -> {out} (weights of {kept})")
    return 0


def predict_images(args) -> int:
    from app.cli import emit
    from models import Detector
    from models.classes import STATUSES
    from models.data import read_rgb
    from models.export import OnnxDetector
    from models.weights import shipped_general_path

    model_path = Path(args.model) if args.model else shipped_general_path()
    if model_path.suffix.lower() == ".onnx":
        detector = OnnxDetector(model_path)
    else:
        detector = Detector.load(model_path).to(args.device)
    images = []
    for path in args.images:
        rgb = read_rgb(path)
        found = detector.predict(rgb, min_score=args.min_score)
        images.append({"image": path, "width": rgb.shape[1], "height": rgb.shape[0], "detections": [
            {**d.to_dict(), "status": STATUSES[d.status], "label": d.status} for d in found]})
    lines = [f"{im['image']}: {d['status']} {d['score']:.2f} at ({d['x1']:.0f}, {d['y1']:.0f}, "
             f"{d['x2']:.0f}, {d['y2']:.0f})" for im in images for d in im["detections"]]
    lines += [f"{im['image']}: no door above {args.min_score}" for im in images if not im["detections"]]
    emit(args, {"model": str(model_path), "min_score": args.min_score, "images": images}, "\n".join(lines))
    return 0


def export_model(args) -> int:
    from app.cli import emit
    from models import Detector
    from models.data import read_rgb
    from models.export import export_onnx

    model = Path(args.model)
    out = Path(args.out) if args.out else model.with_suffix(".onnx")
    if out.resolve() == model.resolve():
        raise UsageError(f"--out {out} is the checkpoint itself; name another file")
    images = [read_rgb(path) for path in args.check]
    info = export_onnx(Detector.load(model), out, check_images=images, source=model.name)
    checked = f"{len(args.check)} given image(s)" if args.check else f"{info['images_checked']} seeded noise images"
    emit(args, info, f"wrote {out}: ONNX Runtime equals torch on {checked} (max |diff| logits "
                     f"{info['max_abs_logits']:.1e}, boxes {info['max_abs_boxes']:.1e}); run it with "
                     f"`doorqual predict --model {out} IMAGE...`")
    return 0
