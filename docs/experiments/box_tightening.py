"""Experiment: how much closer to the door a rough box gets when it is tightened to the door's edges.

    .venv/bin/python docs/experiments/box_tightening.py [SIM_DIR] [SEED] [MODEL]

SIM_DIR is a simulated COCO folder (default datasets/sim-base/building_09, a building the
shipped general detector never saw; its parameters were chosen on building_08). For every door
of at least `MIN_SIDE` px a side (the scripted technician's doors, `truth_by_image`), a rough
box is drawn the way the canvas makes one: two clicks, each coordinate off the true corner by
uniform noise in [-8, +8] px (seeded), clamped to the image. `labeling.tighten.tighten_box`
then fits it. Printed: mean IoU to the true box before and after, the share of boxes the
scripted technician keeps as they are (IoU >= KEEP_IOU) and the share over 0.9, how far a side
moved at most.

Corrections, counted offline with the scripted technician's policy (`tests/technician.py`):

- drawn boxes: a rough box under KEEP_IOU costs the corner drags `corners_to_drag` names; per
  capture, without and with "tighten new boxes" (which costs no key);
- suggestions: MODEL (default the shipped general detector) runs on every image; what the
  canvas shows (`shown_suggestions`, score >= each threshold) is counted as
  docs/experiments/suggestion_actions.py counts it (kept, Alt+click per wrong status, a drag per
  corner fitted, 3 per missed door, then Shift+Enter or a click per good one), once as
  suggested and once tightened as they are accepted (the setting on; the technician judges
  the tightened boxes).
"""
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "osmesa")

CLICK_NOISE_PX = 8.0
SCORE_THRESHOLDS = (0.3, 0.5, 0.7)


def rough_boxes(truth, plane, rng):
    """Each door drawn with two noisy clicks (None where the clicks make no valid box)."""
    from app.ui import geometry

    drawn = []
    for door in truth:
        a = (door.x1, door.y1) + rng.uniform(-CLICK_NOISE_PX, CLICK_NOISE_PX, 2)
        b = (door.x2, door.y2) + rng.uniform(-CLICK_NOISE_PX, CLICK_NOISE_PX, 2)
        drawn.append(geometry.box_from_corners(tuple(a), tuple(b), door.status, plane))
    return drawn


def drag_corrections(boxes, truth, plane) -> int:
    """Corner drags the scripted technician makes so each box fits its door (IoU >= KEEP_IOU)."""
    from tests.technician import KEEP_IOU, corners_to_drag, iou

    return sum(len(corners_to_drag(box, door, plane)) for box, door in zip(boxes, truth)
               if iou(box, door) < KEEP_IOU)


def main(sim_dir=str(ROOT / "datasets/sim-base/building_09"), seed="0", model=None):
    from PIL import Image

    from app.ui.geometry import ImagePlane
    from tests.technician import KEEP_IOU, iou, truth_by_image
    from labeling.tighten import MAX_MOVE_PX, tighten_box

    folder, rng = Path(sim_dir), np.random.default_rng(int(seed))
    coco = json.loads((folder / "annotations.json").read_text())
    doors = truth_by_image(coco)
    pixels, planes = {}, {}
    for info in coco["images"]:
        pixels[info["id"]] = np.asarray(Image.open(folder / "images" / Path(info["file_name"]).name).convert("RGB"))
        planes[info["id"]] = ImagePlane.for_image(info["width"], info["height"])

    before, after, moved = [], [], 0.0
    drags_rough = drags_tight = 0
    for image_id, truth in doors.items():
        drawn = rough_boxes(truth, planes[image_id], rng)
        pairs = [(box, door) for box, door in zip(drawn, truth) if box is not None]
        tight = [tighten_box(box, pixels[image_id]) for box, _ in pairs]
        for (box, door), fitted in zip(pairs, tight):
            before.append(iou(box, door))
            after.append(iou(fitted, door))
            moved = max(moved, *(abs(p - q) for p, q in zip(
                (box.x1, box.y1, box.x2, box.y2), (fitted.x1, fitted.y1, fitted.x2, fitted.y2))))
        drags_rough += drag_corrections([b for b, _ in pairs], [d for _, d in pairs], planes[image_id])
        drags_tight += drag_corrections(tight, [d for _, d in pairs], planes[image_id])
    before, after = np.array(before), np.array(after)
    n_images = len(coco["images"])
    print(f"{folder.name}: {n_images} images, {len(before)} doors drawn with ±{CLICK_NOISE_PX:g} px click "
          f"noise (seed {seed}), sides move at most {MAX_MOVE_PX:g} px (largest move {moved:.1f} px)")
    print(f"  mean IoU to the true box: {before.mean():.3f} as drawn, {after.mean():.3f} tightened"
          f" (better on {np.mean(after > before + 1e-9):.0%}, worse on {np.mean(after < before - 1e-9):.0%})")
    print(f"  IoU >= {KEEP_IOU}: {np.mean(before >= KEEP_IOU):.0%} -> {np.mean(after >= KEEP_IOU):.0%};"
          f" IoU >= 0.9: {np.mean(before >= 0.9):.0%} -> {np.mean(after >= 0.9):.0%}")
    scratch = sum(1 + 3 * len(truth) for truth in doors.values())  # 2 clicks + a status per door, then N
    print(f"  drawing every door: {scratch / n_images:.3f} actions per capture, and corner drags to fit the"
          f" boxes {drags_rough / n_images:.3f} as drawn, {drags_tight / n_images:.3f} tightened")
    suggestion_corrections(folder, coco, doors, pixels, planes, model)


def suggestion_corrections(folder, coco, doors, pixels, planes, model) -> None:
    """The scripted technician's actions per capture on the model's suggestions, as suggested
    and tightened on acceptance."""
    import torch

    from app.ui.session import shown_suggestions
    from tests.technician import LOOSE_IOU, iou
    from labeling import Box, DoorStatus
    from labeling.tighten import tighten_box
    from models import Detector
    from models.weights import shipped_general_path
    from storage.records import Suggestion
    from suggestion_actions import actions_with

    torch.set_num_threads(1)
    detector = Detector.load(model or shipped_general_path())
    found = {i: [Suggestion(Box(d.x1, d.y1, d.x2, d.y2, DoorStatus(d.status), "prelabel"), d.score, "m")
                 for d in detector.predict(pixels[i])] for i in doors}
    n = len(coco["images"])
    print(f"  suggestions of {model or 'the shipped general detector'} on {folder.name}:")
    for min_score in SCORE_THRESHOLDS:
        taken = {"as suggested": 0, "tightened": 0}
        fits = {"as suggested": [], "tightened": []}
        for image_id, truth in doors.items():
            shown = [s.box for s in shown_suggestions([s for s in found[image_id] if s.score >= min_score], [])]
            for name, proposals in (("as suggested", shown),
                                    ("tightened", [tighten_box(b, pixels[image_id]) for b in shown])):
                taken[name] += actions_with(proposals, truth, planes[image_id])[0]
                for box in proposals:  # how well the ones near a door fit it
                    best = max((iou(box, t) for t in truth), default=0.0)
                    if best >= LOOSE_IOU:
                        fits[name].append(best)
        print(f"    score >= {min_score}: actions per capture {taken['as suggested'] / n:.3f} as suggested,"
              f" {taken['tightened'] / n:.3f} tightened; mean IoU of those near a door"
              f" {np.mean(fits['as suggested']):.3f} -> {np.mean(fits['tightened']):.3f}")


if __name__ == "__main__":
    main(*sys.argv[1:])
