"""Experiment (issue 6): why suggestions do not halve the scripted technician's actions.

    .venv/bin/python docs/experiments/suggestion_actions.py [MODEL] [SIM_DIR]

Simulates the e2e tests' demo building (`app.demo`: building 100, seed 100, spacing 2.0, camera
height 0.7; kept in SIM_DIR, default /tmp/doorqual-demo-sim), runs MODEL (default the shipped
general detector) on every capture and sorts each ground-truth door the way the technician in
tests/e2e/test_ui_technician.py does: kept (a suggestion at IoU >= 0.75 with the right status),
right box but wrong status, box too loose (best IoU 0.3-0.75), missed; and suggestions that are
no door. It then counts that technician's actions offline, for several score thresholds:
from scratch 3 per door (two clicks, a status key) + 1 to go on; with suggestions Enter (when
every suggestion is a door) or a click per good one, a key per wrong status, 3 per door drawn.
The last line is the floor: a detector that is right on every door.
"""
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
os.environ.setdefault("MUJOCO_GL", "osmesa")
KEEP_IOU = 0.75


def iou(a, b) -> float:
    """IoU of two (x1, y1, x2, y2, ...) tuples, continuous pixels (the technician's measure)."""
    from models.metrics import box_iou

    return float(box_iou(np.asarray(a[:4], float), np.asarray(b[:4], float), paper=False))


def actions_with(suggested, doors):
    """The scripted technician's clicks + keys on one capture (its policy, counted offline)."""
    left, door_of = list(doors), {}
    for i, s in enumerate(suggested):
        best = max(left, key=lambda d: iou(d, s), default=None)
        if best is not None and iou(best, s) >= KEEP_IOU:
            left.remove(best)
            door_of[i] = best
    wrong = sum(d[4] != suggested[i][4] for i, d in door_of.items())
    if suggested and len(door_of) == len(suggested):
        taken = 1 + 2 * wrong                # Enter; select + key per wrong status
    else:
        taken = len(door_of) + wrong         # a click per good one; a key per wrong status
    return taken + 3 * len(left) + 1         # draw the rest; go on


def main(model=None, sim_dir="/tmp/doorqual-demo-sim"):
    import torch
    from PIL import Image

    from app.demo import DEMO_BUILDING, DEMO_SEED
    from models import Detector
    from models.weights import shipped_general_path
    from sim import simulate

    torch.set_num_threads(1)
    folder = Path(sim_dir) / f"building_{DEMO_BUILDING:02d}"
    if not (folder / "annotations.json").exists():
        simulate(Path(sim_dir), buildings=1, seed=DEMO_SEED, spacing=2.0, heights=(0.7,),
                 first_building=DEMO_BUILDING)
    coco = json.loads((folder / "annotations.json").read_text())
    doors = {i["id"]: [] for i in coco["images"]}
    for a in coco["annotations"]:
        x, y, w, h = a["bbox"]
        if w >= 4 and h >= 4:  # the technician's MIN_SIDE
            doors[a["image_id"]].append((x, y, x + w, y + h, a["category_id"]))
    detector = Detector.load(model or shipped_general_path())
    found = {}
    for info in coco["images"]:
        rgb = np.asarray(Image.open(folder / "images" / Path(info["file_name"]).name).convert("RGB"))
        found[info["id"]] = [(float(d.x1), float(d.y1), float(d.x2), float(d.y2), int(d.status), d.score)
                             for d in detector.predict(rgb)]
    n, n_doors = len(doors), sum(map(len, doors.values()))
    scratch = sum(1 + 3 * len(d) for d in doors.values())
    print(f"{model or 'shipped general detector'} on demo building {DEMO_BUILDING}: {n} captures, {n_doors} doors;"
          f" from scratch {scratch / n:.2f} actions per capture")
    for min_score in (0.3, 0.5, 0.7, 0.9):
        sorts = dict(kept=0, status=0, loose=0, missed=0, not_a_door=0)
        taken = 0
        for image_id, truth in doors.items():
            suggested = [d for d in found[image_id] if d[5] >= min_score]
            taken += actions_with(suggested, truth)
            used = set()
            for door in truth:
                scored = [(iou(door, s), i) for i, s in enumerate(suggested) if i not in used]
                best, i = max(scored, default=(0.0, None))
                if best < 0.3:
                    sorts["missed"] += 1
                    continue
                used.add(i)
                sorts["kept" if best >= KEEP_IOU and suggested[i][4] == door[4] else
                      "status" if best >= KEEP_IOU else "loose"] += 1
            sorts["not_a_door"] += sum(all(iou(d, s) < 0.3 for d in truth) for s in suggested)
        print(f"  score >= {min_score}: doors {sorts}; with suggestions {taken / n:.2f} per capture,"
              f" ratio {taken / scratch:.2f}")
    perfect = sum(actions_with([d + (1.0,) for d in truth], truth) for truth in doors.values())
    print(f"  a detector right on every door: {perfect / n:.2f} per capture, ratio {perfect / scratch:.2f}")


if __name__ == "__main__":
    main(*sys.argv[1:])
