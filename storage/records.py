"""Typed records shared by every layer.

`Box` and `DoorStatus` are the domain types of `labeling`, but `storage` returns them and may
import nothing of ours, so they are defined here and re-exported by `labeling`.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from vocabulary import ORDERS, PROTOCOL


class DoorStatus(enum.IntEnum):
    """The paper's label ids."""

    CLOSED = 0
    OPEN = 1


@dataclass(frozen=True)
class Box:
    """A door box in pixels of the original image (x1 < x2, y1 < y2)."""

    x1: float
    y1: float
    x2: float
    y2: float
    status: DoorStatus
    # Where the box came from: "human", "prelabel" (a suggestion accepted) or "imported".
    source: str = field(default="human", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", DoorStatus(self.status))

    @property
    def width(self) -> float:
        return self.x2 - self.x1

    @property
    def height(self) -> float:
        return self.y2 - self.y1


MIN_BOX_SIDE = 2.0  # px, each way: smaller is a slip of the mouse, not a door


def box_problem(box: Box, width: int, height: int) -> str | None:
    """What is wrong with `box` in a `width` x `height` image, or None when it is valid.

    The one rule every layer checks (storage before saving, labeling with file names around it):
    finite numbers, inside the image, x1 < x2 and y1 < y2, at least 2 px each way.
    """
    coords = (box.x1, box.y1, box.x2, box.y2)
    if not all(math.isfinite(c) for c in coords):
        return f"has a coordinate that is not a finite number {coords}"
    if box.x1 >= box.x2 or box.y1 >= box.y2:
        return f"needs x1 < x2 and y1 < y2, got {coords}"
    if box.x1 < 0 or box.y1 < 0 or box.x2 > width or box.y2 > height:
        return f"lies outside the {width}x{height} image: {coords}"
    # (A hair of tolerance: 2.0003 - 0.0003 is 1.9999999999999998 in floating point.)
    if box.width < MIN_BOX_SIDE - 1e-9 or box.height < MIN_BOX_SIDE - 1e-9:
        return f"is smaller than {MIN_BOX_SIDE:g} px each way: {box.width:g}x{box.height:g}"
    return None


LABEL_STATES = ("unlabelled", "labelled", "skipped")
LIGHTING = ("day", "night", "unknown")
# The orders an environment's training captures can be labelled in after the test quarter.
LABEL_ORDERS = ORDERS


@dataclass(frozen=True)
class Environment:
    """A building or floor; `seed` drives its quarter split."""

    id: int
    name: str
    seed: int
    created: str
    label_order: str = PROTOCOL  # one of LABEL_ORDERS: what the UI offers after the test quarter


@dataclass(frozen=True)
class Capture:
    """One image of an environment, as stored (pixels of the original image)."""

    id: int
    environment_id: int
    sha256: str
    ext: str
    width: int
    height: int
    quarter: int  # 1..4, 4 = the test quarter
    state: str  # one of LABEL_STATES
    version: int  # bumped by every save; the base of the next one
    captured_at: str | None = None
    robot: str | None = None
    pose: tuple[float, float, float] | None = None  # x, y, yaw in the map frame
    camera_height: float | None = None
    lighting: str = "unknown"
    created: str = ""
    # When it was first labelled or skipped (None while unlabelled); later edits keep it, so it
    # is the capture's place in the order the building was labelled.
    first_done_at: str | None = None

    @property
    def labelled(self) -> bool:
        return self.state == "labelled"


@dataclass(frozen=True)
class NewCapture:
    """An image to add (`Store.add_captures`): its bytes and what the robot knew when it took it."""

    data: bytes
    robot: str | None = None
    pose: tuple[float, float, float] | None = None
    camera_height: float | None = None
    lighting: str = "unknown"
    captured_at: str | None = None


@dataclass(frozen=True)
class HistoryEntry:
    """A box set that a later save replaced: what it was, who saved it, who replaced it."""

    capture_id: int
    version: int  # the capture's version while this set was current
    state: str
    boxes: list[Box]
    author: str | None
    saved_at: str | None
    replaced_by: str | None
    replaced_at: str


@dataclass(frozen=True)
class Suggestion:
    """A detector's proposed box (a pre-label) with its confidence in 0..1."""

    box: Box
    score: float
    model: str | None = None


@dataclass(frozen=True)
class CaptureCount:
    """How many captures an environment has, and how many of them are labelled or skipped."""

    environment_id: int
    total: int
    labelled: int
    skipped: int


@dataclass(frozen=True)
class QuarterCount:
    """Label progress of one quarter of an environment."""

    quarter: int
    total: int
    labelled: int
    skipped: int

    @property
    def complete(self) -> bool:
        """Every capture has been looked at (labelled or skipped) and there is at least one."""
        return self.total > 0 and self.labelled + self.skipped == self.total


@dataclass(frozen=True)
class TechnicianWork:
    """What one technician did in an environment (`Store.technician_work`)."""

    author: str
    captures_labelled: int  # captures they saved as labelled, whatever happened to them since
    active_seconds: float  # the labelling time the UI recorded for them
    changed_by_others: int  # of those captures, how many someone else later saved differently

    @property
    def active_hours(self) -> float:
        return self.active_seconds / 3600.0

    @property
    def captures_per_hour(self) -> float | None:
        """Captures labelled per active hour, or None when no time was recorded."""
        return self.captures_labelled / self.active_hours if self.active_seconds > 0 else None

    @property
    def changed_share(self) -> float | None:
        """The share (0..1) of their labelled captures that someone else changed afterwards, or
        None when they labelled none."""
        return self.changed_by_others / self.captures_labelled if self.captures_labelled else None
