"""Typed records shared by every layer.

`Box` and `DoorStatus` are the domain types of `labeling`, but `storage` returns them and may
import nothing of ours, so they are defined here and re-exported by `labeling`.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field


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
