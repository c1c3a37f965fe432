"""What taking a capture's suggestions costs the technician, in the labelling tab's actions.

The tab lists the suggestions most confident first; the technician keeps a good one with a
click (or all of them with Shift+Enter, after deleting those that are no door: a click and X
each), flips a wrong status with a key, drags one or two corners of a loose box onto its door,
and draws a door no suggestion is near (three actions: two corners and the status); saving is
one more. `sort_suggestions` is the technician's look, `suggestion_actions` the count. The
scripted technician of the browser tests, the offline counts in docs/experiments and the
worker's check of an assist model (app.worker.run) all count with these.
"""
from __future__ import annotations

import numpy as np

from app.ui import geometry
from labeling import Box
from models.metrics import box_iou

KEEP_IOU = 0.75  # a suggestion this close to a door is kept as it is
LOOSE_IOU = 0.3  # one this close is fitted by dragging its corners, not drawn again
DRAW_ACTIONS = 3  # a door drawn: two corners and its status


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


def suggestion_actions(proposals: list[Box], truth: list[Box], plane: geometry.ImagePlane) -> tuple[int, dict]:
    """The technician's actions on one capture whose suggestions are `proposals` (most confident
    first) and whose doors are `truth`, and how the suggestions sorted ({kept, status, loose,
    missed, not_a_door}: counts)."""
    good, wrong, loose, junk, missing = sort_suggestions(proposals, truth, plane)
    fixes = len(wrong) + sum(len(corners) + (door.status != proposals[i].status)
                             for i, (door, corners) in loose.items())
    all_at_once = all_at_once_is_cheaper(len(junk), len(good))
    taken = fixes + DRAW_ACTIONS * len(missing) + (2 * len(junk) if all_at_once else len(good)) + 1
    return taken, dict(kept=len(good), status=len(wrong), loose=len(loose), missed=len(missing),
                       not_a_door=len(junk))
