"""A model technician's judgement of a capture's suggestions, for counting what labelling costs.

Not part of the app: it lives beside its users. The browser test of the scripted technician
(tests/e2e/test_ui_technician.py) and the offline count of its actions
(docs/experiments/suggestion_actions.py, box_tightening.py) both sort the suggestions against the simulator's
ground truth the same way, with the same thresholds:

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

import numpy as np

from app.ui import geometry
from labeling import Box, DoorStatus
from models.metrics import box_iou

MIN_SIDE = 4.0  # slivers a technician would not label (and storage refuses under 2 px)
KEEP_IOU = 0.75  # a suggestion this close to a door is kept as it is
LOOSE_IOU = 0.3  # one this close is fitted by dragging its corners, not drawn again


def truth_by_image(coco: dict) -> dict[int, list[Box]]:
    """The doors of each image of a COCO annotation file (category ids are `DoorStatus`
    values), by image id, in the file's order; boxes under `MIN_SIDE` on a side left out."""
    doors: dict[int, list[Box]] = {i["id"]: [] for i in coco["images"]}
    for a in coco["annotations"]:
        x, y, w, h = a["bbox"]
        if w >= MIN_SIDE and h >= MIN_SIDE:
            doors[a["image_id"]].append(Box(x, y, x + w, y + h, DoorStatus(a["category_id"])))
    return doors


def iou(a: Box, b: Box) -> float:
    """Intersection over union of two boxes in pixels (continuous, as the UI draws them)."""
    return float(box_iou(np.array([a.x1, a.y1, a.x2, a.y2]), np.array([b.x1, b.y1, b.x2, b.y2]), paper=False))


def all_at_once_is_cheaper(junk: int, one_by_one: int) -> bool:
    """Shift+Enter after a click + X per suggestion that is no door, rather than `one_by_one`
    actions to take the good ones (the key that goes on is the same either way)."""
    return junk == 0 or 2 * junk < one_by_one


def sort_suggestions(proposals: list[Box], truth: list[Box], plane: geometry.ImagePlane) -> tuple:
    """The technician's look at the suggestions (most confident first, as the UI lists them):
    {index: door} kept as they are and with the wrong status (IoU >= KEEP_IOU), {index: (door,
    corners to drag)} loose (IoU >= LOOSE_IOU), the indices of those that are no door, and the
    doors no suggestion is near."""
    unmatched, good, wrong, loose = list(truth), {}, {}, {}
    for i, box in enumerate(proposals):
        best = max(unmatched, key=lambda t: iou(t, box), default=None)
        if best is not None and iou(best, box) >= KEEP_IOU:
            unmatched.remove(best)
            (good if best.status == box.status else wrong)[i] = best
    for i, box in enumerate(proposals):
        best = max(unmatched, key=lambda t: iou(t, box), default=None)
        if i not in good and i not in wrong and best is not None and iou(best, box) >= LOOSE_IOU:
            unmatched.remove(best)
            loose[i] = (best, corners_to_drag(box, best, plane))
    junk = [i for i in range(len(proposals)) if i not in good and i not in wrong and i not in loose]
    return good, wrong, loose, junk, unmatched


# Where a dragged corner may land from the door's corner, in image pixels (the mouse's rounding).
DROP_SLACK = 0.5


def corners_to_drag(box: Box, door: Box, plane: geometry.ImagePlane) -> tuple[str, ...]:
    """One corner dragged onto the door's when that makes the box good enough wherever within
    DROP_SLACK of it the corner lands, else two."""
    slack = [(du, dv) for du in (-DROP_SLACK, 0.0, DROP_SLACK) for dv in (-DROP_SLACK, 0.0, DROP_SLACK)]
    for name, (u, v) in zip(geometry.CORNERS, geometry.corners(door)):
        if all(iou(geometry.resize_box(box, name, u + du, v + dv, plane), door) >= KEEP_IOU for du, dv in slack):
            return (name,)
    return ("top_left", "bottom_right")
