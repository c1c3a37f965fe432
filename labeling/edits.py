"""A capture's box list as a technician edits it, with undo and redo.

Every operation produces a new immutable snapshot (a tuple of Boxes); undo and redo move
between snapshots. An operation that changes nothing records nothing, so undo always undoes
something visible. Pure Python: the UI drives it, the store saves `boxes` with its version.
"""
from __future__ import annotations

from collections.abc import Iterable

from storage.records import Box, DoorStatus

from labeling.errors import LabelError
from labeling.validation import validate_box


class BoxEdits:
    """The edit history of one capture's boxes (at most `limit` undo steps)."""

    def __init__(self, boxes: Iterable[Box] = (), *, width: int | None = None,
                 height: int | None = None, image: str = "image", limit: int = 500):
        self.width, self.height, self.image, self.limit = width, height, image, limit
        self._current: tuple[Box, ...] = tuple(self._checked(boxes))
        self._past: list[tuple[Box, ...]] = []
        self._future: list[tuple[Box, ...]] = []
        self._saved = self._current

    @property
    def boxes(self) -> list[Box]:
        return list(self._current)

    @property
    def can_undo(self) -> bool:
        return bool(self._past)

    @property
    def can_redo(self) -> bool:
        return bool(self._future)

    @property
    def dirty(self) -> bool:
        """Whether the boxes differ from the last saved (or loaded) set."""
        return self._current != self._saved

    def mark_saved(self) -> None:
        self._saved = self._current

    # --- operations (each one undo step) -----------------------------------------------------

    def add(self, box: Box) -> int:
        """Append a box; returns its index."""
        self._apply(self._current + tuple(self._checked([box])))
        return len(self._current) - 1

    def remove(self, index: int) -> None:
        self._index(index)
        self._apply(self._current[:index] + self._current[index + 1:])

    def replace(self, index: int, box: Box) -> None:
        """Move, resize or relabel the box at `index` (one undo step)."""
        self._index(index)
        (box,) = self._checked([box])
        self._apply(self._current[:index] + (box,) + self._current[index + 1:])

    def set_status(self, index: int, status: DoorStatus | int) -> None:
        old = self._current[self._index(index)]
        self.replace(index, Box(old.x1, old.y1, old.x2, old.y2, DoorStatus(status), old.source))

    def replace_all(self, boxes: Iterable[Box]) -> None:
        """Take a whole set at once (accept the suggestions, copy the previous image's boxes)."""
        self._apply(tuple(self._checked(boxes)))

    def clear(self) -> None:
        self._apply(())

    def undo(self) -> bool:
        """Step back; False when there is nothing to undo."""
        if not self._past:
            return False
        self._future.append(self._current)
        self._current = self._past.pop()
        return True

    def redo(self) -> bool:
        """Step forward again; False when there is nothing to redo."""
        if not self._future:
            return False
        self._past.append(self._current)
        self._current = self._future.pop()
        return True

    # --- internals ---------------------------------------------------------------------------

    def _apply(self, boxes: tuple[Box, ...]) -> None:
        if _same(boxes, self._current):
            return
        self._past.append(self._current)
        del self._past[:-self.limit]
        self._future.clear()
        self._current = boxes

    def _index(self, index: int) -> int:
        if not 0 <= index < len(self._current):
            raise LabelError(f"{self.image}: no box {index} (there are {len(self._current)})")
        return index

    def _checked(self, boxes: Iterable[Box]) -> list[Box]:
        boxes = list(boxes)
        for index, box in enumerate(boxes):
            if not isinstance(box, Box):
                raise LabelError(f"{self.image}: box {index} is a {type(box).__name__}, not a Box")
            if self.width is not None and self.height is not None:
                validate_box(box, self.width, self.height, image=self.image, index=index)
        return boxes


def _same(a: tuple[Box, ...], b: tuple[Box, ...]) -> bool:
    """Equal boxes with equal sources (Box equality ignores the source, an edit may change it)."""
    return a == b and [x.source for x in a] == [y.source for y in b]
