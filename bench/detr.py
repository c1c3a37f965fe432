"""Benchmark: our DETR against HuggingFace `transformers`' DetrForObjectDetection, same machine, same run.

    .venv/bin/python -m bench.detr [--repeats N] [--threads T] [--qd-epochs E] [--device DEVICE]

On a GPU (`--device cuda`) every timing waits for the GPU to finish (torch.cuda.synchronize),
and both models run in float32 so the ratio compares like with like.

1. `r50` (the paper's configuration) vs `DetrForObjectDetection` built with the same numbers
   (ResNet-50 bottleneck backbone with frozen BN, layer2-4 trained, d 256, 6+6 layers, 8 heads,
   FFN 2048, dropout 0.1 everywhere as in the official DETR, 10 queries, 2 classes + no-object,
   no auxiliary loss; random weights, nothing downloaded):
   a training step (forward, Hungarian-matched loss, backward, AdamW step) and an inference,
   batch 1, 320x240, CPU. Measurements alternate ours/theirs so host noise hits both alike;
   medians are reported and the ratio ours/theirs (target <= 1.0).
2. `small` inference images/s (batch 1, 320x240), as `Detector.predict` runs it.
3. Time to fine-tune one quarter (150 images of 320x240) with the small QD recipe, measured
   over --qd-epochs epochs and extrapolated to the recipe's 40 (said so in the output).
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import numpy as np
import torch

from bench._common import machine
from models import Detector, Sample
from models.backbone import freeze_up_to_stride
from models.criterion import build_criterion
from models.device import resolve_device
from models.recipes import qualified_recipe
from models.train import train


def hf_detr():
    from transformers import DetrConfig, DetrForObjectDetection, ResNetConfig

    backbone = ResNetConfig(depths=[3, 4, 6, 3], hidden_sizes=[256, 512, 1024, 2048], layer_type="bottleneck",
                            out_features=["stage4"], downsample_in_bottleneck=False)
    config = DetrConfig(backbone_config=backbone, num_labels=2, num_queries=10, d_model=256, encoder_layers=6,
                        decoder_layers=6, encoder_attention_heads=8, decoder_attention_heads=8,
                        encoder_ffn_dim=2048, decoder_ffn_dim=2048, dropout=0.1, attention_dropout=0.1,
                        activation_dropout=0.1, auxiliary_loss=False, eos_coefficient=0.1, class_cost=1,
                        bbox_cost=5, giou_cost=2)
    model = DetrForObjectDetection(config)
    # transformers means to train stages 1-3 (layer2-4) as DETR does, but its name test
    # ("stage.1" in "...stages.1...") never matches its own ResNet, so the whole backbone stays
    # frozen; train those stages, so both sides do the paper's work (conv1 + layer1 frozen).
    for name, parameter in model.model.backbone.named_parameters():
        if any(f"stages.{i}." in name for i in (1, 2, 3)):
            parameter.requires_grad_(True)
    return model


def count(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


DEVICE = torch.device("cpu")   # set by --device


def timed(fn) -> float:
    if DEVICE.type == "cuda":
        torch.cuda.synchronize(DEVICE)
    start = time.perf_counter()
    fn()
    if DEVICE.type == "cuda":
        torch.cuda.synchronize(DEVICE)
    return time.perf_counter() - start


def compare(repeats: int) -> None:
    torch.manual_seed(0)
    ours = Detector.build("r50").model.to(DEVICE)
    freeze_up_to_stride(ours.backbone[0], 4)  # transformers' DETR freezes its ResNet stem and stage 1 alike
    theirs = hf_detr().to(DEVICE)
    x = torch.randn(1, 3, 240, 320, device=DEVICE)
    boxes = torch.tensor([[0.3, 0.55, 0.12, 0.5], [0.7, 0.55, 0.12, 0.5]], device=DEVICE)
    labels = torch.tensor([0, 1], device=DEVICE)
    criterion = build_criterion(2, 10).to(DEVICE)
    opt_ours = torch.optim.AdamW([p for p in ours.parameters() if p.requires_grad], lr=1e-5, weight_decay=1e-4)
    opt_theirs = torch.optim.AdamW([p for p in theirs.parameters() if p.requires_grad], lr=1e-5, weight_decay=1e-4)

    def train_ours():
        loss = criterion(ours(x), [{"boxes": boxes, "labels": labels}])["loss"]
        opt_ours.zero_grad()
        loss.backward()
        opt_ours.step()

    def train_theirs():
        loss = theirs(pixel_values=x, labels=[{"class_labels": labels, "boxes": boxes}]).loss
        opt_theirs.zero_grad()
        loss.backward()
        opt_theirs.step()

    def infer_ours():
        with torch.no_grad():
            ours(x)

    def infer_theirs():
        with torch.no_grad():
            theirs(pixel_values=x)

    print(f"parameters: ours r50 {count(ours) / 1e6:.2f} M, transformers {count(theirs) / 1e6:.2f} M")
    for name, mine, peer, mode in (("training step", train_ours, train_theirs, "train"),
                                   ("inference", infer_ours, infer_theirs, "eval")):
        ours.train(mode == "train")
        theirs.train(mode == "train")
        mine(), peer()  # warm-up
        a, b = [], []
        for _ in range(repeats):
            a.append(timed(mine))
            b.append(timed(peer))
        ma, mb = statistics.median(a), statistics.median(b)
        print(f"r50 {name}, batch 1, 320x240: ours {ma * 1000:.0f} ms, transformers {mb * 1000:.0f} ms, "
              f"ratio ours/theirs {ma / mb:.2f} (median of {repeats})")


def small_inference(repeats: int) -> None:
    detector = Detector.build("small").to(DEVICE)
    rgb = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    detector.predict(rgb)
    times = [timed(lambda: detector.predict(rgb)) for _ in range(repeats * 3)]
    t = statistics.median(times)
    print(f"small ({count(detector.model) / 1e6:.2f} M parameters) inference, batch 1, 320x240: "
          f"{1 / t:.1f} images/s ({t * 1000:.1f} ms, median of {len(times)})")


def quarter(n: int = 150) -> list[Sample]:
    rng = np.random.default_rng(0)
    samples = []
    for i in range(n):
        image = np.full((240, 320, 3), rng.integers(90, 220), np.uint8)
        x = int(rng.integers(0, 260))
        image[60:220, x:x + 50] = (40, 40, 40)
        samples.append(Sample(image, [[x, 60, x + 50, 220]], [int(rng.integers(0, 2))], i))
    return samples


def qd_time(epochs: int) -> None:
    recipe = qualified_recipe("small")
    samples = quarter()
    detector = Detector.build("small")
    with tempfile.TemporaryDirectory() as workdir:
        seconds = timed(lambda: train(detector, samples, recipe.with_(epochs=epochs), workdir=workdir, device=DEVICE))
    full = seconds / epochs * recipe.epochs
    print(f"small QD fine-tune of 150 images ({recipe.name}, batch {recipe.batch_size}): {seconds:.0f} s for "
          f"{epochs} epochs measured, {full / 60:.1f} min for the recipe's {recipe.epochs} epochs extrapolated "
          f"(target <= 10 min)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--qd-epochs", type=int, default=2)
    parser.add_argument("--device", default="cpu", help="cpu (default), cuda, cuda:N, mps or auto")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    global DEVICE
    DEVICE = resolve_device(args.device)
    gpu = f", {torch.cuda.get_device_name(DEVICE)}" if DEVICE.type == "cuda" else ""
    print(f"machine: {machine(f'torch {torch.__version__} with {torch.get_num_threads()} threads, device {DEVICE}{gpu}')}")
    compare(args.repeats)
    small_inference(args.repeats)
    qd_time(args.qd_epochs)


if __name__ == "__main__":
    main()
