"""Box validation with messages that name the image and the box (the rule: `storage.records`)."""
from __future__ import annotations

from storage.records import Box, box_problem

from labeling.errors import LabelError


def validate_box(box: Box, width: int, height: int, *, image: str = "image", index: int | None = None) -> Box:
    """Return `box` if it is valid in a `width` x `height` image, else raise LabelError naming
    `image` and the box's `index` (finite, inside the image, x1 < x2, y1 < y2, >= 2 px)."""
    problem = box_problem(box, width, height)
    if problem:
        which = "box" if index is None else f"box {index}"
        raise LabelError(f"{image}: {which} {problem}; fix or delete it in the label file")
    return box


def clamp_to_image(box: Box, width: int, height: int, *, slack: float = 0.5) -> tuple[Box, bool]:
    """Pull a box that overshoots the image by at most `slack` px (rounding noise of normalised
    formats) back inside; returns (box, whether it moved). Larger overshoots stay for
    `validate_box` to refuse."""
    x1, y1, x2, y2 = box.x1, box.y1, box.x2, box.y2
    clamped = (
        0.0 if -slack <= x1 < 0 else x1,
        0.0 if -slack <= y1 < 0 else y1,
        float(width) if width < x2 <= width + slack else x2,
        float(height) if height < y2 <= height + slack else y2,
    )
    if clamped == (x1, y1, x2, y2):
        return box, False
    return Box(*clamped, box.status, box.source), True
