"""Store.technician_work: captures labelled, active time and boxes changed by someone else, per
technician, from the real label, history and label-time tables."""
from __future__ import annotations

import pytest

from storage import Box
from storage.records import TechnicianWork


def save(store, capture_id, boxes, author):
    return store.save_boxes(capture_id, boxes, author=author, base_version=store.capture(capture_id).version)


DOOR = Box(10, 10, 60, 120, 0)
MOVED = Box(12, 10, 60, 120, 0)
OTHER = Box(100, 20, 150, 130, 1)


def test_two_technicians_labels_time_and_changes(store, env, jpeg):
    caps = [store.add_capture(env.id, jpeg(seed=i)) for i in range(6)]
    # ana labels five captures, ben one of his own.
    for capture in caps[:5]:
        save(store, capture.id, [DOOR], "ana")
    save(store, caps[5].id, [OTHER], "ben")
    # ben moves ana's box on capture 0 and adds a door on capture 1: two changes by someone else.
    save(store, caps[0].id, [MOVED], "ben")
    save(store, caps[1].id, [DOOR, OTHER], "ben")
    # ben re-saves capture 2 as it is: nothing changed. ana corrects herself on capture 3.
    save(store, caps[2].id, [DOOR], "ben")
    save(store, caps[3].id, [MOVED], "ana")
    # ana changes ben's capture 5 back to nothing there; then ben skips capture 4 (ana's boxes go).
    save(store, caps[5].id, [], "ana")
    store.skip(caps[4].id, author="ben", base_version=store.capture(caps[4].id).version)
    for capture in caps[:5]:
        store.record_label_time(capture.id, 360.0, "ana")  # 5 x 6 min = 0.5 h
    store.record_label_time(caps[5].id, 900.0, "ben")
    store.record_label_time(caps[0].id, 900.0, "ben")   # 0.5 h in all

    ana, ben = store.technician_work(env.id)
    assert ana == TechnicianWork("ana", captures_labelled=6, active_seconds=1800.0, changed_by_others=3)
    # ana: captures 0, 1 (ben's edits) and 4 (ben's skip); capture 2 (same boxes) and 3 (her own
    # correction) are not; she labelled 0-4 and capture 5 (an empty set is a label).
    assert (ana.active_hours, ana.captures_per_hour, ana.changed_share) == (0.5, 12.0, 0.5)
    # ben labelled 5, 0, 1, 2 (a re-save is a save); only capture 5 was changed by someone else.
    assert ben == TechnicianWork("ben", captures_labelled=4, active_seconds=1800.0, changed_by_others=1)
    assert ben.captures_per_hour == pytest.approx(8.0) and ben.changed_share == pytest.approx(0.25)


def test_a_change_after_identical_resaves_counts_for_the_first_author(store, env, jpeg):
    capture = store.add_capture(env.id, jpeg(seed=1))
    save(store, capture.id, [DOOR], "ana")
    save(store, capture.id, [DOOR], "ana")   # the same boxes again
    save(store, capture.id, [DOOR], "ben")   # and again, by ben: still ana's boxes
    save(store, capture.id, [MOVED], "cy")
    works = {w.author: w for w in store.technician_work(env.id)}
    assert {a: (w.captures_labelled, w.changed_by_others) for a, w in works.items()} == {
        "ana": (1, 1), "ben": (1, 1), "cy": (1, 0)}
    assert works["cy"].captures_per_hour is None  # no time recorded


def test_time_only_authorless_saves_and_other_environments(store, env, jpeg):
    other = store.create_environment("other-floor", seed=2)
    here, there = store.add_capture(env.id, jpeg(seed=1)), store.add_capture(other.id, jpeg(seed=2))
    store.record_label_time(here.id, 720.0, "dee")       # looked, saved nothing
    store.skip(here.id, author="dee")                     # a skip is no label
    save(store, there.id, [DOOR], "ana")
    save(store, there.id, [MOVED], None)                  # an authorless save is nobody's...
    assert store.technician_work(env.id) == [TechnicianWork("dee", 0, 720.0, 0)]
    assert store.technician_work(env.id)[0].changed_share is None
    # ...but it still changed ana's boxes.
    assert store.technician_work(other.id) == [TechnicianWork("ana", 1, 0.0, 1)]
    assert store.technician_work(store.create_environment("empty", seed=3).id) == []
