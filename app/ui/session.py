"""One technician's labelling session: the state machine behind the canvas, free of viser.

The UI turns browser events into calls on `LabelSession` (a click at pixel (u, v), a key) and
redraws from its fields; everything a technician can do is here, so it is unit-tested with a
real Store and no browser. Every change is saved at once, through a `SaveQueue` that checks
the capture's version (optimistic concurrency); a refused save reloads the other technician's
boxes and keeps ours one undo step away, so nothing is lost silently.

The order captures are offered in is the environment's setting (app.label_order): the
protocol's (the test quarter, then quarters 1, 2, 3) or the active order (the test quarter, then
the training captures ranked by app.active_order, ranked again on every move to the next capture).
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from app.label_order import capture_order
from labeling import Box, DoorStatus
from labeling.edits import BoxEdits
from labeling.quarters import LABEL_ORDER
from labeling.tighten import tighten_box
from models.metrics import box_iou
from storage import Store
from storage.records import Capture, Suggestion

from app.ui import geometry
from app.ui.geometry import ImagePlane
from app.ui.saving import SaveQueue, WriteFn, write_now
from app.ui.timer import ActiveTimer
from vocabulary import ACTIVE

# The protocol's labelling order: the test quarter first (the general detector's baseline row is
# evaluated on it), then training quarters 1, 2, 3.
QUARTER_ORDER = tuple(LABEL_ORDER)

SuggestFn = Callable[[Capture], "tuple[str | None, list[Suggestion]]"]


@dataclass
class Drag:
    """A drag in progress: what it does (`draw`, `move`, `resize`), where it began, the preview."""

    mode: str
    start: tuple[float, float]
    index: int | None = None  # the box moved / resized
    corner: str | None = None
    preview: Box | None = None


@dataclass
class SessionCounters:
    """Actions the technician took (for the scripted technician and the label-cost report)."""

    clicks: int = 0
    keys: int = 0
    saves: int = 0
    conflicts: int = 0


@dataclass
class LabelSession:
    """The labelling state of one browser (one technician, one environment)."""

    store: Store
    environment_id: int
    author: str
    suggest: SuggestFn | None = None
    timer: ActiveTimer = field(default_factory=ActiveTimer)
    # Runs each store write, in order: at once by default; the UI hands them to a writer thread
    # so a slow disk never holds up the next frame.
    run_write: WriteFn = write_now

    def __post_init__(self) -> None:
        self.lock = threading.RLock()  # viser runs plain callbacks on a thread pool
        self.label_order = self.store.environment(self.environment_id).label_order
        self.order: list[int] = capture_order(self.store, self.environment_id, self.label_order)
        self.position = -1
        self.capture: Capture | None = None
        self.plane: ImagePlane | None = None
        self.history = BoxEdits()
        self.selected: int | None = None
        self.first_corner: tuple[float, float] | None = None
        self.drag: Drag | None = None
        self.hidden = False
        self.suggestions: list[Suggestion] = []
        self.suggestion_model: str | None = None
        # The suggestions shown with each set of boxes of this capture, so an undo brings back
        # the dashed box it un-accepts (and a redo takes it away again).
        self._offered: dict[tuple[Box, ...], list[Suggestion]] = {}
        self.default_status = DoorStatus.CLOSED
        # "Tighten new boxes": each box drawn or suggestion accepted is fitted to the door's
        # edges at once (the T key does it for the selected box either way).
        self.tighten_new = False
        self._pixels: tuple[int, np.ndarray] | None = None  # (capture id, its image), loaded on demand
        self.notices: list[str] = []
        self.counters = SessionCounters()
        self.saves = SaveQueue(self.store, self.author, self.run_write)

    # ------------------------------------------------------------------ navigation
    @property
    def boxes(self) -> list[Box]:
        return self.history.boxes

    def refresh_order(self) -> None:
        """Pick up captures imported since the session began and the environment's label order
        setting (keeps the current one)."""
        current = self.capture.id if self.capture else None
        self.label_order = self.store.environment(self.environment_id).label_order
        self.order = capture_order(self.store, self.environment_id, self.label_order)
        if current in self.order:
            self.position = self.order.index(current)

    def follow_order(self, finished: int | None = None) -> None:
        """Before moving on: take a changed label order setting, and in the active order rank
        again what comes after the current capture (labels saved and models arrived since
        change it); what came before stays where the technician saw it. `finished`: a capture
        just labelled whose save may still be on its way."""
        label_order = self.store.environment(self.environment_id).label_order
        if label_order != self.label_order:
            self.refresh_order()
            return
        if label_order != ACTIVE or self.position < 0:
            return
        kept = self.order[:self.position + 1]
        seen = set(kept)
        fresh = capture_order(self.store, self.environment_id, label_order,
                              labelled_too=[finished] if finished is not None else [])
        self.order = kept + [cid for cid in fresh if cid not in seen]

    def first_unlabelled(self) -> int:
        """Position of the first capture, in the session's order, nobody has labelled or skipped yet."""
        states = {c.id: c.state for c in self.store.captures(self.environment_id)}
        for i, cid in enumerate(self.order):
            if states.get(cid) == "unlabelled":
                return i
        return 0

    def open(self, position: int) -> None:
        """Leave the current capture (its active time is recorded) and show the one at `position`."""
        with self.lock:
            if not self.order:
                return
            position = min(max(position, 0), len(self.order) - 1)
            self.leave()
            self.position = position
            self.saves.wait_for(self.order[position])  # its save may still be queued: read after it
            self.apply_writes()
            self.capture = self.store.capture(self.order[position])
            self.saves.set_base(self.capture)
            self.plane = ImagePlane.for_image(self.capture.width, self.capture.height)
            self.history = BoxEdits(self.store.boxes(self.capture.id), width=self.capture.width,
                                    height=self.capture.height, image=f"capture {self.capture.id}")
            self.selected = None
            self.first_corner = None
            self.drag = None
            self.suggestions, self.suggestion_model = [], None
            self._offered = {}
            if self.suggest is not None:
                self.set_suggestions(*self.suggest(self.capture))
            self.timer.start()

    def open_capture(self, capture_id: int) -> None:
        """Jump to a capture by id (the map view, a link)."""
        with self.lock:
            if capture_id not in self.order:
                self.refresh_order()
            if capture_id not in self.order:
                self.notices.append(f"capture {capture_id} is not in this environment")
                return
            self.open(self.order.index(capture_id))

    def next(self) -> None:
        self._key()
        with self.lock:
            self.follow_order()
            self.open(self.position + 1)

    def previous(self) -> None:
        self._key()
        self.open(self.position - 1)

    def leave(self) -> None:
        """Save what a failed save left behind and record the active time spent here."""
        if self.capture is None:
            return
        if self.history.dirty:
            self._save()
        seconds = self.timer.stop()
        if seconds > 0:
            self.saves.record_label_time(self.capture.id, seconds)

    # ------------------------------------------------------------------ suggestions
    def set_suggestions(self, model: str | None, suggestions: Sequence[Suggestion]) -> None:
        """Show a model's detections for the current capture, except where a box already is;
        of near-duplicates (DETR has no NMS) only the most confident is shown."""
        with self.lock:
            self.suggestion_model = model
            self._offered.setdefault(tuple(self.boxes), [])  # with the states edited before it came
            self._offered = {boxes: shown_suggestions(suggestions, boxes) for boxes in self._offered}
            self.suggestions = list(self._offered[tuple(self.boxes)])

    def accept_all(self) -> None:
        """Enter: every suggestion becomes an ordinary box."""
        with self.lock:
            self._key()
            self._accept_all()

    def accept_all_and_next(self) -> None:
        """Shift+Enter, the capture is done: the suggestions left become boxes, the capture is
        saved as labelled (with no doors when there are none) and the next one opens. One key
        for a capture whose suggestions were right, or were corrected first."""
        with self.lock:
            self._key()
            self._accept_all()
            self._finish()

    def accept(self, index: int, status: DoorStatus | None = None) -> int:
        """A click on suggestion `index`: it becomes an ordinary box (with `status` when
        given), selected; returns the box's index."""
        with self.lock:
            added = self._accept(index, status)
            self._tighten_added([added])
            self._saved_edit(select=added)
            return added

    def _accept(self, index: int, status: DoorStatus | None = None) -> int:
        """Suggestion `index` added as a box (not saved yet); returns the box's index."""
        box = _as_prelabel(self.suggestions.pop(index).box)
        if status is not None:
            box = replace(box, status=DoorStatus(status))
        return self.history.add(box)

    def _accept_all(self) -> None:
        if not self.suggestions:
            return
        accepted = [_as_prelabel(s.box) for s in self.suggestions]
        self.suggestions = []
        kept = len(self.boxes)
        self.history.replace_all(self.boxes + accepted)
        self._tighten_added(range(kept, len(self.boxes)))
        self._saved_edit(select=None)

    # ------------------------------------------------------------------ pointer
    def click(self, u: float, v: float, tolerance: float, *, draw_only: bool = False,
              flip: bool = False) -> None:
        """A click at pixel (u, v); `tolerance` is how many image pixels a few screen pixels are.
        With `draw_only` (Shift+click) it is always a corner, even on another box's outline
        (adjacent doors share edges). With `flip` (Alt+click) a box's outline is selected and
        its status flipped, and a suggestion is accepted with the other status: one click for
        a door the model found with the wrong status; elsewhere it is a plain click."""
        with self.lock:
            self.counters.clicks += 1
            self.timer.tick()
            if self.plane is None or not self.plane.contains(u, v):
                return
            if self.first_corner is not None:  # second corner: the box is done, the tool stays armed
                box = geometry.box_from_corners(self.first_corner, (u, v), self.default_status, self.plane)
                self.first_corner = None
                if box is not None:
                    added = self.history.add(box)
                    self._tighten_added([added])
                    self._saved_edit(select=added)
                return
            hit = None if draw_only else geometry.box_at(self.boxes, u, v, tolerance)
            if hit is not None:
                if flip:
                    self.history.set_status(hit, _other(self.boxes[hit].status))
                    self._saved_edit(select=hit)
                else:
                    self.selected = hit
                return
            inside = None if draw_only else geometry.box_containing([s.box for s in self.suggestions], u, v)
            if inside is not None:
                self.accept(inside, _other(self.suggestions[inside].box.status) if flip else None)
                return
            self.selected = None
            self.first_corner = (u, v)

    def drag_start(self, u: float, v: float, tolerance: float) -> None:
        """Grab a corner (resize), an outline (move), or empty image (draw)."""
        with self.lock:
            self.counters.clicks += 1
            self.timer.tick()
            self.first_corner = None
            boxes = self.boxes
            order = ([self.selected] if self.selected is not None else []) + list(range(len(boxes)))
            for i in order:
                corner = geometry.handle_at(boxes[i], u, v, tolerance)
                if corner is not None:
                    self.selected = i
                    self.drag = Drag("resize", (u, v), i, corner, boxes[i])
                    return
            hit = geometry.box_at(boxes, u, v, tolerance)
            if hit is not None:
                self.selected = hit
                self.drag = Drag("move", (u, v), hit, None, boxes[hit])
                return
            # A suggestion's corner or outline: it is accepted and the drag fits it to the door
            # (one drag for a box the model drew a little off, instead of drawing it again).
            proposed = [s.box for s in self.suggestions]
            grabbed = geometry.nearest_handle(proposed, u, v, tolerance)
            # No tightening here: the drag that follows fits the box by hand.
            if grabbed is not None:
                index = self._accept(grabbed[0])
                self._saved_edit(select=index)
                self.drag = Drag("resize", (u, v), index, grabbed[1], self.boxes[index])
                return
            hit = geometry.box_at(proposed, u, v, tolerance)
            if hit is not None:
                index = self._accept(hit)
                self._saved_edit(select=index)
                self.drag = Drag("move", (u, v), index, None, self.boxes[index])
                return
            self.selected = None
            self.drag = Drag("draw", self.plane.clamp(u, v) if self.plane else (u, v))

    def drag_update(self, u: float, v: float) -> None:
        with self.lock:
            if self.drag is None or self.plane is None:
                return
            d = self.drag
            if d.mode == "draw":
                d.preview = geometry.box_from_corners(d.start, (u, v), self.default_status, self.plane)
            elif d.mode == "move":
                d.preview = geometry.move_box(self.boxes[d.index], u - d.start[0], v - d.start[1], self.plane)
            else:
                d.preview = geometry.resize_box(self.boxes[d.index], d.corner, u, v, self.plane)

    def drag_end(self, u: float, v: float) -> None:
        with self.lock:
            if self.drag is None:
                return
            self.drag_update(u, v)
            d, self.drag = self.drag, None
            self.timer.tick()
            if d.preview is None:
                return
            if d.mode == "draw":
                added = self.history.add(d.preview)
                self._tighten_added([added])
                self._saved_edit(select=added)
            else:
                self.history.replace(d.index, d.preview)
                self._saved_edit(select=d.index)

    def cancel(self) -> None:
        """Escape: drop a half-drawn box and the selection."""
        with self.lock:
            self._key()
            self.first_corner = None
            self.drag = None
            self.selected = None

    # ------------------------------------------------------------------ keys
    def set_status(self, status: DoorStatus) -> None:
        """1 / C, 2 / O: the status of the selected box (and of the next boxes drawn)."""
        with self.lock:
            self._key()
            self.default_status = DoorStatus(status)
            if self.selected is None:
                return
            self.history.set_status(self.selected, status)
            self._saved_edit(select=self.selected)

    def delete_selected(self) -> None:
        with self.lock:
            self._key()
            if self.selected is None:
                return
            self.history.remove(self.selected)
            self._saved_edit(select=None)

    def nudge(self, du: float, dv: float) -> None:
        """Move the selected box by keyboard."""
        with self.lock:
            self._key()
            if self.selected is None or self.plane is None:
                return
            moved = geometry.nudge_box(self.boxes[self.selected], du, dv, self.plane)
            self.history.replace(self.selected, moved)
            self._saved_edit(select=self.selected)

    def tighten_selected(self) -> None:
        """T: fit the selected box to the door's edges (`labeling.tighten`: each side moves at
        most a few pixels; a side with no edge near it stays). One undo step."""
        with self.lock:
            self._key()
            if self.selected is None or self.capture is None:
                return
            self.history.replace(self.selected, tighten_box(self.boxes[self.selected], self._image()))
            self._saved_edit(select=self.selected)

    def set_tighten_new(self, on: bool) -> None:
        """The "tighten new boxes" setting: fit every box drawn or suggestion accepted from now on."""
        with self.lock:
            self.tighten_new = bool(on)

    def _tighten_added(self, indices) -> None:
        """With `tighten_new`: the boxes just added at `indices` fitted to the door's edges, as an
        undo step of its own, so Ctrl+Z gives back the box as drawn (and a second one removes it)."""
        indices = set(indices)
        if not self.tighten_new or not indices or self.capture is None:
            return
        self._offered[tuple(self.boxes)] = list(self.suggestions)  # the step before, for an undo
        image = self._image()
        self.history.replace_all([tighten_box(b, image) if i in indices else b
                                  for i, b in enumerate(self.boxes)])

    def _image(self) -> np.ndarray:
        """The current capture's pixels (read once per capture)."""
        if self._pixels is None or self._pixels[0] != self.capture.id:
            self._pixels = (self.capture.id, self.store.image(self.capture.id))
        return self._pixels[1]

    def undo(self) -> None:
        with self.lock:
            self._key()
            self._step(self.history.undo)

    def redo(self) -> None:
        with self.lock:
            self._key()
            self._step(self.history.redo)

    def _step(self, move: Callable[[], bool]) -> None:
        """An undo or redo step, with the suggestions that were shown with those boxes."""
        if move():
            self.suggestions = list(self._offered.get(tuple(self.boxes), self.suggestions))
            self._saved_edit(select=None)

    def toggle_hidden(self) -> None:
        with self.lock:
            self._key()
            self.hidden = not self.hidden

    def copy_previous(self) -> None:
        """Add the boxes of the previous capture in the order (consecutive frames look alike)."""
        with self.lock:
            self._key()
            if self.position <= 0 or self.plane is None:
                return
            previous = self.store.boxes(self.order[self.position - 1])
            boxes = self.boxes
            added = [_fit(b, self.plane) for b in previous if b not in boxes]
            added = [b for b in added if b is not None]
            if added:
                self.history.replace_all(boxes + added)
                self._saved_edit(select=None)

    def no_doors(self) -> None:
        """One key: this capture has no doors (saved, counts as labelled), then the next one."""
        with self.lock:
            self._key()
            self.suggestions = []
            self.history.clear()
            self._finish()

    def _finish(self) -> None:
        """The capture is labelled as it stands, then the next one opens: its boxes are saved,
        and so is an empty list (no doors here) on a capture not labelled yet."""
        if self.capture is not None and (self.history.dirty or self.capture.state != "labelled"):
            self._save()
        self.follow_order(finished=self.capture.id if self.capture is not None else None)
        self.open(self.position + 1)

    # ------------------------------------------------------------------ after each action
    def _key(self) -> None:
        self.counters.keys += 1
        self.timer.tick()

    def _saved_edit(self, *, select: int | None) -> None:
        """After one edit of the history: select a box and save at once (if anything changed)."""
        self.selected = select if select is None or select < len(self.history.boxes) else None
        self._offered[tuple(self.boxes)] = list(self.suggestions)
        if self.history.dirty:
            self._save()

    def _save(self) -> None:
        """Queue a save of the current box list; a refusal comes back through `apply_writes`."""
        if self.capture is None:
            return
        mine = self.boxes
        self.history.mark_saved()
        self.saves.save(self.capture.id, mine)
        self.apply_writes()

    def apply_writes(self) -> None:
        """Show what finished writes found (new versions, refused saves); UI thread only. On a
        refusal the other technician's boxes are shown and ours stay one undo away."""
        with self.lock:
            saved, refused = self.saves.take_finished()
            self.counters.saves += len(saved)
            if self.capture is not None and self.capture.id in saved:
                self.capture = saved[self.capture.id]
            for cid, refusal in refused.items():
                self.counters.conflicts += 1
                if self.capture is not None and self.capture.id == cid:
                    self.capture = refusal.now
                    self.history.replace_all(refusal.theirs)  # ours stays one Ctrl+Z away
                    self.history.mark_saved()
                    self.selected = None
                self.notices.append(
                    f"Someone else saved capture {cid} meanwhile: their {len(refusal.theirs)} "
                    f"box(es) are shown; your {len(refusal.mine)} box(es) are one undo (Ctrl+Z) away.")


def shown_suggestions(suggestions: Sequence[Suggestion], boxes: Sequence[Box]) -> list[Suggestion]:
    """The suggestions the canvas shows, most confident first: none where a box already is,
    and of near-duplicates (DETR has no NMS) only the most confident."""
    kept: list[Suggestion] = []
    for s in sorted(suggestions, key=lambda s: -s.score):
        if not _covered(s.box, boxes) and not _covered(s.box, [k.box for k in kept]):
            kept.append(s)
    return kept


def _other(status: DoorStatus) -> DoorStatus:
    return DoorStatus.OPEN if status == DoorStatus.CLOSED else DoorStatus.CLOSED


def _as_prelabel(box: Box) -> Box:
    return Box(box.x1, box.y1, box.x2, box.y2, box.status, source="prelabel")


def _fit(box: Box, plane: ImagePlane) -> Box | None:
    """`box` clipped to this image (the previous capture may be larger)."""
    return geometry.box_from_corners((box.x1, box.y1), (box.x2, box.y2), box.status, plane,
                                     source=box.source)


def _covered(candidate: Box, boxes: Sequence[Box], iou: float = 0.7) -> bool:
    """Whether a box already labelled sits where `candidate` is (no need to suggest it):
    continuous IoU, as the standard evaluation measures it, of at least `iou`."""
    if not boxes:
        return False
    labelled = np.array([(b.x1, b.y1, b.x2, b.y2) for b in boxes], dtype=float)
    proposed = np.array([candidate.x1, candidate.y1, candidate.x2, candidate.y2], dtype=float)
    return bool((box_iou(labelled, proposed, paper=False) >= iou).any())
