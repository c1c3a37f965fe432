"""A model technician's judgement of a capture's suggestions, for counting what labelling costs.

The browser test of the scripted technician (tests/e2e/test_ui_technician.py) and the offline
count of its actions (docs/experiments/suggestion_actions.py, box_tightening.py) both sort the
suggestions against the simulator's ground truth the same way, with the same thresholds; the
sorting and the count are the app's (app.ui.suggestion_costs, which the worker's check of an
assist model uses too), the ground truth's reading is here:

- `truth_by_image(coco)`: the doors a technician would label in each image of a COCO file
  (slivers under `MIN_SIDE` pixels left out);
- `sort_suggestions(proposals, truth, plane)`: which suggestions are kept as they are, kept with
  the other status, fitted by dragging corners (`corners_to_drag`), or deleted (no door), and
  which doors no suggestion is near;
- `all_at_once_is_cheaper(junk, one_by_one)`: whether Shift+Enter after deleting the junk beats
  taking the good ones one click each.

Nothing here drives the browser or knows about viser.
"""
from __future__ import annotations

from app.ui.suggestion_costs import (KEEP_IOU, LOOSE_IOU, all_at_once_is_cheaper, corners_to_drag,  # noqa: F401
                                    iou, sort_suggestions, suggestion_actions)
from labeling import Box, DoorStatus

MIN_SIDE = 4.0  # slivers a technician would not label (and storage refuses under 2 px)


def truth_by_image(coco: dict) -> dict[int, list[Box]]:
    """The doors of each image of a COCO annotation file (category ids are `DoorStatus`
    values), by image id, in the file's order; boxes under `MIN_SIDE` on a side left out."""
    doors: dict[int, list[Box]] = {i["id"]: [] for i in coco["images"]}
    for a in coco["annotations"]:
        x, y, w, h = a["bbox"]
        if w >= MIN_SIDE and h >= MIN_SIDE:
            doors[a["image_id"]].append(Box(x, y, x + w, y + h, DoorStatus(a["category_id"])))
    return doors
