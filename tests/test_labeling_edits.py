"""BoxEdits: every operation one undo step, redo after undo, no-ops record nothing."""
from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from labeling import Box, DoorStatus, LabelError
from labeling.edits import BoxEdits
from labeling.validation import clamp_to_image, validate_box

A, B, C = Box(1, 1, 50, 90, 0), Box(60, 10, 120, 100, 1), Box(5, 5, 30, 30, 1)


def test_operations_undo_and_redo():
    edits = BoxEdits([A], width=320, height=240)
    assert not edits.can_undo and not edits.dirty
    assert edits.add(B) == 1
    edits.set_status(0, DoorStatus.OPEN)
    edits.remove(1)
    assert edits.boxes == [Box(1, 1, 50, 90, 1)] and edits.dirty
    assert edits.undo() and edits.boxes == [Box(1, 1, 50, 90, 1), B]
    assert edits.undo() and edits.boxes == [A, B]
    assert edits.undo() and edits.boxes == [A]
    assert not edits.undo() and not edits.dirty
    assert edits.redo() and edits.redo() and edits.boxes == [Box(1, 1, 50, 90, 1), B]
    edits.replace(1, C)  # a new edit drops the redo branch
    assert not edits.can_redo and edits.boxes == [Box(1, 1, 50, 90, 1), C]


def test_noops_record_nothing_and_saved_tracks_dirty():
    edits = BoxEdits([A, B])
    edits.replace(0, A)
    edits.set_status(1, DoorStatus.OPEN)
    edits.replace_all([A, B])
    assert not edits.can_undo
    edits.clear()
    edits.mark_saved()
    assert not edits.dirty and edits.boxes == []
    edits.undo()
    assert edits.dirty and edits.boxes == [A, B]


def test_accepting_a_suggestion_changes_only_the_source():
    edits = BoxEdits([Box(1, 1, 50, 90, 0, source="prelabel")])
    edits.replace(0, Box(1, 1, 50, 90, 0, source="human"))
    assert edits.can_undo and edits.boxes[0].source == "human"


def test_bad_edits_are_refused_with_image_and_box():
    edits = BoxEdits([A], width=320, height=240, image="cap 7")
    with pytest.raises(LabelError, match="cap 7: box 0 lies outside"):
        edits.add(Box(300, 0, 330, 50, 0))
    with pytest.raises(LabelError, match="cap 7: no box 3"):
        edits.remove(3)
    assert edits.boxes == [A] and not edits.can_undo


def test_undo_limit():
    edits = BoxEdits(limit=3)
    for i in range(6):
        edits.add(Box(i, 0, i + 10, 10, 0))
    assert sum(edits.undo() for _ in range(10)) == 3 and len(edits.boxes) == 3


boxes = st.builds(lambda x, y, w, h, s: Box(x, y, x + w, y + h, s),
                  st.integers(0, 100), st.integers(0, 100), st.integers(2, 50), st.integers(2, 50),
                  st.sampled_from([0, 1]))


@given(start=st.lists(boxes, max_size=4),
       ops=st.lists(st.tuples(st.sampled_from(["add", "remove", "status", "clear"]), boxes,
                              st.integers(0, 5)), max_size=15))
def test_undo_everything_returns_to_the_start_and_redo_to_the_end(start, ops):
    edits = BoxEdits(start)
    for op, box, index in ops:
        n = len(edits.boxes)
        if op == "add":
            edits.add(box)
        elif op == "remove" and n:
            edits.remove(index % n)
        elif op == "status" and n:
            edits.set_status(index % n, 1 - edits.boxes[index % n].status)
        elif op == "clear":
            edits.clear()
    end = edits.boxes
    while edits.undo():
        pass
    assert edits.boxes == start
    while edits.redo():
        pass
    assert edits.boxes == end


def test_validate_box_and_clamp():
    assert validate_box(A, 320, 240, image="a.jpg") == A
    with pytest.raises(LabelError, match=r"a\.jpg: box 2 needs x1 < x2"):
        validate_box(Box(50, 1, 10, 90, 0), 320, 240, image="a.jpg", index=2)
    moved, changed = clamp_to_image(Box(-0.3, 0, 320.2, 240, 0), 320, 240)
    assert changed and moved == Box(0, 0, 320, 240, 0)
    kept, changed = clamp_to_image(Box(-3, 0, 50, 50, 0), 320, 240)
    assert not changed and kept.x1 == -3
