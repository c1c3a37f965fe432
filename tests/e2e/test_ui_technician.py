"""A scripted technician labels demo captures in the browser: from scratch, then with suggestions.

The technician's "eyes" are the simulator's ground truth for each capture (the demo building,
simulated by `app.demo.ensure_demo` with its output kept). Both runs label the same first N
captures of the protocol order, each in its own copy of the unlabelled demo store, so the two
counts compare like with like. Every click and key is counted; the figures go to
test-artifacts/technician.json and are printed. From scratch, every saved box must sit at the
clicked pixels (±2 px) with the right status.
"""
import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from tests.technician import KEEP_IOU, all_at_once_is_cheaper, iou, sort_suggestions, truth_by_image
from labeling import Box, DoorStatus
from bench.browser import ARTIFACTS, browser_page

pytestmark = [pytest.mark.e2e, pytest.mark.slow]
N = int(os.environ.get("DOORQUAL_TECHNICIAN_CAPTURES", 20))


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    from app.demo import ensure_demo
    from storage import Store

    os.environ.setdefault("MUJOCO_GL", "osmesa")
    root = tmp_path_factory.mktemp("technician")
    store = Store.open(root / "scratch")
    env = ensure_demo(store, spacing=2.0, heights=(0.7,), sim_dir=root / "sim")
    (building,) = (root / "sim").glob("building_*")
    truth = truth_by_capture(store, env, building)
    store.close()  # copied while nothing writes: the same captures, ids and quarters
    shutil.copytree(root / "scratch", root / "suggested")
    stores = {name: Store.open(root / name) for name in ("scratch", "suggested")}
    yield stores, env, truth
    for each in stores.values():
        each.close()


def truth_by_capture(store, env, sim_dir: Path) -> dict[int, list[Box]]:
    """Ground-truth boxes of each capture, by the image's sha256."""
    import hashlib

    coco = json.loads((sim_dir / "annotations.json").read_text())
    images = {i["id"]: i for i in coco["images"]}
    boxes: dict[str, list[Box]] = {}
    sha = {}
    for i in coco["images"]:
        data = (sim_dir / "images" / Path(i["file_name"]).name).read_bytes()
        sha[i["id"]] = hashlib.sha256(data).hexdigest()
        boxes[sha[i["id"]]] = []
    for image_id, doors in truth_by_image(coco).items():
        boxes[sha[image_id]].extend(doors)
    assert len(images) == len(sha)
    return {c.id: boxes[c.sha256] for c in store.captures(env.id)}


def inset(box: Box, w: int, h: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """Corner targets half a pixel inside the image (a click off the picture hits nothing)."""
    def clamp(u, v):
        return min(max(u, 0.5), w - 0.5), min(max(v, 0.5), h - 0.5)
    return clamp(box.x1, box.y1), clamp(box.x2, box.y2)


def draw(tech, box: Box, w: int, h: int, n_after: int) -> tuple:
    """Two Shift+clicks (corners; adjacent doors share edges) and the status key."""
    a, b = inset(box, w, h)
    pa = tech.pixel_of_screen(*tech.click_pixel(*a, w, h, shift=True), w, h)
    tech.wait_text("click the opposite corner")
    pb = tech.pixel_of_screen(*tech.click_pixel(*b, w, h, shift=True), w, h)
    tech.wait_text(rf"Boxes: {n_after} .*selected #{n_after}")
    set_status(tech, box.status, n_after)
    return pa, pb


def select(tech, boxes: list[Box], index: int, w: int, h: int) -> None:
    """Click an outline point of boxes[index] that no other box's outline is near."""
    from app.ui import geometry

    b = boxes[index]
    for u, v in [(b.x1, (b.y1 + b.y2) / 2), ((b.x1 + b.x2) / 2, b.y2), (b.x2, (b.y1 + b.y2) / 2),
                 ((b.x1 + b.x2) / 2, b.y1)]:
        u, v = min(max(u, 0.5), w - 0.5), min(max(v, 0.5), h - 0.5)
        if geometry.box_at(boxes, u, v, tolerance=4.0) == index:
            tech.click_pixel(u, v, w, h)
            tech.wait_text(rf"selected #{index + 1}\b")
            return
    raise AssertionError(f"no free outline point to select box {index} of {boxes}")


def next_capture(tech, position: int, total: int, had_boxes: bool) -> None:
    tech.press("n" if had_boxes else "0")  # "0": no doors here (saved, and on to the next)
    tech.wait_text(rf"Capture {position + 1} / {total}")


REPORT: dict = {"captures_each": N}
BURIED: list[Box] = []  # good suggestions no click could take alone, so drawn again
SORTED: list[dict] = []  # per capture: how its suggestions sorted, and the actions it took


def test_scripted_technician_from_scratch(demo):
    from app.ui import start_ui
    from app.label_order import protocol_order

    stores, env, truth = demo
    store = stores["scratch"]
    order = protocol_order(store.captures(env.id))
    assert len(order) >= N
    ui = start_ui(store.data_dir, suggestions=False)
    try:
        with browser_page(ui.url) as tech:
            tech.sign_in("script")
            tech.wait_text(rf"Capture 1 / {len(order)}")
            tech.close_toasts()
            clicked = {}
            for k, cap in enumerate(order[:N]):
                tech.wait_text(rf"Capture {k + 1} / {len(order)} · id {cap.id}\b")
                clicked[cap.id] = [draw(tech, box, cap.width, cap.height, i + 1)
                                   for i, box in enumerate(truth[cap.id])]
                next_capture(tech, k + 1, len(order), bool(truth[cap.id]))
            tech.shot("30-technician-from-scratch")
            REPORT["from_scratch"] = {"clicks": tech.clicks, "keys": tech.keys,
                                      "actions_per_capture": (tech.clicks + tech.keys) / N}
    finally:
        ui.stop()
    _write(REPORT)
    for cap in order[:N]:
        saved = store.boxes(cap.id)
        assert store.capture(cap.id).state == "labelled"
        assert len(saved) == len(truth[cap.id])
        for box, want, ((u1, v1), (u2, v2)) in zip(saved, truth[cap.id], clicked[cap.id]):
            got = (box.x1, box.y1, box.x2, box.y2)
            at = (min(u1, u2), min(v1, v2), max(u1, u2), max(v1, v2))
            assert all(abs(g - c) <= 2.0 for g, c in zip(got, at)), (cap.id, got, at)
            assert box.status == want.status
    # label time was measured for every capture, by the technician's name
    timed = dict(store.db.execute("SELECT capture_id, SUM(seconds) FROM label_time"
                                  " WHERE author = 'script' GROUP BY capture_id").fetchall())
    assert all(timed.get(cap.id, 0) > 0 for cap in order[:N])


def test_scripted_technician_with_suggestions(demo):
    from app.ui import start_ui
    from app.label_order import protocol_order
    from app.ui.suggestions import shipped_model_path
    from models.weights import GENERAL_DETECTOR

    stores, env, truth = demo
    store = stores["suggested"]
    model = shipped_model_path()
    if model is None:
        pytest.skip(f"no shipped general detector (models/weights/{GENERAL_DETECTOR}) to suggest boxes")
    order = protocol_order(store.captures(env.id))
    ui = start_ui(store.data_dir, model_path=model)
    try:
        with browser_page(ui.url) as tech:
            tech.sign_in("script")
            tech.wait_text(rf"Capture 1 / {len(order)}")
            tech.close_toasts()
            for k, cap in enumerate(order[:N]):
                tech.wait_text(rf"Capture {k + 1} / {len(order)} · id {cap.id}\b")
                tech.wait_text(rf"Suggestions: \d+ from model {model.name}", timeout_s=60)
                session = next(iter(ui.views.values())).session
                proposals = [s.box for s in session.suggestions]
                tolerance = next(iter(ui.views.values())).canvas.tolerance()
                before = tech.clicks + tech.keys
                correct(tech, proposals, truth[cap.id], cap.width, cap.height, tolerance)
                tech.wait_text(rf"Capture {k + 2} / {len(order)}")
                SORTED[-1].update(capture=cap.id, actions=tech.clicks + tech.keys - before)
            tech.shot("31-technician-with-suggestions")
            REPORT["with_suggestions"] = {"clicks": tech.clicks, "keys": tech.keys,
                                          "actions_per_capture": (tech.clicks + tech.keys) / N,
                                          "model": model.name, "good_but_buried": len(BURIED),
                                          "captures": SORTED}
    finally:
        ui.stop()
    if "from_scratch" in REPORT:
        REPORT["ratio"] = (REPORT["with_suggestions"]["actions_per_capture"]
                           / REPORT["from_scratch"]["actions_per_capture"])
    _write(REPORT)
    if "ratio" in REPORT:  # the target: suggestions at least halve the actions
        assert REPORT["ratio"] <= 0.5, REPORT
    for cap in order[:N]:
        saved = store.boxes(cap.id)
        assert len(saved) == len(truth[cap.id]), (cap.id, saved, truth[cap.id])
        for want in truth[cap.id]:
            assert any(iou(want, got) >= KEEP_IOU and got.status == want.status for got in saved), \
                (cap.id, want, saved, [c for c in SORTED if c.get("capture") == cap.id])


def correct(tech, proposals: list[Box], truth: list[Box], w: int, h: int, tolerance: float) -> list[Box]:
    """What a technician does with one capture's suggestions, up to going on to the next
    capture; returns the boxes saved on it.

    The suggestions are sorted (`sort_suggestions`). A wrong status is one Alt+click (accepted
    with the other status); a loose box is fitted by dragging its corners (the first drag also
    accepts it); a missing door is drawn. The good suggestions are then taken the cheaper way:
    all at once by Shift+Enter (which also goes on), after a click + X on each suggestion that
    is no door; or one click each, then N (a suggestion nobody accepted is never saved)."""
    from app.ui import geometry

    good, wrong, loose, junk, missing = sort_suggestions(proposals, truth, geometry.ImagePlane.for_image(w, h))
    pending, boxes = list(range(len(proposals))), []
    SORTED.append(dict(doors=len(truth), good=len(good), wrong=len(wrong), loose=len(loose),
                       corners=sum(len(c) for _, c in loose.values()), junk=len(junk), missing=len(missing)))
    buried = sum(free_point(proposals, pending, i, boxes, tolerance) is None for i in good)
    one_by_one = len(good) + 2 * buried  # a click each; a buried one is drawn (3 actions)
    all_at_once = all_at_once_is_cheaper(len(junk), one_by_one) and all(
        free_point(proposals, pending, i, boxes, tolerance) for i in junk)
    if all_at_once:
        for i in junk:  # accepted by a click (and selected), then deleted
            take(tech, proposals, pending, i, boxes, w, h, tolerance)
            tech.press("x")
            boxes.pop()
            tech.wait_text(rf"Boxes: {len(boxes)} ")
    for i, want in wrong.items():
        if not take(tech, proposals, pending, i, boxes, w, h, tolerance, flip=True):
            missing.append(want)
    for i, (want, corners) in loose.items():
        if not fit(tech, proposals, pending, i, want, corners, boxes, w, h, tolerance):
            missing.append(want)
    if not all_at_once:
        for i in good:
            if not take(tech, proposals, pending, i, boxes, w, h, tolerance):
                BURIED.append(good[i])  # no click takes it alone: drawn like a missing door
                missing.append(good[i])
    for want in missing:
        draw(tech, want, w, h, len(boxes) + 1)
        boxes.append(want)
    if all_at_once:  # done: the good ones are accepted, and on to the next capture
        boxes += [proposals[i] for i in pending]
        tech.press("Shift+Enter")
    else:
        tech.press("n" if boxes else "0")
    return boxes


def take(tech, proposals, pending, i, boxes, w, h, tolerance, *, flip: bool = False) -> bool:
    """Accept suggestion i with a click inside it (Alt+click: with the other status)."""
    point = free_point(proposals, pending, i, boxes, tolerance)
    if point is None:
        return False
    tech.click_pixel(*point, w, h, alt=flip)
    pending.remove(i)
    box = proposals[i]
    if flip:
        box = replace(box, status=DoorStatus.OPEN if box.status == DoorStatus.CLOSED else DoorStatus.CLOSED)
    boxes.append(box)
    tech.wait_text(rf"Boxes: {len(boxes)} .*selected #{len(boxes)} {box.status.name.lower()}")
    return True


def fit(tech, proposals, pending, i, want: Box, corners: tuple[str, ...], boxes, w, h, tolerance) -> bool:
    """Drag suggestion i's corners onto the door's (the first drag accepts it), then fix its status."""
    from app.ui import geometry

    plane = geometry.ImagePlane.for_image(w, h)

    def clamp(u: float, v: float) -> tuple[float, float]:
        return min(max(u, 0.5), w - 0.5), min(max(v, 0.5), h - 0.5)

    box, first = proposals[i], corners[0]
    grab = clamp(*dict(zip(geometry.CORNERS, geometry.corners(box)))[first])
    margin = 2 * tolerance + 1  # clear of the other boxes, with room for the mouse's rounding
    grabbed = geometry.nearest_handle([proposals[j] for j in pending], *grab, tolerance)
    if grabbed == (pending.index(i), first) and not any(geometry.handle_at(b, *grab, margin) for b in boxes) \
            and geometry.box_at(boxes, *grab, margin) is None:
        pending.remove(i)
        n = len(boxes) + 1
    elif take(tech, proposals, pending, i, boxes, w, h, tolerance):  # accepted by a click first:
        boxes.pop()  # then selected, and a selected box's corners are grabbed before any other
        n = len(boxes) + 1
    else:
        return False
    for name in corners:
        at = dict(zip(geometry.CORNERS, geometry.corners(box)))[name]
        to = dict(zip(geometry.CORNERS, geometry.corners(want)))[name]
        tech.drag_pixels(clamp(*at), clamp(*to), w, h)
        box = geometry.resize_box(box, name, *to, plane)
        tech.wait_text(rf"Boxes: {n} .*selected #{n}")
    boxes.append(box)
    if want.status != box.status:
        set_status(tech, want.status, len(boxes))
        boxes[-1] = replace(box, status=want.status)
    return True


def set_status(tech, status: DoorStatus, index: int | None = None) -> None:
    """The status key for the selected box, and wait until the UI shows it."""
    name = "open" if status == DoorStatus.OPEN else "closed"
    tech.press("2" if status == DoorStatus.OPEN else "1")
    number = r"\d+" if index is None else str(index)
    tech.wait_text(rf"selected #{number} {name}")


def free_point(proposals: list[Box], pending: list[int], index: int, boxes: list[Box],
               tolerance: float) -> tuple[float, float] | None:
    """A pixel inside proposals[index] where a click accepts exactly that suggestion: the UI
    gives a click to a box outline first, then to the first pending suggestion around it."""
    from app.ui import geometry

    b = proposals[index]
    margin = 2 * tolerance + 1  # clear of box outlines, with room for the click's rounding
    for fu in (0.5, 0.3, 0.7, 0.15, 0.85):
        for fv in (0.5, 0.3, 0.7, 0.15, 0.85):
            u, v = b.x1 + fu * (b.x2 - b.x1), b.y1 + fv * (b.y2 - b.y1)
            first = geometry.box_containing([proposals[j] for j in pending], u, v)
            if first is not None and pending[first] == index and geometry.box_at(boxes, u, v, tolerance=margin) is None \
                    and geometry.box_at([b], u, v, tolerance=margin) is None:
                return u, v
    return None


def _write(report: dict) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "technician.json").write_text(json.dumps(report, indent=2))
    print("scripted technician:", json.dumps(report))
