"""The shipped general detector at larger inputs than it was trained at, no training: the real
validation photos and building 09, AP@0.5 closed / open, standard and paper mode.

    .venv/bin/python docs/general-detector/2026-12-21-mnv2-oid/larger-input/shipped_at_other_inputs.py
"""
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[4]))

from models import Detector  # noqa: E402
from models.data import load_coco_folder  # noqa: E402
from models.evaluation import evaluate_detector  # noqa: E402

SETS = {"real": "datasets/real/val", "b09": "datasets/sim-base/building_09"}
INPUTS = [(240, 320), (288, 384), (336, 448), (384, 512)]


def pair(ap: dict) -> dict:
    return {k: None if v is None else round(v, 3) for k, v in ap.items()}


samples = {name: load_coco_folder(folder) for name, folder in SETS.items()}
for short, longest in INPUTS:
    detector = Detector.load("models/weights/general-mnv2-oid.pt")
    detector.model.config = detector.config.with_(input_short=short, input_max=longest)
    for name, chosen in samples.items():
        started = time.monotonic()
        report = evaluate_detector(detector, chosen, threads=2)
        print((short, longest), name, pair(report["standard"]["ap"]), pair(report["paper"]["ap"]),
              round(time.monotonic() - started), "s", flush=True)
