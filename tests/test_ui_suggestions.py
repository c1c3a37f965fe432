"""Where suggestions come from (app/ui/suggestions.py): stored pre-labels first, else a real
detector run on the capture, off the UI thread."""
import threading

import cv2
import numpy as np
import pytest
import torch

from app.ui.suggestions import Suggester
from labeling import Box, DoorStatus
from storage import Store, Suggestion


@pytest.fixture
def store(tmp_path):
    s = Store.open(tmp_path / "data")
    env = s.create_environment("f", seed=1)
    img = np.full((120, 160, 3), 90, np.uint8)
    cv2.rectangle(img, (30, 10), (80, 110), (20, 30, 40), -1)
    s.add_capture(env.id, cv2.imencode(".png", img)[1].tobytes())
    return s


@pytest.fixture
def checkpoint(tmp_path):
    from models import Detector

    torch.set_num_threads(1)
    return Detector.build("small", seed=0).save(tmp_path / "small.pt")


def test_detector_runs_on_the_fly_when_nothing_is_stored(store, checkpoint):
    cap = store.captures(store.environments()[0].id)[0]
    suggester = Suggester(store, checkpoint, min_score=0.0)
    model, suggestions = suggester.compute(cap)
    assert model == checkpoint.name and suggestions  # an untrained DETR still proposes boxes
    for s in suggestions:
        assert 0 <= s.box.x1 < s.box.x2 <= cap.width and 0 <= s.box.y1 < s.box.y2 <= cap.height
        assert 0.0 <= s.score <= 1.0 and s.box.source == "prelabel"
    assert [s.score for s in suggestions] == sorted((s.score for s in suggestions), reverse=True)
    assert suggester.compute(cap)[1] is suggestions  # cached: one run per capture
    done = threading.Event()
    got = []
    suggester.submit(cap, lambda cid, m, sug: (got.append((cid, m, len(sug))), done.set()))
    assert done.wait(30) and got == [(cap.id, checkpoint.name, len(suggestions))]
    suggester.close()


def test_stored_prelabels_win_and_disabled_shows_none(store, checkpoint):
    cap = store.captures(store.environments()[0].id)[0]
    stored = [Suggestion(Box(30, 10, 80, 110, DoorStatus.CLOSED, "prelabel"), 0.9, "qd50")]
    store.save_suggestions(cap.id, stored, model="qd50")
    assert Suggester(store, checkpoint).compute(cap) == ("qd50", stored)
    assert Suggester(store, checkpoint, enabled=False).compute(cap) == (None, [])


def test_not_on_the_fly_shows_stored_prelabels_and_runs_no_model(store, checkpoint):
    cap = store.captures(store.environments()[0].id)[0]
    stored_only = Suggester(store, checkpoint, min_score=0.0, on_the_fly=False)
    assert stored_only.compute(cap) == (None, [])  # nothing stored: no detector run here
    assert stored_only._detector is None
    stored = [Suggestion(Box(30, 10, 80, 110, DoorStatus.OPEN, "prelabel"), 0.8, "qd25")]
    store.save_suggestions(cap.id, stored, model="qd25")
    assert stored_only.compute(cap) == ("qd25", stored)  # read again: a job stored them since
    newer = [Suggestion(Box(32, 12, 82, 112, DoorStatus.CLOSED, "prelabel"), 0.9, "assist@1")]
    store.save_suggestions(cap.id, newer, model="assist@1")  # a newer model's pre-labels replace them
    assert stored_only.compute(cap) == ("assist@1", newer)


def test_an_assist_models_suggestions_show_from_a_lower_score(store, checkpoint):
    """A quick assist model's doors score lower than a qualified detector's: the tab shows its
    stored pre-labels from ASSIST_MIN_SCORE, every other model's from MIN_SCORE."""
    from app.ui.suggestions import ASSIST_MIN_SCORE, MIN_SCORE

    cap = store.captures(store.environments()[0].id)[0]
    between = (ASSIST_MIN_SCORE + MIN_SCORE) / 2
    faint = [Suggestion(Box(30, 10, 80, 110, DoorStatus.CLOSED, "prelabel"), between, "assist@0123456789ab"),
             Suggestion(Box(90, 10, 120, 60, DoorStatus.OPEN, "prelabel"), ASSIST_MIN_SCORE / 2, "assist@0123456789ab")]
    store.save_suggestions(cap.id, faint, model="assist@0123456789ab")
    assert Suggester(store, checkpoint).compute(cap) == ("assist@0123456789ab", faint[:1])
    as_qualified = [Suggestion(s.box, s.score, "QD25@0123456789ab") for s in faint]
    store.save_suggestions(cap.id, as_qualified, model="QD25@0123456789ab")
    assert Suggester(store, checkpoint, on_the_fly=False).compute(cap) == (None, [])  # the same scores, from QD25
    assert Suggester(store, checkpoint, min_score=0.0).compute(cap) == ("QD25@0123456789ab", as_qualified)


def test_one_rule_turns_detections_into_suggestions():
    """The worker's stored pre-labels and the UI's on-the-fly ones: score >= min_score, clipped
    to the image, at least 2 px each way, best first."""
    from app.ui.suggestions import suggestions_from
    from models import Detection

    found = suggestions_from([
        Detection(10, 10, 40, 60, 1, 0.6),
        Detection(-5, 20, 30, 130, 0, 0.9),   # clipped to the 160x120 image
        Detection(50, 50, 51, 90, 0, 0.95),   # 1 px wide: a slip, not a door
        Detection(60, 10, 90, 60, 0, 0.2),    # below min_score
    ], 160, 120, "qd50@abc", min_score=0.5)
    assert [(s.box.x1, s.box.y1, s.box.x2, s.box.y2, s.box.status, s.score) for s in found] == [
        (0.0, 20.0, 30.0, 120.0, DoorStatus.CLOSED, 0.9), (10.0, 10.0, 40.0, 60.0, DoorStatus.OPEN, 0.6)]
    assert all(s.box.source == "prelabel" and s.model == "qd50@abc" for s in found)


def test_the_technicians_actions_on_a_captures_suggestions():
    from app.ui.geometry import ImagePlane
    from app.ui.suggestion_costs import suggestion_actions
    from labeling import Box, DoorStatus

    plane = ImagePlane.for_image(320, 240)
    door, other = Box(40, 40, 120, 220, DoorStatus.CLOSED), Box(200, 30, 280, 220, DoorStatus.OPEN)
    assert suggestion_actions([], [door], plane) == (4, dict(kept=0, status=0, loose=0, missed=1, not_a_door=0))
    assert suggestion_actions([door, other], [door, other], plane)[0] == 1  # Shift+Enter: nothing to delete
    flipped = Box(200, 30, 280, 220, DoorStatus.CLOSED)
    wall = Box(150, 10, 170, 30, DoorStatus.CLOSED)
    actions, sorts = suggestion_actions([door, flipped, wall], [door, other], plane)
    assert sorts == dict(kept=1, status=1, loose=0, missed=0, not_a_door=1)
    assert actions == 1 + 1 + 1  # a key for the status, one click to keep the good box, the save
    loose = Box(40, 40, 120, 150, DoorStatus.CLOSED)  # the bottom third short: IoU 0.61
    actions, sorts = suggestion_actions([loose], [door], plane)
    assert sorts["loose"] == 1 and actions == 1 + 1  # one corner dragged onto the door's, the save
