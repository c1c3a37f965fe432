"""Benchmark: models.metrics.evaluate against pycocotools' COCOeval on the same detections.

Run: .venv/bin/python -m bench.metrics [--images 150 1500 5000] [--repeat 5]
(pycocotools is a bench extra: `make bench` installs requirements-bench.lock.)

Both evaluators get the same random DETR-like output (10 detections per image, 0-4 doors, two
statuses) and score it at IoU 0.5 over all detections. What is compared, honestly:
- time: the best of `--repeat` runs of each, input conversion included (our dicts of tuples;
  pycocotools' loadRes + evaluate + accumulate), printed as the ratio ours / theirs;
- AP: ours in `standard` mode (Pascal VOC every-point) against COCOeval's 101-point
  interpolated AP at IoU 0.5. They are not the same number: besides the interpolation, COCOeval
  lets a detection fall back to the best *unmatched* door, where VOC (and the paper) make it an
  FP. The difference is printed, not hidden, with a middle column that applies COCO's 101-point
  interpolation to our own curve: what remains between it and COCO is the fallback alone.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time

import numpy as np

from bench._common import machine
from models import metrics

try:
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval
except ImportError:  # pragma: no cover - a bench extra
    sys.exit("bench.metrics needs pycocotools: run `make bench` (installs requirements-bench.lock)")


def random_case(images: int, seed: int = 0, queries: int = 10, width: int = 320, height: int = 240):
    """DETR-like output: `queries` detections per image, half of them near a door."""
    rng = np.random.default_rng(seed)
    ground_truth, predictions = {}, {}
    for image in range(images):
        doors = []
        for _ in range(rng.integers(0, 5)):
            w, h = rng.uniform(20, 120), rng.uniform(60, 200)
            x1, y1 = rng.uniform(0, width - w), rng.uniform(0, height - h)
            doors.append((x1, y1, x1 + w, y1 + h, int(rng.integers(2))))
        dets = []
        for q in range(queries):
            if doors and q % 2 == 0:
                x1, y1, x2, y2, label = doors[rng.integers(len(doors))]
                jitter = rng.normal(0, 8, 4)
                box = (x1 + jitter[0], y1 + jitter[1], x2 + jitter[2], y2 + jitter[3])
                box = (box[0], box[1], max(box[0] + 1, box[2]), max(box[1] + 1, box[3]))
                label = label if rng.random() < 0.8 else 1 - label
            else:
                w, h = rng.uniform(10, 120), rng.uniform(20, 200)
                x1, y1 = rng.uniform(0, width - w), rng.uniform(0, height - h)
                box, label = (x1, y1, x1 + w, y1 + h), int(rng.integers(2))
            dets.append(box + (label, float(rng.random())))
        ground_truth[image] = doors
        predictions[image] = dets
    return predictions, ground_truth


def coco_inputs(predictions, ground_truth):
    annotations = [
        {"id": k + 1, "image_id": image, "category_id": label, "bbox": [x1, y1, x2 - x1, y2 - y1],
         "area": (x2 - x1) * (y2 - y1), "iscrowd": 0}
        for k, (image, (x1, y1, x2, y2, label)) in enumerate(
            (image, door) for image, doors in ground_truth.items() for door in doors)
    ]
    dataset = {
        "images": [{"id": image, "width": 320, "height": 240} for image in ground_truth],
        "annotations": annotations,
        "categories": [{"id": 0, "name": "closed"}, {"id": 1, "name": "open"}],
    }
    results = [
        {"image_id": image, "category_id": label, "bbox": [x1, y1, x2 - x1, y2 - y1], "score": score}
        for image, dets in predictions.items() for (x1, y1, x2, y2, label, score) in dets
    ]
    return dataset, results


def run_coco(dataset, results) -> dict[str, float]:
    """COCOeval at IoU 0.5 only, every detection kept (maxDets above the 10 per image)."""
    with contextlib.redirect_stdout(io.StringIO()):
        gt = COCO()
        gt.dataset = dataset
        gt.createIndex()
        dt = gt.loadRes(results)
        evaluator = COCOeval(gt, dt, iouType="bbox")
        evaluator.params.iouThrs = np.array([0.5])
        evaluator.params.maxDets = [100]
        evaluator.params.areaRng = [[0, 1e10]]
        evaluator.params.areaRngLbl = ["all"]
        evaluator.evaluate()
        evaluator.accumulate()
    precision = evaluator.eval["precision"]  # [T, R, K, A, M]
    out = {}
    for k, name in enumerate(metrics.STATUSES):
        curve = precision[0, :, k, 0, 0]
        out[name] = float(curve[curve > -1].mean()) if (curve > -1).any() else float("nan")
    return out


def coco_interpolated(curve: dict[str, list[float]]) -> float:
    """COCOeval's 101-point AP computed on our curve: the precision envelope sampled at recall
    0, 0.01, ..., 1 (0 where the curve never reaches that recall), averaged."""
    recall, precision = np.asarray(curve["recall"]), np.asarray(curve["precision"])
    if recall.size == 0:
        return 0.0
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    at = np.searchsorted(recall, np.linspace(0, 1, 101), side="left")
    return float(np.where(at < recall.size, envelope[np.minimum(at, recall.size - 1)], 0.0).mean())


def best_time(fn, repeat: int) -> tuple[float, object]:
    best, value = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        value = fn()
        best = min(best, time.perf_counter() - start)
    return best, value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--images", type=int, nargs="+", default=[150, 1500, 5000])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print(f"machine: {machine(f'numpy {np.__version__}')}")
    print("IoU 0.5, 10 detections per image, best of", args.repeat, "runs")
    print(f"{'images':>7} {'dets':>6} {'ours std (s)':>12} {'ours paper (s)':>14} {'pycocotools (s)':>15} "
          f"{'ratio ours/theirs':>17}   AP closed/open: VOC ours | ours 101-pt | COCO 101-pt | VOC - COCO")
    for images in args.images:
        predictions, ground_truth = random_case(images)
        dataset, results = coco_inputs(predictions, ground_truth)
        ours_s, ours = best_time(lambda: metrics.evaluate(predictions, ground_truth, mode="standard"),
                                 args.repeat)
        paper_s, _ = best_time(lambda: metrics.evaluate(predictions, ground_truth, mode="paper"),
                               args.repeat)
        coco_s, coco = best_time(lambda: run_coco(dataset, results), args.repeat)
        ap = ours["ap"]
        # Our matching, COCO's interpolation: what is left against COCO is its fallback matching.
        ours101 = {name: coco_interpolated(curve) for name, curve in
                   metrics.curves(predictions, ground_truth, mode="standard").items()}
        diff = {name: ap[name] - coco[name] for name in metrics.STATUSES}
        print(
            f"{images:>7} {len(results):>6} {ours_s:>12.4f} {paper_s:>14.4f} {coco_s:>15.4f} "
            f"{ours_s / coco_s:>17.3f}   {ap['closed']:.4f}/{ap['open']:.4f} | "
            f"{ours101['closed']:.4f}/{ours101['open']:.4f} | {coco['closed']:.4f}/{coco['open']:.4f} | "
            f"{diff['closed']:+.4f}/{diff['open']:+.4f}"
        )


if __name__ == "__main__":
    main()
