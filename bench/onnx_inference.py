"""Benchmark: the exported ONNX file under ONNX Runtime against the checkpoint under torch,
same images, same machine, same run.

    .venv/bin/python -m bench.onnx_inference [--model CKPT] [--images 200] [--threads 1 2] [--frame 640x480]

The detector (default: the shipped general detector) is exported with `models.export`, then
both predict on the same camera-like JPEGs (`--frame`, default 320x240) one at a time, as a robot would (decode,
resize, network, postprocess), alternating in blocks so host noise hits both alike. Printed:
images/s of each per thread count, the ratio ONNX Runtime / torch, and the machine.
"""
from __future__ import annotations

import argparse
import io
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime
import torch
from PIL import Image

from bench._common import jpegs, machine
from models import Detector
from models.export import OnnxDetector, export_onnx
from models.weights import shipped_general_path

BLOCK = 20   # images per timed block, alternating torch and ONNX Runtime


def rate(predict, images: list[np.ndarray]) -> float:
    started = time.perf_counter()
    for rgb in images:
        predict(rgb)
    return len(images) / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--model", default=None, help="checkpoint (default: the shipped general detector)")
    parser.add_argument("--images", type=int, default=200)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--frame", default="320x240", metavar="WxH",
                        help="the camera frames' size (default 320x240; a robot's 640x480 is resized by both alike)")
    args = parser.parse_args()
    frame = tuple(int(v) for v in args.frame.lower().split("x"))
    model = Path(args.model) if args.model else shipped_general_path()
    detector = Detector.load(model)
    images = [np.asarray(Image.open(io.BytesIO(data)).convert("RGB")) for data in jpegs(args.images, seed=3, size=frame)]
    with tempfile.TemporaryDirectory() as tmp:
        info = export_onnx(detector, Path(tmp) / "model.onnx", check_images=images[:4])
        print(f"{model.name} exported; ONNX Runtime vs torch max |diff| logits {info['max_abs_logits']:.1e}, "
              f"boxes {info['max_abs_boxes']:.1e}")
        for threads in args.threads:
            torch.set_num_threads(threads)
            options = onnxruntime.SessionOptions()
            options.intra_op_num_threads = threads
            runtime = OnnxDetector(Path(tmp) / "model.onnx")
            runtime.session = onnxruntime.InferenceSession(str(runtime.path), options,
                                                           providers=["CPUExecutionProvider"])
            rate(runtime.predict, images[:5])   # warm both up
            rate(detector.predict, images[:5])
            ours, theirs = [], []
            for start in range(0, len(images), BLOCK):
                block = images[start:start + BLOCK]
                theirs.append(rate(detector.predict, block))
                ours.append(rate(runtime.predict, block))
            torch_rate, onnx_rate = float(np.median(theirs)), float(np.median(ours))
            print(f"{threads} thread(s): torch {torch_rate:.1f} images/s, ONNX Runtime {onnx_rate:.1f} images/s, "
                  f"ratio ONNX Runtime / torch {onnx_rate / torch_rate:.2f}")
    print(f"machine: {machine(f'torch {torch.__version__}, onnxruntime {onnxruntime.__version__}, {len(images)} images of {args.frame}')}")


if __name__ == "__main__":
    main()
