"""Training, nanoGPT-style: one function, read top to bottom.

    detector = train(Detector.build("small"), samples, general_recipe("small"), workdir="run/")

Every epoch ends with `workdir/last.pt` (weights, optimizer, position, history); a run started
again with the same workdir resumes there. With held-out samples, `workdir/best.pt` also keeps
the weights of the epoch with the best held-out AP so far (`best_score`): a long run that starts
to overfit has not lost its best epoch. Randomness (shuffling, augmentation, dropout) is
drawn from (seed, epoch, step), so a resumed run equals an uninterrupted one.
"""
from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from models import checkpoint, metrics
from models.backbone import freeze_up_to_stride
from models.classes import STATUSES, UNKNOWN_STATUS
from models.config import DetrConfig, ModelError
from models.criterion import build_criterion
from models.data import Sample, augment, camera_effects, collate, normalise, random_crop, resize_to, target
from models.detector import Detector
from models.device import autocast, loader_workers, resolve_device, to_device
from models.feature_cache import FeatureCache, caches_features
from models.recipes import Recipe
from vocabulary import IOU, RHO_C


class Stop(Exception):
    """Raised by a progress callback to end training early (after saving)."""


@dataclass
class Progress:
    epoch: int            # 1-based epoch being trained
    epochs: int
    step: int             # optimizer steps done in the whole run
    steps: int            # optimizer steps of the whole run
    loss: float           # this step's weighted loss
    eta_s: float          # seconds left, from this run's average speed
    fraction: float       # step / steps
    lr: float = 0.0
    epoch_done: bool = False  # True once per epoch, after its checkpoint is saved
    val: dict | None = field(default=None)  # then: held-out "loss", "ap50", "ap50_paper"

    @property
    def last_step_of_epoch(self) -> bool:
        """A step report for an epoch's last step; its epoch_done report (checkpoint saved) follows."""
        return not self.epoch_done and self.step == self.epoch * (self.steps // self.epochs)


def lr_factor(recipe: Recipe, step: int, total: int) -> float:
    """Multiplier of the base learning rates at optimizer step `step` of `total`."""
    if recipe.warmup_steps and step < recipe.warmup_steps:
        return (step + 1) / recipe.warmup_steps
    if recipe.schedule == "constant":
        return 1.0
    if recipe.schedule == "step":
        return 0.1 if step >= recipe.lr_drop * total else 1.0
    if recipe.schedule == "cosine":
        progress = (step - recipe.warmup_steps) / max(1, total - recipe.warmup_steps)
        return recipe.min_lr_ratio + (1 - recipe.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))
    raise ModelError(f"unknown LR schedule {recipe.schedule!r}; use constant, cosine or step")


def make_batch(samples: list[Sample], recipe: Recipe, rng: np.random.Generator | None,
               config: DetrConfig) -> tuple[torch.Tensor, torch.Tensor, list[dict]]:
    """Load, resize to the config's input, augment (when rng is given), normalise as the config's
    backbone expects and pad -> x [B, 3, H, W], mask [B, H, W], targets."""
    images, targets = [], []
    for sample in samples:
        rgb, boxes = resize_to(sample.rgb(), sample.boxes, config.input_short, config.input_max)
        labels = sample.labels
        if rng is not None:
            rgb, boxes = augment(rgb, boxes, rng, recipe.scales, recipe.max_size, recipe.p_augment)
            # Each draw only when its switch is on, so recipes without them keep their randomness.
            if recipe.p_crop and rng.random() < recipe.p_crop:
                rgb, boxes, labels = random_crop(rgb, boxes, labels, rng, recipe.crop_min)
                rgb, boxes = resize_to(rgb, boxes, int(rng.choice(recipe.scales)), recipe.max_size)
            if recipe.p_camera and rng.random() < recipe.p_camera:
                rgb = camera_effects(rgb, rng)
        images.append(normalise(rgb, config.pixel_mean_std))
        targets.append(target(boxes, labels, rgb.shape[0], rgb.shape[1]))
    x, mask = collate(images)
    return x, mask, targets


class EpochBatches(torch.utils.data.Dataset):
    """Steps `first`.. of one epoch as ready batches, for a DataLoader whose worker processes
    prepare them while a GPU computes. Each batch's randomness comes from (seed, epoch, step),
    so which process makes it does not matter."""

    def __init__(self, pool: list[Sample], batches: list[np.ndarray], first: int, recipe: Recipe, seed: int,
                 epoch: int, config: DetrConfig):
        self.pool, self.batches, self.first = pool, batches, first
        self.recipe, self.seed, self.epoch, self.config = recipe, seed, epoch, config

    def __len__(self) -> int:
        return len(self.batches) - self.first

    def __getitem__(self, k: int):
        b = self.first + k
        rng = np.random.default_rng([self.seed, self.epoch, b])
        return make_batch([self.pool[i] for i in self.batches[b]], self.recipe, rng, self.config)


def epoch_inputs(pool: list[Sample], batches: list[np.ndarray], first: int, recipe: Recipe, seed: int, epoch: int,
                 config: DetrConfig, device: torch.device, cache: "FeatureCache | None"):
    """The epoch's batches from step `first` on, as (x, mask, targets): x the images [B, 3, H, W],
    or with a cache the backbone's features [B, C, h, w] (DETR.decode's input); the same views
    either way, drawn from (seed, epoch, step)."""
    if cache is not None:
        for b in range(first, len(batches)):
            yield cache.batch(batches[b], np.random.default_rng([seed, epoch, b]), device)
        return
    ready = EpochBatches(pool, batches, first, recipe, seed, epoch, config)
    yield from torch.utils.data.DataLoader(ready, batch_size=None, shuffle=False, num_workers=loader_workers(device),
                                           pin_memory=device.type == "cuda", persistent_workers=False)


@torch.no_grad()
def validate(detector: Detector, samples: list[Sample], criterion, batch_size: int) -> dict:
    """Held-out loss (final layer, group 0) and AP@0.5 in both modes ("ap50", "ap50_paper")."""
    model, cfg = detector.model.eval(), detector.config
    losses, predictions, truth = [], {}, {}
    for i in range(0, len(samples), batch_size):
        chunk = samples[i:i + batch_size]
        images = [s.rgb() for s in chunk]
        x, mask, targets = make_batch([Sample(im, s.boxes, s.labels) for im, s in zip(images, chunk)],
                                      None, None, cfg)
        device = detector.device
        with autocast(device):
            outputs = model(x.to(device), mask.to(device))
        outputs = {k: v.float() for k, v in outputs.items() if k in ("pred_logits", "pred_boxes")}
        losses.append(float(criterion(outputs, to_device(targets, device))["loss"]) * len(chunk))
        sizes = [im.shape[:2] for im in images]
        # Keyed by position: image ids repeat across folders.
        for k, (sample, found) in enumerate(zip(chunk, detector.detections(outputs, sizes)), start=i):
            predictions[k] = [(d.x1, d.y1, d.x2, d.y2, d.status, d.score) for d in found]
            truth[k] = [(*map(float, b), int(l)) for b, l in zip(sample.boxes, sample.labels)]
    result = {"loss": sum(losses) / max(1, len(samples))}
    for key, mode in (("ap50", "standard"), ("ap50_paper", "paper")):
        scores = metrics.evaluate(predictions, truth, mode=mode, iou=IOU, rho_c=RHO_C)
        result[key] = {k: (None if v is None else float(v)) for k, v in scores["ap"].items()}
    return result


def best_score(val: dict) -> float:
    """What `best.pt` keeps the maximum of: mean standard AP@0.5 over the statuses (a status
    with no held-out door counts 0)."""
    return float(np.mean([ap or 0.0 for ap in val["ap50"].values()]))


def train(detector: Detector, samples: list[Sample], recipe: Recipe, *, workdir: "str | Path",
          callback: Callable[[Progress], None] | None = None, threads: int | None = None, seed: int = 0,
          val_samples: "list[Sample] | dict[str, list[Sample]] | None" = None,
          mixed_samples: list[Sample] | None = None,
          device: "str | torch.device | None" = None) -> Detector:
    """Train `detector` in place on `samples` with `recipe`; returns it (in eval mode).

    mixed_samples: samples mixed into every batch at the recipe's `mixed_share` (real photos
    beside renders, pseudo-labelled captures beside labelled ones; their door boxes may lack a
    status); an epoch is still one pass over `samples`. val_samples: held-out
    samples scored after each epoch, or several named sets {name: samples}: each is a curve
    (history "val_sets"), the first is "val" and picks best.pt. device: where to train
    (models.device; default the CPU); the detector stays there afterwards."""
    if not samples:
        raise ModelError("no training samples; give at least one labelled image")
    previous_threads = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)  # leave the other cores to the UI and the server
    try:
        detector.to(resolve_device(device or "cpu"))
        return _train(detector, samples, recipe, Path(workdir), callback, seed, val_samples, mixed_samples)
    finally:
        torch.set_num_threads(previous_threads)


def samples_digest(samples: list[Sample], digest=None):
    """sha256 of a training set by content: each sample's image (the file's bytes, not its
    path, so the same images copied elsewhere are the same set), boxes and labels."""
    digest = digest or hashlib.sha256()
    for sample in samples:
        image = sample.image
        pixels = image.tobytes() if isinstance(image, np.ndarray) else Path(image).read_bytes()
        digest.update(hashlib.sha256(pixels).digest())
        digest.update(sample.boxes.tobytes())
        digest.update(sample.labels.tobytes())
    return digest


def run_fingerprint(model: torch.nn.Module, samples: list[Sample]) -> str:
    """sha256 of the starting weights and the training set (`samples_digest`): a workdir's
    checkpoint may only resume the run that wrote it."""
    digest = hashlib.sha256()
    for name, tensor in model.state_dict().items():
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return samples_digest(samples, digest).hexdigest()


def epoch_batches(n_samples: int, mixed_doors: "list[bool] | np.ndarray", recipe: Recipe, seed: int,
                  epoch: int, mixed_open: "list[bool] | np.ndarray | None" = None) -> list[np.ndarray]:
    """One epoch's batches, as indices into samples + mixed_samples.

    An epoch is one pass over the samples in a seeded order; with mixed-in samples
    (`mixed_doors`: whether each shows a door), each batch also takes `round(batch_size *
    mixed_share)` of them, drawn in their own seeded order (cycled: a small set is seen many
    times an epoch); with `mixed_empty_share` >= 0, that share of them from those without a
    door and the rest from those with one, and of those, with `mixed_open_share` >= 0, that share
    from those showing an open door (`mixed_open`: whether each does).
    """
    order = np.random.default_rng([seed, epoch]).permutation(n_samples)
    mixed_doors = np.asarray(mixed_doors, dtype=bool)
    n_mixed = len(mixed_doors)
    per_mixed = round(recipe.batch_size * recipe.mixed_share) if n_mixed else 0
    per_sample = recipe.batch_size - per_mixed
    steps = math.ceil(n_samples / per_sample)
    if per_mixed == 0:
        return [order[b * per_sample:(b + 1) * per_sample] for b in range(steps)]
    rng = np.random.default_rng([seed, epoch, 1])
    slots = steps * per_mixed

    def cycled(pool: np.ndarray, count: int) -> np.ndarray:
        rounds = math.ceil(count / max(1, len(pool)))
        return np.concatenate([rng.permutation(pool) for _ in range(rounds)])[:count] if rounds else pool[:0]

    groups = [np.flatnonzero(mixed_doors), np.flatnonzero(~mixed_doors)]
    opened = np.zeros(n_mixed, bool) if mixed_open is None else np.asarray(mixed_open, dtype=bool) & mixed_doors
    door_groups = [np.flatnonzero(opened), np.flatnonzero(mixed_doors & ~opened)]

    def with_doors(count: int) -> np.ndarray:
        if recipe.mixed_open_share < 0 or not all(len(g) for g in door_groups):
            return cycled(groups[0], count)
        drawn, is_open = np.empty(count, dtype=np.int64), rng.random(count) < recipe.mixed_open_share
        drawn[is_open], drawn[~is_open] = cycled(door_groups[0], int(is_open.sum())), cycled(door_groups[1], int((~is_open).sum()))
        return drawn

    if recipe.mixed_empty_share < 0 or not all(len(g) for g in groups):
        mixed = cycled(np.arange(n_mixed), slots)
    else:
        empty = rng.random(slots) < recipe.mixed_empty_share
        mixed = np.empty(slots, dtype=np.int64)
        mixed[~empty], mixed[empty] = with_doors(int((~empty).sum())), cycled(groups[1], int(empty.sum()))
    mixed = n_samples + mixed
    return [np.concatenate([order[b * per_sample:(b + 1) * per_sample], mixed[b * per_mixed:(b + 1) * per_mixed]])
            for b in range(steps)]


def _train(detector, samples, recipe, workdir, callback, seed, val_samples, mixed_samples):
    model, cfg, device = detector.model, detector.config, detector.device
    mixed_samples = list(mixed_samples or [])
    if not recipe.mixed_statuses:
        mixed_samples = [Sample(s.image, s.boxes, np.full(len(s.labels), UNKNOWN_STATUS), s.image_id)
                         for s in mixed_samples]
    if mixed_samples and recipe.mixed_share == 0:
        raise ModelError(f"recipe {recipe.name} trains on its samples alone (mixed_share 0), but mixed-in samples "
                         "were given; drop them (--real) or pick a recipe with a mixed_share")
    if mixed_samples and not 0 < round(recipe.batch_size * recipe.mixed_share) < recipe.batch_size:
        raise ModelError(f"recipe {recipe.name} gives mixed-in samples {recipe.mixed_share:.2f} of a batch of "
                         f"{recipe.batch_size}, which is no image or every image; set mixed_share so that "
                         "they take part of each batch")
    start = run_fingerprint(model, samples + mixed_samples)
    pool = samples + mixed_samples
    freeze_up_to_stride(model.backbone[0], recipe.frozen_stride)
    criterion = build_criterion(
        cfg.num_classes, cfg.num_queries, eos_coef=recipe.eos_coef, cost_class=recipe.cost_class,
        cost_bbox=recipe.cost_bbox, cost_giou=recipe.cost_giou, weight_ce=recipe.weight_ce,
        weight_bbox=recipe.weight_bbox, weight_giou=recipe.weight_giou, aux_loss=recipe.aux_loss).to(device)
    backbone = [p for n, p in model.named_parameters() if n.startswith("backbone.") and p.requires_grad]
    rest = [p for n, p in model.named_parameters() if not n.startswith("backbone.") and p.requires_grad]
    groups = [{"params": rest, "lr": recipe.lr}, {"params": backbone, "lr": recipe.lr_backbone}]
    optimizer = torch.optim.AdamW(groups, lr=recipe.lr, weight_decay=recipe.weight_decay)

    mixed_doors = [len(s.labels) > 0 for s in mixed_samples]
    mixed_open = [bool((np.asarray(s.labels) == STATUSES.index("open")).any()) for s in mixed_samples]
    steps_per_epoch = len(epoch_batches(len(samples), mixed_doors, recipe, seed, 0, mixed_open))
    total_steps = steps_per_epoch * recipe.epochs
    epoch, done_in_epoch, history, epoch_losses = 0, 0, [], []
    best = None  # {"epoch", "score"} of workdir/best.pt

    # Resume from the last checkpoint of this workdir (same recipe and config only).
    last = workdir / "last.pt"
    if last.exists():
        state = checkpoint.load_file(last)
        run = state.get("train", {})
        if run.get("recipe") != recipe.to_dict() or state["config"] != cfg.to_dict() or run.get("seed") != seed:
            raise ModelError(f"{last} belongs to another run (recipe, config or seed differ); "
                             "use a fresh --workdir or delete it")
        if run.get("start", start) != start:  # checkpoints from before the fingerprint resume as they did
            raise ModelError(f"{last} belongs to another run (it started from other weights or trained on "
                             "other images); use a fresh --workdir or delete it")
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(run["optimizer"])
        epoch, done_in_epoch, history = run["epoch"], run["step_in_epoch"], run["history"]
        best = run.get("best")
        epoch_losses = list(run.get("epoch_losses", []))  # the stopped epoch's steps so far

    def save() -> None:
        train_state = {"optimizer": optimizer.state_dict(), "epoch": epoch, "step_in_epoch": done_in_epoch,
                       "history": history, "recipe": recipe.to_dict(), "seed": seed, "start": start,
                       "epoch_losses": epoch_losses, "best": best}
        checkpoint.save_file(last, checkpoint.checkpoint_payload(
            model.state_dict(), cfg.to_dict(), detector.meta, train_state))

    # A backbone that does not train gives each view of an image the same features every epoch.
    cache = FeatureCache(model, pool, cfg, recipe) if caches_features(model, recipe) else None
    # eta stays defined when a run resumes right at an epoch's end (a stop on its last step).
    started, steps_this_run, eta = time.monotonic(), 0, 0.0
    while epoch < recipe.epochs:
        batches = epoch_batches(len(samples), mixed_doors, recipe, seed, epoch, mixed_open)
        model.train()
        inputs = epoch_inputs(pool, batches, done_in_epoch, recipe, seed, epoch, cfg, device, cache)
        for b, (x, mask, targets) in enumerate(inputs, start=done_in_epoch):
            step = epoch * steps_per_epoch + b
            torch.manual_seed(hash((seed, epoch, b)) % (2 ** 31))  # dropout, reproducible on resume
            x, mask = x.to(device, non_blocking=True), mask.to(device, non_blocking=True)
            targets = to_device(targets, device)

            factor = lr_factor(recipe, step, total_steps)
            for group, base in zip(optimizer.param_groups, (recipe.lr, recipe.lr_backbone)):
                group["lr"] = base * factor
            with autocast(device):
                outputs = model(x, mask) if cache is None else model.decode(x, mask)
            # The losses and the matching in float32, whatever precision the forward pass ran in.
            losses = criterion(_float(outputs), targets)
            optimizer.zero_grad(set_to_none=True)
            losses["loss"].backward()
            if recipe.clip_max_norm > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), recipe.clip_max_norm)
            optimizer.step()

            loss = losses["loss"].item()
            epoch_losses.append(loss)
            done_in_epoch, steps_this_run = b + 1, steps_this_run + 1
            elapsed = time.monotonic() - started
            eta = elapsed / steps_this_run * (total_steps - step - 1)
            if callback is not None:
                try:
                    callback(Progress(epoch + 1, recipe.epochs, step + 1, total_steps, loss, eta,
                                      (step + 1) / total_steps, recipe.lr * factor))
                except Stop:
                    save()
                    return detector_eval(detector)

        record = {"epoch": epoch + 1, "loss": float(np.mean(epoch_losses)) if epoch_losses else None,
                  "seconds": round(time.monotonic() - started, 1)}
        if val_samples:
            sets = val_samples if isinstance(val_samples, dict) else {"val": val_samples}
            scores = {name: validate(detector, held, criterion, recipe.batch_size) for name, held in sets.items()}
            record["val"] = next(iter(scores.values()))
            if len(scores) > 1:
                record["val_sets"] = scores
        history.append(record)
        epoch, done_in_epoch, epoch_losses = epoch + 1, 0, []
        score = best_score(record["val"]) if val_samples else None
        if score is not None and (best is None or score > best["score"]):
            best = {"epoch": epoch, "score": score}
            checkpoint.save_file(workdir / "best.pt", checkpoint.checkpoint_payload(
                model.state_dict(), cfg.to_dict(), {**detector.meta, "best": {**best, "val": record["val"]}}))
        save()
        with open(workdir / "history.jsonl", "a") as log:
            log.write(json.dumps(record) + "\n")
        if callback is not None:
            try:
                callback(Progress(epoch, recipe.epochs, epoch * steps_per_epoch, total_steps, record["loss"] or 0.0,
                                  0.0 if epoch == recipe.epochs else eta, epoch / recipe.epochs,
                                  recipe.lr, True, record.get("val")))
            except Stop:
                return detector_eval(detector)
    detector.meta.update({"recipe": recipe.to_dict(), "seed": seed, "history": history,
                          "train_images": len(samples), "mixed_images": len(mixed_samples),
                          **({"best": best} if best else {})})
    return detector_eval(detector)


def _float(outputs):
    if isinstance(outputs, dict):
        return {k: _float(v) for k, v in outputs.items()}
    if isinstance(outputs, list):
        return [_float(v) for v in outputs]
    return outputs.float() if torch.is_tensor(outputs) and outputs.is_floating_point() else outputs


def detector_eval(detector: Detector) -> Detector:
    detector.model.eval()
    return detector
