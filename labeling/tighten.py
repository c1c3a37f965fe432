"""Tightening a rough box onto the door's edges in the image.

The rule, side by side (left, top, right, bottom), each on its own:

- A side moves by at most `MAX_MOVE_PX` pixels (8: the spread of a quick click), never more;
  one that moves lands on a pixel boundary.
- It looks for a straight edge parallel to it: the colour step between neighbouring pixel
  rows or columns (|dR| + |dG| + |dB| of the image smoothed with a Gaussian of `SMOOTH_SIGMA`
  px), averaged along the side. Only the middle of the side is used (its ends shrunk by the
  same reach), so a rough corner does not sample the wall next to the door.
- An edge counts when its mean step is at least `EDGE_MIN_STEP` and `EDGE_CONTRAST` times the
  median step within reach (a uniformly textured band has no edge). Of the local peaks that
  count, the outermost one at least `OUTER_SHARE` of the strongest is taken: a door's frame
  gives two parallel edges (wall to frame, frame to panel) and the box belongs on the outer one.
- A side within reach of the picture's border on its outer side goes to the border: a door cut
  by the picture ends there.
- When no edge is found, the side stays where it was drawn; when the two sides of an axis would
  come closer than a valid box allows, both stay.

Status and source are kept: a tightened box is still the technician's (or the accepted
suggestion's) box. Pure numpy and OpenCV; the UI calls it on a key and, when asked, on every
new box. The thresholds were chosen on one simulated building and measured on another
(docs/experiments/box_tightening.py).
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from storage.records import MIN_BOX_SIDE, Box

MAX_MOVE_PX = 8.0
SMOOTH_SIGMA = 1.0
EDGE_MIN_STEP = 20.0  # of 765 (three channels of 255): well above sensor noise and JPEG ringing
EDGE_CONTRAST = 1.5
OUTER_SHARE = 0.3
_MARGIN = 3  # pixels of context around the crop, so the smoothing sees past its edge


def tighten_box(box: Box, rgb: np.ndarray, *, max_move: float = MAX_MOVE_PX) -> Box:
    """`box` with each side moved onto the door edge within `max_move` pixels of it (the rule
    above); a side with no edge within reach keeps its place. `rgb` is the capture, HxWx3."""
    height, width = rgb.shape[:2]
    x0 = max(int(math.floor(box.x1 - max_move)) - _MARGIN, 0)
    y0 = max(int(math.floor(box.y1 - max_move)) - _MARGIN, 0)
    x1 = min(int(math.ceil(box.x2 + max_move)) + _MARGIN, width)
    y1 = min(int(math.ceil(box.y2 + max_move)) + _MARGIN, height)
    steps_x, steps_y = colour_steps(rgb[y0:y1, x0:x1])

    rows = _middle(box.y1, box.y2, max_move)
    cols = _middle(box.x1, box.x2, max_move)

    def along_rows(c: int) -> float:  # the vertical edge between columns c - 1 and c
        return float(steps_x[rows[0] - y0:rows[1] - y0, c - 1 - x0].mean())

    def along_cols(r: int) -> float:  # the horizontal edge between rows r - 1 and r
        return float(steps_y[r - 1 - y0, cols[0] - x0:cols[1] - x0].mean())

    left = fitted_side(box.x1, along_rows, (x0 + 1, x1 - 1), width, max_move, outward=-1)
    right = fitted_side(box.x2, along_rows, (x0 + 1, x1 - 1), width, max_move, outward=+1)
    top = fitted_side(box.y1, along_cols, (y0 + 1, y1 - 1), height, max_move, outward=-1)
    bottom = fitted_side(box.y2, along_cols, (y0 + 1, y1 - 1), height, max_move, outward=+1)
    if right - left < MIN_BOX_SIDE:
        left, right = box.x1, box.x2
    if bottom - top < MIN_BOX_SIDE:
        top, bottom = box.y1, box.y2
    return Box(left, top, right, bottom, box.status, box.source)


def colour_steps(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(steps across columns [H, W-1], steps across rows [H-1, W]): |dR| + |dG| + |dB| between
    neighbouring pixels of the smoothed image; entry [r, c] of the first is the step between
    columns c and c + 1, i.e. at the pixel boundary x = c + 1."""
    smooth = cv2.GaussianBlur(np.ascontiguousarray(rgb, dtype=np.float32), (0, 0), SMOOTH_SIGMA)
    if smooth.ndim == 2:
        smooth = smooth[..., None]
    return (np.abs(np.diff(smooth, axis=1)).sum(axis=2),
            np.abs(np.diff(smooth, axis=0)).sum(axis=2))


def fitted_side(position: float, strength, searchable: tuple[int, int], border: int,
                max_move: float, *, outward: int) -> float:
    """Where one side goes: the picture's border beyond it (0 or `border`) when that is within
    `max_move`, else the outermost edge that counts (`outward` -1: towards 0, +1: towards `border`) among
    the pixel boundaries within `max_move` that lie in `searchable`, scored by `strength`;
    `position` itself when none counts."""
    beyond = 0 if outward < 0 else border
    if abs(beyond - position) <= max_move:
        return float(beyond)
    lo = max(int(math.ceil(position - max_move)), searchable[0], 1)
    hi = min(int(math.floor(position + max_move)), searchable[1], border - 1)
    if hi < lo:
        return position
    places = np.arange(lo, hi + 1)
    profile = np.array([strength(int(p)) for p in places])
    best = float(profile.max())
    if best < EDGE_MIN_STEP or best < EDGE_CONTRAST * float(np.median(profile)):
        return position
    padded = np.concatenate([[-np.inf], profile, [-np.inf]])
    peaks = np.flatnonzero((profile >= padded[:-2]) & (profile >= padded[2:])
                           & (profile >= max(EDGE_MIN_STEP, OUTER_SHARE * best)))
    chosen = peaks[0] if outward < 0 else peaks[-1]
    return float(places[chosen])


def _middle(start: float, end: float, max_move: float) -> tuple[int, int]:
    """The pixel range [first, last) along a side that surely lies on the door: the side's
    span without `max_move` at each end (where the crossing sides may be off), or its middle
    half when the side is too short for that."""
    a, b = start + max_move, end - max_move
    if b - a < 4:
        centre, quarter = (start + end) / 2, max((end - start) / 4, 1.0)
        a, b = centre - quarter, centre + quarter
    first = max(int(round(a)), 0)
    return first, max(int(round(b)), first + 1)
