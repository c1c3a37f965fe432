"""The labelling state machine over a real Store (app/ui/session.py): what a browser tab does."""
from dataclasses import replace

import cv2
import numpy as np
import pytest

from app.label_order import protocol_order
from app.ui.saving import SaveQueue
from app.ui.session import LabelSession, shown_suggestions
from app.ui.timer import ActiveTimer
from labeling import Box, DoorStatus
from storage import Store, Suggestion

W, H = 320, 240
TOL = 3.0


def jpeg(i: int) -> bytes:
    img = np.full((H, W, 3), 40 + 7 * i, np.uint8)
    cv2.rectangle(img, (20 + i, 30), (120 + i, 200), (200, 180, 90), -1)
    return cv2.imencode(".jpg", img)[1].tobytes()


@pytest.fixture
def store(tmp_path):
    s = Store.open(tmp_path / "data")
    env = s.create_environment("floor-1", seed=3)
    for i in range(8):
        s.add_capture(env.id, jpeg(i), robot="r1", pose=(float(i), 0.0, 0.0))
    return s


def session(store, author="ana", **kw):
    env = store.environments()[0]
    s = LabelSession(store, env.id, author, **kw)
    s.open(s.first_unlabelled())
    return s


def test_order_is_test_quarter_first_then_1_2_3(store):
    env = store.environments()[0]
    order = [c.quarter for c in protocol_order(store.captures(env.id))]
    assert order == sorted(order, key=lambda q: (4, 1, 2, 3).index(q))
    s = session(store)
    assert s.capture.quarter == 4 and s.position == 0


def test_two_clicks_draw_a_box_and_a_key_sets_its_status_saved_with_the_author(store):
    s = session(store)
    cap = s.capture
    s.click(30, 40, TOL)
    assert s.first_corner == (30, 40) and store.boxes(cap.id) == []
    s.click(130.5, 200, TOL)
    assert s.boxes == [Box(30, 40, 130.5, 200, DoorStatus.CLOSED)] and s.selected == 0
    s.set_status(DoorStatus.OPEN)
    assert store.boxes(cap.id) == [Box(30, 40, 130.5, 200, DoorStatus.OPEN)]
    saved = store.capture(cap.id)
    assert saved.state == "labelled" and saved.version == s.capture.version
    assert store.history(cap.id)[-1].replaced_by == "ana"
    # the tool stays armed: the next two clicks make a second box, with the last status used
    s.click(200, 50, TOL)
    s.click(260, 150, TOL)
    assert [b.status for b in store.boxes(cap.id)] == [DoorStatus.OPEN, DoorStatus.OPEN]


def test_select_delete_undo_redo_each_saved(store):
    s = session(store)
    cap = s.capture
    for a, b in [((10, 10), (100, 100)), ((150, 20), (300, 220))]:
        s.click(*a, TOL)
        s.click(*b, TOL)
    s.click(150, 30, TOL)  # on the second box's left edge
    assert s.selected == 1
    s.delete_selected()
    assert len(store.boxes(cap.id)) == 1
    s.undo()
    assert len(store.boxes(cap.id)) == 2
    s.undo()
    s.undo()
    assert store.boxes(cap.id) == [] and store.capture(cap.id).state == "labelled"
    s.redo()
    assert store.boxes(cap.id) == [Box(10, 10, 100, 100, DoorStatus.CLOSED)]


def test_drag_draws_moves_and_resizes(store):
    s = session(store)
    cap = s.capture
    s.drag_start(20, 20, TOL)
    s.drag_update(60, 60)
    assert s.drag.preview == Box(20, 20, 60, 60, DoorStatus.CLOSED) and store.boxes(cap.id) == []
    s.drag_end(100, 150)
    assert store.boxes(cap.id) == [Box(20, 20, 100, 150, DoorStatus.CLOSED)]
    s.drag_start(20, 80, TOL)  # grab the left edge: move
    s.drag_end(50, 90)
    assert store.boxes(cap.id) == [Box(50, 30, 130, 160, DoorStatus.CLOSED)]
    s.drag_start(130, 160, TOL)  # grab the bottom-right corner: resize
    s.drag_end(200, 230)
    assert store.boxes(cap.id) == [Box(50, 30, 200, 230, DoorStatus.CLOSED)]


def test_a_conflicting_save_shows_theirs_and_keeps_ours_one_undo_away(store):
    ana, bo = session(store, "ana"), session(store, "bo")
    assert ana.capture.id == bo.capture.id
    ana.click(10, 10, TOL)
    ana.click(100, 100, TOL)
    bo.click(200, 20, TOL)
    bo.click(300, 200, TOL)  # bo's base version is stale: refused, nothing overwritten
    cap = ana.capture.id
    assert store.boxes(cap) == [Box(10, 10, 100, 100, DoorStatus.CLOSED)]
    assert bo.boxes == store.boxes(cap) and bo.counters.conflicts == 1
    assert "Someone else saved" in bo.notices[0]
    bo.undo()  # bring ours back on top of theirs, knowingly
    assert store.boxes(cap) == [Box(200, 20, 300, 200, DoorStatus.CLOSED)]
    assert [h.replaced_by for h in store.history(cap)][-1] == "bo"


def test_suggestions_accept_all_or_one_click_each(store):
    s = session(store)
    suggested = [Suggestion(Box(10, 10, 60, 120, DoorStatus.OPEN, "prelabel"), 0.9, "gd"),
                 Suggestion(Box(100, 10, 160, 120, DoorStatus.CLOSED, "prelabel"), 0.8, "gd")]
    s.set_suggestions("gd", suggested)
    s.click(130, 60, TOL)  # inside the second: accepted alone
    assert store.boxes(s.capture.id) == [suggested[1].box] and len(s.suggestions) == 1
    s.accept_all()
    boxes = store.boxes(s.capture.id)
    assert boxes == [suggested[1].box, suggested[0].box] and {b.source for b in boxes} == {"prelabel"}
    s.set_suggestions("gd", suggested)  # both already labelled: nothing left to suggest
    assert s.suggestions == []
    twin = Suggestion(Box(201, 11, 251, 121, DoorStatus.OPEN, "prelabel"), 0.6, "gd")
    s.set_suggestions("gd", [twin, Suggestion(Box(200, 10, 250, 120, DoorStatus.OPEN), 0.7, "gd")])
    assert [x.score for x in s.suggestions] == [0.7]  # near-duplicates: the most confident


def test_undo_brings_back_the_suggestion_it_unaccepts_and_redo_takes_it_again(store):
    s = session(store)
    cap = s.capture.id
    first, second = (Suggestion(Box(10, 10, 60, 120, DoorStatus.OPEN, "prelabel"), 0.9, "gd"),
                     Suggestion(Box(100, 10, 160, 120, DoorStatus.CLOSED, "prelabel"), 0.8, "gd"))
    s.click(200, 20, TOL)
    s.click(260, 150, TOL)  # drawn before the model answered
    s.set_suggestions("gd", [first, second])
    s.click(30, 60, TOL)  # the first, by a click
    s.accept_all()  # then the second
    assert s.suggestions == [] and len(store.boxes(cap)) == 3
    s.undo()
    assert s.suggestions == [second] and len(store.boxes(cap)) == 2
    s.undo()
    assert s.suggestions == [first, second]
    s.undo()  # back before the drawn box: the model's suggestions stay
    assert s.suggestions == [first, second] and store.boxes(cap) == []
    s.redo()
    s.redo()
    assert s.suggestions == [second] and len(store.boxes(cap)) == 2


def test_shift_enter_accepts_what_is_left_saves_and_moves_on(store):
    s = session(store)
    first = s.capture.id
    door = Suggestion(Box(10, 10, 60, 120, DoorStatus.OPEN, "prelabel"), 0.9, "gd")
    s.set_suggestions("gd", [door])
    s.click(200, 20, TOL)
    s.click(260, 150, TOL)  # a door the model missed, drawn first
    s.accept_all_and_next()
    assert store.boxes(first) == [Box(200, 20, 260, 150, DoorStatus.CLOSED), door.box]
    assert store.capture(first).state == "labelled" and s.position == 1
    assert s.counters.keys == 1 and s.counters.clicks == 2
    # nothing suggested and nothing drawn: done means "no doors here", and it counts as labelled
    second = s.capture.id
    s.accept_all_and_next()
    assert store.capture(second).state == "labelled" and store.boxes(second) == [] and s.position == 2


def test_alt_click_accepts_a_suggestion_with_the_other_status_or_flips_a_box(store):
    s = session(store)
    cap = s.capture.id
    s.set_suggestions("gd", [Suggestion(Box(10, 10, 60, 120, DoorStatus.OPEN, "prelabel"), 0.9, "gd")])
    s.click(30, 60, TOL, flip=True)  # inside the suggestion
    assert store.boxes(cap) == [Box(10, 10, 60, 120, DoorStatus.CLOSED, "prelabel")] and s.suggestions == []
    s.click(60, 60, TOL, flip=True)  # on the box's right edge: back to open, selected
    assert store.boxes(cap)[0].status == DoorStatus.OPEN and s.selected == 0
    s.click(200, 50, TOL, flip=True)  # empty image: a plain click, the first corner of a box
    assert s.first_corner == (200, 50)
    s.undo()
    s.undo()
    assert store.boxes(cap) == []  # each flip is its own undo step


def test_dragging_a_suggestion_corner_accepts_it_and_fits_it(store):
    s = session(store)
    cap = s.capture.id
    s.set_suggestions("gd", [Suggestion(Box(10, 10, 60, 120, DoorStatus.OPEN, "prelabel"), 0.9, "gd"),
                             Suggestion(Box(100, 10, 160, 120, DoorStatus.CLOSED, "prelabel"), 0.8, "gd")])
    s.drag_start(60.5, 119, TOL)  # the first one's bottom-right corner
    s.drag_update(70, 140)
    s.drag_end(72, 150)
    assert store.boxes(cap) == [Box(10, 10, 72, 150, DoorStatus.OPEN, "prelabel")]
    assert [x.box.x1 for x in s.suggestions] == [100] and s.selected == 0
    s.drag_start(130, 10, TOL)  # the other's top edge: accepted and moved
    s.drag_end(130, 30)
    assert store.boxes(cap)[1] == Box(100, 30, 160, 140, DoorStatus.CLOSED, "prelabel")
    assert s.suggestions == []
    s.undo()
    s.undo()  # the move, then the acceptance
    assert store.boxes(cap) == [Box(10, 10, 72, 150, DoorStatus.OPEN, "prelabel")]


def test_no_doors_counts_as_labelled_and_moves_on(store):
    s = session(store)
    first = s.capture.id
    s.no_doors()
    assert store.capture(first).state == "labelled" and store.boxes(first) == []
    assert s.capture.id != first and s.position == 1


def test_copy_previous_boxes(store):
    s = session(store)
    s.click(10, 10, TOL)
    s.click(100, 100, TOL)
    s.next()
    s.copy_previous()
    assert store.boxes(s.capture.id) == [Box(10, 10, 100, 100, DoorStatus.CLOSED)]


def test_active_time_skips_idle_gaps_and_is_stored_on_leaving(store):
    now = [0.0]
    s = session(store, timer=ActiveTimer(clock=lambda: now[0]))
    s.timer.start()
    cap = s.capture.id
    for t in (5.0, 12.0, 200.0, 203.0):  # the 188 s gap is a coffee break
        now[0] = t
        s.click(10 + t % 50, 10, TOL)
    s.next()
    row = store.db.execute("SELECT seconds, author FROM label_time WHERE capture_id = ?", [cap]).fetchone()
    assert row == (pytest.approx(15.0), "ana")


def test_timer_ignores_gaps_over_the_idle_limit():
    now = [0.0]
    t = ActiveTimer(idle_s=60, clock=lambda: now[0])
    t.start()
    for x in (30, 90, 151, 160):
        now[0] = x
        t.tick()
    assert t.stop() == pytest.approx(30 + 60 + 9)


def test_click_outside_the_image_does_nothing(store):
    s = session(store)
    s.click(-5, 10, TOL)
    s.click(W + 10, 10, TOL)
    assert s.first_corner is None and s.boxes == []


def test_shift_click_draws_even_on_an_adjacent_box_outline(store):
    s = session(store)
    s.click(10, 10, TOL)
    s.click(100, 200, TOL)
    s.click(101, 10, TOL)  # on the first box's right edge: selects it
    assert s.selected == 0 and s.first_corner is None
    s.click(101, 10, TOL, draw_only=True)
    s.click(180, 200, TOL, draw_only=True)
    assert store.boxes(s.capture.id)[1] == Box(101, 10, 180, 200, DoorStatus.CLOSED)


class QueuedWriter:
    """Holds writes until `run()`, like the UI's writer thread on a slow disk."""

    def __init__(self):
        self.queue = []

    def __call__(self, write):
        from concurrent.futures import Future

        future = Future()
        self.queue.append((write, future))
        return future

    def run(self):
        while self.queue:
            write, future = self.queue.pop(0)
            write()
            future.set_result(None)


def test_queued_saves_chain_their_versions_and_a_conflict_voids_the_rest(store):
    writer = QueuedWriter()
    bo = session(store, "bo", run_write=writer)
    ana = session(store, "ana")
    cap = bo.capture.id
    bo.click(10, 10, TOL)
    bo.click(100, 100, TOL)
    bo.set_status(DoorStatus.OPEN)
    assert len(writer.queue) == 2 and store.boxes(cap) == []
    writer.run()  # two saves in a row, each on the version the one before made: no conflict
    assert store.boxes(cap) == [Box(10, 10, 100, 100, DoorStatus.OPEN)] and bo.counters.conflicts == 0
    ana.open(ana.position)  # ana now sees bo's box ...
    bo.click(200, 20, TOL)
    bo.click(300, 200, TOL)  # ... bo adds one (queued) ...
    bo.delete_selected()     # ... and deletes it again (queued)
    ana.click(150, 150, TOL)
    ana.click(170, 220, TOL)  # ana saves first
    writer.run()
    bo.apply_writes()  # what the UI does when the writer reports back
    assert bo.counters.conflicts == 1 and len(store.boxes(cap)) == 2  # ana's set, untouched
    assert bo.boxes == store.boxes(cap) and "Someone else saved" in bo.notices[-1]
    bo.undo()
    writer.run()
    assert store.boxes(cap) == [Box(10, 10, 100, 100, DoorStatus.OPEN)]  # bo's latest, knowingly


def test_going_back_to_a_capture_waits_for_its_queued_save(store):
    import threading

    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(1)
    gate = threading.Event()
    pool.submit(gate.wait)  # the writer is busy elsewhere
    s = session(store, run_write=lambda write: pool.submit(write))
    first = s.capture.id
    s.click(10, 10, TOL)
    s.click(100, 100, TOL)
    s.next()
    threading.Timer(0.2, gate.set).start()
    s.previous()  # reads the capture only after its save went through
    assert s.capture.id == first and s.boxes == [Box(10, 10, 100, 100, DoorStatus.CLOSED)]
    pool.shutdown(wait=True)


# ---------------------------------------------------------------------- SaveQueue on its own
def first_capture(store):
    return store.captures(store.environments()[0].id)[0]


def test_save_queue_chains_versions_and_reports_the_last_save_of_each_capture(store):
    cap, other = store.captures(store.environments()[0].id)[:2]
    writer = QueuedWriter()
    saves = SaveQueue(store, "ana", writer)
    saves.set_base(cap)
    saves.set_base(other)
    door = Box(10, 10, 100, 100, DoorStatus.CLOSED)
    saves.save(cap.id, [door])
    saves.save(cap.id, [door, Box(150, 20, 300, 220, DoorStatus.OPEN)])
    saves.save(other.id, [])
    assert store.boxes(cap.id) == [] and saves.take_finished() == ({}, {})  # nothing written yet
    writer.run()
    saved, refused = saves.take_finished()
    assert refused == {} and set(saved) == {cap.id, other.id}
    assert saved[cap.id] == store.capture(cap.id) and saved[cap.id].version == cap.version + 2
    assert len(store.boxes(cap.id)) == 2 and store.capture(other.id).state == "labelled"
    assert [h.replaced_by for h in store.history(cap.id)][-1] == "ana"
    assert saves.take_finished() == ({}, {})  # each outcome is handed over once


def test_save_queue_on_a_stale_version_keeps_theirs_and_voids_the_saves_queued_after(store):
    cap = first_capture(store)
    writer = QueuedWriter()
    saves = SaveQueue(store, "bo", writer)
    saves.set_base(cap)
    theirs = [Box(150, 150, 170, 220, DoorStatus.OPEN)]
    store.save_boxes(cap.id, theirs, author="ana", base_version=cap.version)  # ana saves first
    mine = [Box(10, 10, 100, 100, DoorStatus.CLOSED)]
    saves.save(cap.id, mine)
    saves.save(cap.id, mine + [Box(200, 20, 300, 200, DoorStatus.CLOSED)])  # built on the first
    writer.run()
    saved, refused = saves.take_finished()
    assert saved == {} and store.boxes(cap.id) == theirs  # neither save overwrote ana's
    refusal = refused[cap.id]
    assert refusal.mine == mine and refusal.theirs == theirs and refusal.now == store.capture(cap.id)
    saves.save(cap.id, mine)  # a save queued after the refusal builds on ana's version
    writer.run()
    assert store.boxes(cap.id) == mine and saves.take_finished()[0][cap.id].version == refusal.now.version + 1


def test_save_queue_writes_in_queue_order_and_waits_for_a_capture(store):
    import threading

    from concurrent.futures import ThreadPoolExecutor

    cap = first_capture(store)
    written = []
    pool = ThreadPoolExecutor(1)
    gate = threading.Event()
    pool.submit(gate.wait)  # the writer is busy elsewhere

    def run_write(write):
        def logged():
            write()
            written.append(len(store.boxes(cap.id)))
        return pool.submit(logged)

    saves = SaveQueue(store, "ana", run_write)
    saves.set_base(cap)
    for n in (1, 2, 3):
        saves.save(cap.id, [Box(10 + 60 * i, 10, 60 + 60 * i, 100, DoorStatus.CLOSED) for i in range(n)])
    saves.record_label_time(cap.id, 4.5)
    threading.Timer(0.2, gate.set).start()
    saves.wait_for(cap.id)  # returns once the last save is in the store
    assert len(store.boxes(cap.id)) == 3 and store.capture(cap.id).version == cap.version + 3
    pool.shutdown(wait=True)
    assert written == [1, 2, 3, 3]  # the label time went after the saves queued before it
    row = store.db.execute("SELECT seconds, author FROM label_time WHERE capture_id = ?", [cap.id]).fetchone()
    assert row == (pytest.approx(4.5), "ana")


def test_a_suggestion_is_hidden_from_an_iou_of_0_7_with_a_labelled_box():
    labelled = [Box(0, 0, 100, 100, DoorStatus.CLOSED)]
    at = Suggestion(Box(0, 0, 100, 70, DoorStatus.CLOSED), 0.9, "gd")  # IoU 0.7 exactly
    under = Suggestion(Box(0, 0, 100, 69, DoorStatus.CLOSED), 0.9, "gd")
    assert shown_suggestions([at], labelled) == [] and shown_suggestions([under], labelled) == [under]
    assert shown_suggestions([at, under], []) == [at]  # near-duplicates: one is shown


# ---------------------------------------------------------------------- tightening to the door
def painted_door(store, capture_id) -> Box:
    """The bright rectangle `jpeg` paints, as a box on pixel boundaries (found in the image)."""
    bright = store.image(capture_id)[..., 0] > 120
    cols, rows = np.flatnonzero(bright.any(axis=0)), np.flatnonzero(bright.any(axis=1))
    return Box(cols[0], rows[0], cols[-1] + 1, rows[-1] + 1, DoorStatus.CLOSED)


def test_t_tightens_the_selected_box_and_ctrl_z_undoes_it(store):
    from app.ui.keys import KEYMAP

    assert ("T", None, "tighten_selected") in [(k, m, a) for _, k, m, a, _ in KEYMAP]
    s = session(store)
    cap = s.capture.id
    door = painted_door(store, cap)
    s.click(door.x1 - 5, door.y1 + 4, TOL)
    s.click(door.x2 + 3.5, door.y2 - 6, TOL)
    drawn = store.boxes(cap)[0]
    assert s.selected == 0 and drawn != door
    s.tighten_selected()
    assert store.boxes(cap) == [door] and s.selected == 0
    s.undo()
    assert store.boxes(cap) == [drawn]
    s.redo()
    assert store.boxes(cap) == [door]
    s.cancel()  # nothing selected: T does nothing
    versions = store.capture(cap).version
    s.tighten_selected()
    assert store.capture(cap).version == versions and s.boxes == [door]


def test_tighten_new_boxes_fits_each_drawn_box_and_accepted_suggestion(store):
    s = session(store)
    cap = s.capture.id
    door = painted_door(store, cap)
    s.set_tighten_new(True)
    s.click(door.x1 + 3, door.y1 - 6, TOL)
    s.click(door.x2 - 4, door.y2 + 5, TOL)
    assert store.boxes(cap) == [door]
    s.undo()  # the tightening is its own step: first the box as drawn comes back ...
    assert store.boxes(cap) == [Box(door.x1 + 3, door.y1 - 6, door.x2 - 4, door.y2 + 5, DoorStatus.CLOSED)]
    s.undo()  # ... then it goes
    assert store.boxes(cap) == []
    rough = Box(door.x1 - 4, door.y1 + 5, door.x2 + 6, door.y2 - 3, DoorStatus.OPEN, "prelabel")
    s.set_suggestions("gd", [Suggestion(rough, 0.9, "gd")])
    s.accept_all()
    (accepted,) = store.boxes(cap)
    assert accepted == replace(door, status=DoorStatus.OPEN) and accepted.source == "prelabel"
    s.undo()
    assert store.boxes(cap) == [rough] and s.suggestions == []
    s.undo()
    assert store.boxes(cap) == [] and [x.box for x in s.suggestions] == [rough]
    s.set_tighten_new(False)
    s.click(door.x1 + 3, door.y1 - 6, TOL)
    s.click(door.x2 - 4, door.y2 + 5, TOL)
    assert store.boxes(cap) == [Box(door.x1 + 3, door.y1 - 6, door.x2 - 4, door.y2 + 5, DoorStatus.CLOSED)]
