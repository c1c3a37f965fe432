"""Experiment: how many clicks and keys the suggestions save, over the whole demo building or
any COCO folder (the real validation photos, say).

    .venv/bin/python docs/experiments/suggestion_actions.py [--model CKPT] [--coco DIR | --sim-dir DIR]

Without --coco it simulates the e2e tests' demo building (`app.demo`: building 100, seed 100, spacing 2.0, camera
height 0.7; kept in SIM_DIR, default /tmp/doorqual-demo-sim), runs MODEL (default the shipped
general detector) on every capture, keeps what the canvas would show (`shown_suggestions`) and
sorts it the way the scripted technician of tests/e2e/test_ui_technician.py does
(`tests/technician.py`, `sort_suggestions`): kept, right box but wrong status, loose (fitted by
dragging corners), missed, and suggestions that are no door. It then counts that technician's
actions offline (its policy, `correct`, without the clicks a crowded canvas would bury), for
several score thresholds: from scratch 3 per door (two clicks, a status key) + 1 to go on; with
suggestions an Alt+click per wrong status, a drag per corner fitted, 3 per door drawn, then
Shift+Enter (after a click + X on each suggestion that is no door) or a click per good one and N.
The last line is the floor: a detector that is right on every door.
"""
import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
os.environ.setdefault("MUJOCO_GL", "osmesa")


def actions_with(proposals, truth, plane) -> tuple[int, dict]:
    """The scripted technician's clicks + keys on one capture, and how its suggestions sorted
    (app.ui.suggestion_costs.suggestion_actions)."""
    from app.ui.suggestion_costs import suggestion_actions

    return suggestion_actions(proposals, truth, plane)


def main(model=None, sim_dir="/tmp/doorqual-demo-sim", coco_dir=None):
    import torch
    from PIL import Image

    from app.demo import DEMO_BUILDING, DEMO_SEED
    from app.ui.geometry import ImagePlane
    from app.ui.session import shown_suggestions
    from tests.technician import truth_by_image
    from labeling import Box, DoorStatus
    from models import Detector
    from models.weights import shipped_general_path
    from sim import simulate
    from storage.records import Suggestion

    torch.set_num_threads(1)
    folder = Path(coco_dir) if coco_dir else Path(sim_dir) / f"building_{DEMO_BUILDING:02d}"
    if not coco_dir and not (folder / "annotations.json").exists():
        simulate(Path(sim_dir), buildings=1, seed=DEMO_SEED, spacing=2.0, heights=(0.7,),
                 first_building=DEMO_BUILDING)
    coco = json.loads((folder / "annotations.json").read_text())
    doors = truth_by_image(coco)
    detector = Detector.load(model or shipped_general_path())
    found, planes = {}, {}
    for info in coco["images"]:
        rgb = np.asarray(Image.open(folder / "images" / Path(info["file_name"]).name).convert("RGB"))
        planes[info["id"]] = ImagePlane.for_image(rgb.shape[1], rgb.shape[0])
        found[info["id"]] = [Suggestion(Box(d.x1, d.y1, d.x2, d.y2, DoorStatus(d.status), "prelabel"), d.score, "m")
                             for d in detector.predict(rgb)]
    n, n_doors = len(doors), sum(map(len, doors.values()))
    scratch = sum(1 + 3 * len(d) for d in doors.values())
    where = coco_dir or f"demo building {DEMO_BUILDING}"
    print(f"{model or 'shipped general detector'} on {where}: {n} captures, {n_doors} doors;"
          f" from scratch {scratch / n:.2f} actions per capture")
    for min_score in (0.3, 0.5, 0.7, 0.9):
        sorts: dict[str, int] = {}
        taken = 0
        for image_id, truth in doors.items():
            shown = shown_suggestions([s for s in found[image_id] if s.score >= min_score], [])
            actions, sorted_here = actions_with([s.box for s in shown], truth, planes[image_id])
            taken += actions
            sorts = {k: sorts.get(k, 0) + v for k, v in sorted_here.items()}
        print(f"  score >= {min_score}: doors {sorts}; with suggestions {taken / n:.2f} per capture,"
              f" ratio {taken / scratch:.2f}")
    perfect = sum(actions_with(truth, truth, planes[i])[0] for i, truth in doors.items())
    print(f"  a detector right on every door: {perfect / n:.2f} per capture, ratio {perfect / scratch:.2f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--model", help="checkpoint (default: the shipped general detector)")
    parser.add_argument("--coco", help="a COCO folder to label instead of the demo building")
    parser.add_argument("--sim-dir", default="/tmp/doorqual-demo-sim", help="where the demo building is kept")
    args = parser.parse_args()
    main(args.model, args.sim_dir, args.coco)
