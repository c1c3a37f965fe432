"""The labelling UI in a real headless Chromium: clicks and keys in, rows in SQLite out.

Each step leaves a screenshot under test-artifacts/ (git-ignored) to look at.
"""
import time

import numpy as np

import pytest

from bench._common import DOOR_SCENE_SIZE, door_panels
from bench.browser import browser_page, browsers
from labeling import Box, DoorStatus
from storage import Suggestion

W, H = DOOR_SCENE_SIZE

pytestmark = pytest.mark.e2e
PX_TOL = 2.0


def in_order(store):
    from app.label_order import protocol_order

    env = store.environments()[0]
    return protocol_order(store.captures(env.id))


def first_capture(store):
    return in_order(store)[0]


def assert_box_at(box: Box, corners, status):
    (u1, v1), (u2, v2) = corners
    got = (box.x1, box.y1, box.x2, box.y2)
    want = (min(u1, u2), min(v1, v2), max(u1, u2), max(v1, v2))
    assert all(abs(g - w) <= PX_TOL for g, w in zip(got, want)), (got, want)
    assert box.status == status


def stored_after(store, capture_id, before, timeout_s=10.0):
    """The capture's stored boxes once they differ from `before` (saves are asynchronous)."""
    deadline = time.time() + timeout_s
    while store.boxes(capture_id) == before and time.time() < deadline:
        time.sleep(0.05)
    return store.boxes(capture_id)


def test_draw_two_boxes_set_status_next_reload_and_find_them_in_sqlite(ui, labelled_store):
    store = labelled_store
    cap = first_capture(store)
    with browser_page(ui.url) as tech:
        tech.sign_in("ana", by="enter")   # Enter in the name field starts labelling
        tech.wait_text(rf"Capture 1 / 8\S* · id {cap.id}\b")
        tech.shot("01-start")
        clicked = []
        for (a, b), key in [(((62.5, 91), (181, 399)), "2"), (((300, 120), (377, 390)), "c")]:
            pa = tech.pixel_of_screen(*tech.click_pixel(*a, W, H), W, H)
            tech.wait_text("click the opposite corner")
            pb = tech.pixel_of_screen(*tech.click_pixel(*b, W, H), W, H)
            n = len(clicked) + 1
            tech.wait_text(rf"Boxes: {n} .*selected #{n}")
            tech.press(key)
            tech.wait_text(rf"selected #{n} {'open' if key == '2' else 'closed'}")
            clicked.append((pa, pb))
        tech.shot("02-two-boxes")
        tech.press("n")
        tech.wait_text(r"Capture 2 / 8")
        tech.shot("03-next-capture")
        tech.page.reload()
        tech.wait_text(r"Capture 2 / 8")  # the first capture is labelled: we resume after it
        assert "Who is labelling" not in tech.page.inner_text("body")  # asked once per browser
        tech.shot("04-after-reload")
        tech.press("p")
        tech.wait_text(rf"Capture 1 / 8.*labelled ✓")
        tech.wait_text(r"Boxes: 2 \(1 open, 1 closed\)")
        tech.shot("05-boxes-back-after-reload")
    boxes = store.boxes(cap.id)
    assert len(boxes) == 2
    assert_box_at(boxes[0], clicked[0], DoorStatus.OPEN)
    assert_box_at(boxes[1], clicked[1], DoorStatus.CLOSED)
    author = store.db.execute("SELECT labelled_by FROM captures WHERE id = ?", [cap.id]).fetchone()[0]
    assert author == "ana"
    seconds = store.db.execute("SELECT SUM(seconds) FROM label_time WHERE capture_id = ?", [cap.id]).fetchone()[0]
    assert seconds and seconds > 1.0  # the clicks above took a few real seconds


def test_undo_redo_delete_and_drag_in_the_browser(ui, labelled_store):
    store = labelled_store
    cap = first_capture(store)
    with browser_page(ui.url) as tech:
        tech.sign_in("bo")
        tech.wait_text(rf"id {cap.id}\b")
        tech.drag_pixels((100, 100), (220, 380), W, H)
        tech.wait_text(r"Boxes: 1 ")
        tech.shot("06-dragged-box")
        assert len(store.boxes(cap.id)) == 1
        tech.press("Control+z")
        tech.wait_text(r"Boxes: 0 ")
        assert store.boxes(cap.id) == []
        tech.shot("07-undone")
        tech.press("Control+Shift+z")
        tech.wait_text(r"Boxes: 1 ")
        (box,) = store.boxes(cap.id)
        tech.click_pixel(box.x1, (box.y1 + box.y2) / 2, W, H)  # its left edge: select
        tech.wait_text(r"selected #1")
        tech.press("x")
        tech.wait_text(r"Boxes: 0 ")
        assert store.boxes(cap.id) == []
        tech.shot("08-deleted")


def test_accept_suggestions_with_enter_and_by_click(ui, labelled_store):
    store = labelled_store
    cap = first_capture(store)
    proposals = [Suggestion(Box(60, 90, 180, 400, DoorStatus.OPEN, "prelabel"), 0.93, "gd-small"),
                 Suggestion(Box(280, 110, 360, 390, DoorStatus.CLOSED, "prelabel"), 0.81, "gd-small")]
    store.save_suggestions(cap.id, proposals, model="gd-small")
    second = in_order(store)[1]
    with browser_page(ui.url) as tech:
        tech.sign_in("cy")
        tech.wait_text(r"Suggestions: 2 from model gd-small")
        tech.shot("09-suggestions-dashed")
        tech.press("Enter")
        tech.wait_text(r"Boxes: 2 \(1 open, 1 closed\)")
        tech.shot("10-suggestions-accepted")
    assert store.boxes(cap.id) == [p.box for p in proposals]
    assert {b.source for b in store.boxes(cap.id)} == {"prelabel"}
    store.save_suggestions(second.id, proposals[:1], model="gd-small")
    with browser_page(ui.url) as tech:
        tech.sign_in("cy")
        tech.wait_text(r"Capture 2 / 8")
        tech.press("p")
        tech.press("n")  # there and back: the suggestion of capture 2 is shown again
        tech.wait_text(rf"Capture 2 / 8 · id {second.id}\b")
        tech.wait_text(r"Suggestions: 1 from model gd-small")
        tech.click_pixel(120, 250, W, H)  # inside the dashed box: accepts that one
        tech.wait_text(r"Boxes: 1 \(1 open")
        tech.shot("11-suggestion-accepted-by-click")
    assert store.boxes(second.id) == [proposals[0].box]


def test_correct_suggestions_alt_click_drag_a_corner_then_shift_enter(ui, labelled_store):
    store = labelled_store
    cap, second = in_order(store)[:2]
    proposals = [Suggestion(Box(60, 90, 180, 400, DoorStatus.OPEN, "prelabel"), 0.93, "gd-small"),
                 Suggestion(Box(280, 110, 340, 350, DoorStatus.CLOSED, "prelabel"), 0.81, "gd-small"),
                 Suggestion(Box(450, 100, 560, 300, DoorStatus.CLOSED, "prelabel"), 0.77, "gd-small")]
    store.save_suggestions(cap.id, proposals, model="gd-small")
    with browser_page(ui.url) as tech:
        tech.sign_in("di")
        tech.wait_text(r"Suggestions: 3 from model gd-small")
        tech.close_toasts()
        tech.click_pixel(120, 250, W, H, alt=True)  # right box, wrong status: one Alt+click
        tech.wait_text(r"Boxes: 1 \(0 open, 1 closed\) · selected #1 closed")
        tech.drag_pixels((340, 350), (362, 391), W, H)  # too short: its corner onto the door's
        tech.wait_text(r"Boxes: 2 .*selected #2 closed")
        tech.shot("12-suggestions-corrected")
        tech.press("Shift+Enter")  # the third as it is, saved, and on to the next capture
        tech.wait_text(rf"Capture 2 / 8 · id {second.id}\b")
        tech.shot("13-done-next")
        assert (tech.clicks, tech.keys) == (2, 1)  # three doors: two clicks and a key
    boxes = store.boxes(cap.id)
    assert [b.status for b in boxes] == [DoorStatus.CLOSED, DoorStatus.CLOSED, DoorStatus.CLOSED]
    assert (boxes[0].x1, boxes[0].y1, boxes[0].x2, boxes[0].y2) == (60, 90, 180, 400)
    grown = (boxes[1].x1, boxes[1].y1, boxes[1].x2, boxes[1].y2)
    assert all(abs(g - w) <= PX_TOL for g, w in zip(grown, (280, 110, 362, 391))), grown
    assert boxes[2] == proposals[2].box and store.capture(cap.id).state == "labelled"


def test_conflict_between_two_browsers_loses_nothing(ui, labelled_store):
    store = labelled_store
    cap = first_capture(store)
    with browsers(ui.url, 2) as (ana, bo):
        ana.sign_in("ana")
        bo.sign_in("bo")
        for tech in (ana, bo):
            tech.wait_text(rf"id {cap.id}\b")
        ana.click_pixel(60, 90, W, H)
        ana.click_pixel(180, 400, W, H)
        ana.wait_text(r"Boxes: 1 ")
        bo.click_pixel(300, 110, W, H)
        bo.click_pixel(370, 390, W, H)
        bo.wait_text(r"Someone else saved capture")
        bo.wait_text(r"Boxes: 1 ")
        bo.shot("12-conflict-notice")
        (saved,) = store.boxes(cap.id)
        assert saved.x1 < 100  # ana's box stayed; bo's edit was refused, not written over it
        bo.press("Control+z")  # bo brings back their own box, knowingly
        bo.wait_text(r"Boxes: 1 ")
        time.sleep(0.5)
        (saved,) = store.boxes(cap.id)
        assert saved.x1 > 250
        last = store.history(cap.id)[-1]  # ana's set is kept, replaced by bo in the open
        assert (last.author, last.replaced_by) == ("ana", "bo") and last.boxes[0].x1 < 100
        bo.shot("13-conflict-resolved")


def test_camera_stays_put_after_wheel_pan_and_orbit(ui, labelled_store):
    store = labelled_store
    cap = first_capture(store)
    with browser_page(ui.url) as tech:
        tech.sign_in("dee")
        tech.wait_text(rf"id {cap.id}\b")
        c = tech.canvas_box()
        centre = (c["x"] + c["width"] / 2, c["y"] + c["height"] / 2)
        tech.page.mouse.move(*centre)
        tech.page.mouse.wheel(0, -800)  # zoom in
        time.sleep(0.5)
        tech.page.mouse.down(button="right")  # pan
        tech.page.mouse.move(centre[0] + 150, centre[1] + 90, steps=8)
        tech.page.mouse.up(button="right")
        corner = (c["x"] + 5, c["y"] + c["height"] - 5)  # the letterbox, off the image: orbit
        tech.page.mouse.move(*corner)
        tech.page.mouse.down()
        tech.page.mouse.move(corner[0] + 200, corner[1] - 150, steps=8)
        tech.page.mouse.up()
        tech.page.keyboard.press("ArrowLeft")
        time.sleep(1.5)
        tech.shot("14-camera-after-wheel-pan-orbit")
        a = tech.pixel_of_screen(*tech.click_pixel(200, 150, W, H), W, H)
        b = tech.pixel_of_screen(*tech.click_pixel(420, 330, W, H), W, H)
        tech.wait_text(r"Boxes: 1 ")
    (box,) = store.boxes(cap.id)
    assert_box_at(box, (a, b), DoorStatus.CLOSED)  # the image is exactly where it started


def test_dashboard_shows_job_progress_live(ui, labelled_store):
    from storage.queue import JobQueue

    queue = JobQueue(labelled_store)
    job = queue.enqueue("qualify", {"environment": "corridor", "quarter": 1})
    with browser_page(ui.url) as tech:
        tech.sign_in("eve")
        tech.wait_text(r"Capture 1 / 8")
        tech.page.get_by_role("tab", name="Dashboard").click()
        tech.wait_text(rf"#{job.id} qualify · queued")
        claimed = queue.claim("test-worker")
        queue.progress(claimed.id, "test-worker", fraction=0.4, epoch=16, epochs=40, loss=0.731, eta_s=95)
        tech.wait_text(rf"#{job.id} qualify · running · epoch 16/40 · loss 0.731 · ETA 1 min 35 s")
        tech.shot("15-dashboard-job-progress")
        bar = tech.page.get_by_role("progressbar").first
        assert float(bar.get_attribute("aria-valuenow")) == pytest.approx(40.0)


def test_map_view_frustum_click_opens_that_capture(ui, labelled_store):
    import yaml
    from PIL import Image

    from app.ui.mapview import map_dir

    store = labelled_store
    env = store.environments()[0]
    grid = np.full((200, 300), 254, np.uint8)  # 15 m x 10 m at 5 cm, walls round the edge
    grid[:4], grid[-4:], grid[:, :4], grid[:, -4:] = 0, 0, 0, 0
    folder = map_dir(store, env.id)
    folder.mkdir(parents=True)
    Image.fromarray(grid).save(folder / "map.png")
    (folder / "map.yaml").write_text(yaml.safe_dump(
        {"image": "map.png", "resolution": 0.05, "origin": [0.0, 0.0, 0.0]}))
    target = in_order(store)[5]
    x, y, _yaw = target.pose
    col, row = x / 0.05, 200 - y / 0.05  # where the robot stood, in map pixels
    with browser_page(ui.url) as tech:
        tech.sign_in("fay")
        tech.wait_text(r"Capture 1 / 8")
        tech.button("Show the map")
        tech.wait_text("Back to labelling")
        time.sleep(2.0)
        tech.shot("16-map-view")
        tech.click_pixel(col, row, 300, 200)
        tech.wait_text(rf"Capture 6 / 8 · id {target.id}\b")
        tech.wait_text("Show the map")
        time.sleep(1.0)
        tech.shot("17-opened-from-map")


def test_dashboard_table_and_deployed_model_download(ui, labelled_store):
    from storage.results import Results

    store = labelled_store
    env = store.environments()[0]
    results = Results(store)
    ckpt = store.data_dir / "models" / "qd25.pt"
    ckpt.parent.mkdir(exist_ok=True)
    ckpt.write_bytes(b"a qualified checkpoint")
    scores = {"mode": "paper", "tp": 7, "fp": 2, "bfd": 1, "gt": 10, "tp_pct": 70.0,
              "fp_pct": 20.0, "bfd_pct": 10.0, "iou": 0.5, "rho_c": 0.75}
    gd = results.add_model("general", ckpt)
    qd = results.add_model("qualified", ckpt, environment_id=env.id, fraction=25, parent_id=gd.id)
    for model, closed, opened in ((gd, 0.5, 0.6), (qd, 0.7, 0.65)):  # both modes, as the worker stores them
        for mode in ("paper", "standard"):
            results.add_evaluation(model.id, env.id, "quarter4", {**scores, "mode": mode,
                                                                  "ap": {"closed": closed, "open": opened}})
    with browser_page(ui.url) as tech:
        tech.sign_in("gus")
        tech.wait_text(r"Capture 1 / 8")
        tech.page.get_by_role("tab", name="Dashboard").click()
        tech.wait_text(r"QD25\s+70\.0\s+\+20\.0\s+65\.0\s+\+5\.0")
        button = tech.page.get_by_role("button", name="Download the deployed model")
        deadline = time.time() + 10
        while button.is_disabled() and time.time() < deadline:
            time.sleep(0.2)
        tech.shot("18-dashboard-table")
        with tech.page.expect_download() as download:
            button.click()
        path = download.value.path()
        assert download.value.suggested_filename == "qd25.pt"
        assert open(path, "rb").read() == b"a qualified checkpoint"


def test_dashboard_shows_rows_by_lighting_and_the_technicians(ui, labelled_store):
    from models.evaluation import score
    from storage.results import Results

    store = labelled_store
    env = store.environments()[0]
    results = Results(store)
    ckpt = store.data_dir / "models" / "gd.pt"
    ckpt.parent.mkdir(exist_ok=True)
    ckpt.write_bytes(b"a general checkpoint")
    gd = results.add_model("general", ckpt)
    truth = {0: [(10, 10, 40, 90, 0)], 1: [(10, 10, 40, 90, 0), (60, 10, 90, 90, 1)]}
    predictions = {0: [(10, 10, 40, 90, 0, 0.9)], 1: [(10, 10, 40, 90, 0, 0.9), (100, 10, 130, 90, 1, 0.9)]}
    split = score(predictions, truth, tags=["day", "night"])
    for mode in ("paper", "standard"):  # both, as the worker stores an evaluation
        results.add_evaluation(gd.id, env.id, "quarter4", split[mode])
    first = store.captures(env.id)[0]
    store.save_boxes(first.id, [Box(10, 10, 50, 90, DoorStatus.CLOSED)], author="ana", base_version=0)
    store.record_label_time(first.id, 1800.0, "ana")
    store.save_boxes(first.id, [Box(12, 10, 50, 90, DoorStatus.CLOSED)], author="ben", base_version=1)
    with browser_page(ui.url) as tech:
        tech.sign_in("hal")
        tech.wait_text(r"Capture 1 / 8")
        tech.page.get_by_role("tab", name="Dashboard").click()
        tech.wait_text(r"By lighting \(paper mode, on the test quarter\)")
        tech.wait_text(r"day\s+1\s+100\.0\s+–\s+100\.0\s+0\.0\s+0\.0")
        tech.wait_text(r"night\s+1\s+100\.0\s+0\.0\s+50\.0\s+0\.0\s+50\.0")
        tech.wait_text(r"ana\s+1\s+0\.50\s+2\.0\s+1 \(100 %\)")
        tech.wait_text(r"ben\s+1\s+0\.00\s+–\s+0 \(0 %\)")
        tech.shot("19-dashboard-lighting-technicians")


def off_by(box: Box, door) -> float:
    """How far the box's farthest side is from the door's (x1, y1, x2, y2), in pixels."""
    return max(abs(got - want) for got, want in zip((box.x1, box.y1, box.x2, box.y2), door))


def test_tighten_with_t_and_the_tighten_new_boxes_setting(ui, labelled_store):
    store = labelled_store
    env = store.environments()[0]
    cap = first_capture(store)
    door = door_panels([c.id for c in store.captures(env.id)].index(cap.id))[0]
    rough = ((door[0] + 5, door[1] - 5), (door[2] - 6, door[3] + 5))  # each side 5 or 6 px off
    with browser_page(ui.url) as tech:
        tech.sign_in("dee")
        tech.wait_text(rf"id {cap.id}\b")
        tech.drag_pixels(*rough, W, H)
        tech.wait_text(r"Boxes: 1 .*selected #1")
        (drawn,) = store.boxes(cap.id)
        assert off_by(drawn, door) > 4
        tech.press("t")
        (tight,) = stored_after(store, cap.id, [drawn])
        assert off_by(tight, door) <= PX_TOL, tight
        tech.shot("20-tightened-with-t")
        tech.press("x")
        tech.wait_text(r"Boxes: 0 ")
        tech.page.get_by_role("checkbox", name="Tighten new boxes").check()
        tech.drag_pixels(*rough, W, H)
        tech.wait_text(r"Boxes: 1 ")
        (tight,) = store.boxes(cap.id)
        assert off_by(tight, door) <= PX_TOL, tight
        tech.press("Control+z")  # gives back the box as drawn
        (undone,) = stored_after(store, cap.id, [tight])
        assert off_by(undone, door) > 4
        tech.shot("21-tighten-new-boxes")
