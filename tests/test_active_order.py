"""The active labelling order: the ranking (uncertain captures and far-away poses first), the
environment setting that switches the UI's order, the rows by labelled share with their order's
name, and the protocol's order and rows unchanged beside it."""
from __future__ import annotations

import json
import math
import re
import sqlite3
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.active_order import (COVERAGE_FIRST_SHARE, UNCERTAINTY_WEIGHT, YAW_METRES, Candidate, active_order,
                              pose_distances, query_uncertainty, rank, uncertainty_weight)
from app.cli import main
from app.report import build_report, format_report
from app.worker.settings import WorkerSettings
from app.worker.training_sets import share_captures, share_progress, training_fingerprint
from app.worker.triggers import Triggers
from app.ui import dashboard
from app.label_order import protocol_order
from app.ui.session import LabelSession
from app.ui.view import share_panel
from models.rows import share_size
from models.table import format_table, table
from storage import Box, Store, StoreError, Suggestion
from storage.queue import JobQueue
from storage.results import Results
from tests.worker_support import add_scenes
from vocabulary import TEST_SPLIT

W, H = 320, 240


# --- the ranking, from hand-made detections and poses ---------------------------------------------

def test_query_uncertainty_is_the_entropy_of_the_scores():
    assert query_uncertainty([0.5]) == pytest.approx(1.0)
    assert query_uncertainty([0.0, 1.0]) == 0.0
    assert query_uncertainty([0.5, 0.5, 0.9]) == pytest.approx(2 + 0.469, abs=1e-3)
    assert query_uncertainty([]) == 0.0


def test_uncertain_captures_come_first():
    sure, unsure, blank = ([0.97, 0.02], [0.55, 0.4, 0.3], [])
    candidates = [Candidate(1, None, query_uncertainty(sure)), Candidate(2, None, query_uncertainty(unsure)),
                  Candidate(3, None, query_uncertainty(blank))]
    assert rank(candidates) == [2, 1, 3]  # no poses: by uncertainty alone


def test_far_away_poses_come_first_and_the_ranking_spreads_over_the_map():
    labelled = [(0.0, 0.0, 0.0)]
    candidates = [Candidate(i, (x, 0.0, 0.0), 1.0) for i, x in enumerate([1.0, 10.0, 5.0, 9.5])]
    # 10 m first; then 5 m (5 m from both 0 and 10), not 9.5 m (0.5 m from the one just taken);
    # then 1 m (1 m from the nearest) before 9.5 m (0.5 m).
    assert rank(candidates, labelled) == [1, 2, 0, 3]


def test_an_uncertain_room_does_not_take_every_place():
    room = [Candidate(i, (0.0, 0.0, 0.0), 2.0) for i in range(3)]  # one uncertain spot, three captures
    elsewhere = Candidate(9, (20.0, 0.0, 0.0), 1.0)
    order = rank([*room, elsewhere])
    assert order[0] == 0 and order[1] == 9  # once the room has one, coverage sends us away


def test_turning_round_counts_as_distance():
    assert pose_distances([(0, 0, 0)], [(0, 0, math.pi)])[0, 0] == pytest.approx(YAW_METRES)
    assert pose_distances([(0, 0, 3.1)], [(0, 0, -3.1)])[0, 0] == pytest.approx(YAW_METRES * 0.0832 / math.pi, abs=1e-3)
    assert pose_distances([(0, 0, 0)], [(3, 4, 0)])[0, 0] == pytest.approx(5.0)


def test_a_capture_no_model_has_seen_gets_the_mean_uncertainty():
    candidates = [Candidate(1, None, 0.0), Candidate(2, None, None), Candidate(3, None, 2.0)]
    assert rank(candidates) == [3, 2, 1]


def test_greedy_places_then_the_rest_by_value():
    candidates = [Candidate(i, (float(i), 0.0, 0.0), 0.0) for i in range(6)]
    full = rank(candidates, [(0.0, 0.0, 0.0)])
    assert full[0] == 5 and len(set(full)) == 6
    assert rank(candidates, [(0.0, 0.0, 0.0)], greedy=1)[0] == 5
    assert sorted(rank(candidates, greedy=0)) == list(range(6))
    assert rank([]) == []


def test_facility_coverage_prefers_the_middle_of_many_views_to_a_lone_far_one():
    # a cluster of five views around x = 0 and one view alone at x = 30 m; nothing labelled
    cluster = [Candidate(i, (x, 0.0, 0.0), 0.0) for i, x in enumerate([-1.0, -0.5, 0.0, 0.5, 1.0])]
    lone = Candidate(9, (30.0, 0.0, 0.0), 0.0)
    assert rank([*cluster, lone], greedy=1, weight=0.0, coverage="nearest")[0] == 0   # every g is 1: a tie
    order = rank([*cluster, lone], weight=0.0, coverage="facility")
    assert order[0] == 2                   # the middle covers the most of the cluster
    assert order[1] == 9                   # then the lone view: the cluster is covered already
    with pytest.raises(ValueError, match="coverage"):
        rank([*cluster, lone], coverage="everywhere")


def test_facility_coverage_counts_what_is_labelled():
    candidates = [Candidate(i, (x, 0.0, 0.0), 0.0) for i, x in enumerate([0.5, 10.0, 10.5, 11.0])]
    # x = 0 is labelled: 0.5 m is covered already, the three views around 10.5 m are not
    assert rank(candidates, [(0.0, 0.0, 0.0)], weight=0.0, coverage="facility")[0] == 2


# --- shares of the building ----------------------------------------------------------------------

def test_share_sizes_are_of_the_training_quarters():
    assert [share_size(s, 12) for s in (15, 25, 50, 75)] == [2, 4, 8, 12]
    assert [share_size(s, 507) for s in (15, 25, 50, 75)] == [101, 169, 338, 507]
    assert share_size(15, 3) == 1 and share_size(15, 0) == 0
    with pytest.raises(Exception, match="percent"):
        share_size(0, 10)


def test_the_active_table_names_its_order_and_the_protocol_table_is_unchanged():
    evaluation = {"iou": 0.5, "rho_c": 0.75, "images": 3,
                  "paper": {"ap": {"closed": 0.5, "open": 0.4}}, "standard": {"ap": {"closed": 0.6, "open": 0.5}},
                  "robot": {"gt": 4, "tp": 3, "fp": 1, "bfd": 0, "tp_pct": 75.0, "fp_pct": 25.0, "bfd_pct": 0.0}}
    protocol_doc = table({"GD": evaluation, "QD25": evaluation})
    assert [r["name"] for r in protocol_doc["rows"]] == ["GD", "QD25"]
    assert "order" not in protocol_doc["rows"][1] and protocol_doc["rows"][1]["training_quarters"] == [1]
    with pytest.raises(Exception, match="unknown table rows"):
        table({"QD15": evaluation})
    active = table({"QD25": evaluation, "GD": evaluation, "QD15": evaluation}, order="active")
    assert [(r["name"], r.get("order")) for r in active["rows"]] == [("GD", None), ("QD15", "active"),
                                                                      ("QD25", "active")]
    assert active["rows"][1]["training_quarters"] is None
    assert re.search(r"QD15 \(active\) +Closed +50", format_table(active))


# --- the store ----------------------------------------------------------------------------------

def jpeg(i: int) -> bytes:
    img = np.full((H, W, 3), 30 + 11 * i % 200, np.uint8)
    cv2.rectangle(img, (20 + i, 30), (120 + i, 200), (200, 180, 90), -1)
    return cv2.imencode(".jpg", img)[1].tobytes()


@pytest.fixture
def posed(tmp_path):
    """16 captures along a corridor, capture i at x = i metres."""
    s = Store.open(tmp_path / "data")
    env = s.create_environment("corridor", seed=3)
    for i in range(16):
        s.add_capture(env.id, jpeg(i), robot="r1", pose=(float(i), 0.0, 0.0))
    yield s
    s.close()


def training(store, env_id):
    return [c for c in store.captures(env_id) if c.quarter != 4]


def test_first_done_order_survives_edits(posed):
    env = posed.environments()[0]
    a, b = training(posed, env.id)[:2]
    posed.save_boxes(b.id, [], author="ana", base_version=0)
    posed.skip(a.id, author="ana")
    first = posed.capture(b.id).first_done_at
    posed.save_boxes(b.id, [Box(1, 1, 50, 50, 0)], author="ben", base_version=1)
    assert posed.capture(b.id).first_done_at == first < posed.capture(a.id).first_done_at
    assert posed.capture(a.id).first_done_at is not None
    assert [c.id for c in active_order(posed, env.id)][4:6] == [b.id, a.id]


def test_active_order_puts_the_test_quarter_first_then_what_is_done_then_the_ranking(posed):
    env = posed.environments()[0]
    captures = posed.captures(env.id)
    test = [c.id for c in captures if c.quarter == 4]
    pool = training(posed, env.id)
    unsure = pool[3]
    for c in pool:
        posed.mark_prelabelled(c.id, "gd@1")
    posed.save_suggestions(unsure.id, [Suggestion(Box(10, 10, 60, 90, 0), 0.5),
                                       Suggestion(Box(100, 10, 160, 90, 1), 0.45)], model="gd@1")
    # Below 15 % of the 12 training captures labelled (2): coverage alone, the uncertain one
    # counts for nothing (with nothing labelled every place is as far: the first comes first).
    assert share_size(COVERAGE_FIRST_SHARE, len(pool)) == 2
    order = [c.id for c in active_order(posed, env.id)]
    assert order[:4] == test and order[4] == pool[0].id and sorted(order) == sorted(c.id for c in captures)
    # With 2 labelled, uncertainty counts: the uncertain one first, then far from it.
    done = [max(pool, key=lambda c: c.pose[0]), min(pool, key=lambda c: c.pose[0])]
    for c in done:
        posed.save_boxes(c.id, [Box(1, 1, 50, 50, 0)], author="ana", base_version=0)
    order = [c.id for c in active_order(posed, env.id)]
    assert order[:6] == test + [c.id for c in done] and order[6] == unsure.id
    rest = [c for c in pool if c not in done and c.id != unsure.id]
    farthest = max(rest, key=lambda c: min(abs(c.pose[0] - o.pose[0]) for o in [unsure, *done]))
    assert order[7] == farthest.id
    assert sorted(order) == sorted(c.id for c in captures)


def test_uncertainty_counts_from_the_first_share_on():
    assert uncertainty_weight(0, 248) == uncertainty_weight(49, 248) == 0.0
    assert uncertainty_weight(50, 248) == uncertainty_weight(200, 248) == UNCERTAINTY_WEIGHT
    assert share_size(COVERAGE_FIRST_SHARE, 248) == 50


def test_stored_suggestions_and_marks_per_environment(posed):
    env = posed.environments()[0]
    other = posed.create_environment("other", seed=1)
    elsewhere = posed.add_capture(other.id, jpeg(99))
    first = posed.captures(env.id)[0]
    posed.save_suggestions(first.id, [Suggestion(Box(1, 1, 20, 20, 0), 0.3), Suggestion(Box(5, 5, 30, 30, 1), 0.9)])
    posed.save_suggestions(elsewhere.id, [Suggestion(Box(1, 1, 20, 20, 0), 0.5)])
    posed.mark_prelabelled(first.id, "m")
    found = posed.environment_suggestions(env.id)
    assert list(found) == [first.id] and [s.score for s in found[first.id]] == [0.9, 0.3]
    assert posed.prelabelled_captures(env.id) == {first.id} and posed.prelabelled_captures(other.id) == set()
    posed.record_label_time(first.id, 36.0, "ana")
    assert posed.capture_label_hours([first.id, elsewhere.id]) == pytest.approx(0.01)
    assert posed.captures_fingerprint([first.id]) != posed.captures_fingerprint([first.id, elsewhere.id])


def test_the_label_order_setting_is_checked_and_kept(posed):
    env = posed.environments()[0]
    assert env.label_order == "protocol"
    assert posed.set_label_order(env.id, "active").label_order == "active"
    with pytest.raises(StoreError, match="label order must be one of protocol, active"):
        posed.set_label_order(env.id, "random")
    with Store.open(posed.data_dir) as again:
        assert again.environment("corridor").label_order == "active"


# --- the UI's order ----------------------------------------------------------------------------

def session(store):
    env = store.environments()[0]
    s = LabelSession(store, env.id, "ana")
    s.open(s.first_unlabelled())
    return s


def walk(s, steps):
    seen = [s.capture.id]
    for _ in range(steps):
        s.no_doors()
        seen.append(s.capture.id)
    return seen


def test_protocol_order_is_unchanged(posed):
    env = posed.environments()[0]
    expected = [c.id for c in protocol_order(posed.captures(env.id))]
    s = session(posed)
    assert s.label_order == "protocol" and s.order == expected
    assert walk(s, 15) == expected  # no_doors saves and goes on: quarter 4, 1, 2, 3, each by id
    quarters = [posed.capture(i).quarter for i in expected]
    assert quarters == sorted(quarters, key=lambda q: (4, 1, 2, 3).index(q))


def test_active_setting_switches_the_uis_order(posed):
    env = posed.environments()[0]
    pool = training(posed, env.id)
    for c in pool:
        posed.mark_prelabelled(c.id, "gd@1")
    unsure = pool[5]
    posed.save_suggestions(unsure.id, [Suggestion(Box(10, 10, 60, 90, 0), 0.5)], model="gd@1")
    posed.set_label_order(env.id, "active")
    s = session(posed)
    assert s.label_order == "active" and s.capture.quarter == 4
    seen = walk(s, 7)
    assert [posed.capture(i).quarter for i in seen[:4]] == [4, 4, 4, 4]  # the test quarter stays first
    # The first 15 % (2 of 12) by coverage alone: every place is as far at first, so the first;
    # then the far end of the corridor from it.
    assert seen[4] == pool[0].id
    assert seen[5] == max(pool, key=lambda c: abs(c.pose[0] - pool[0].pose[0])).id
    assert unsure.id not in seen[4:6] and seen[6] == unsure.id  # then what the model is least sure of
    s.previous()
    assert s.capture.id == seen[6]  # what came before stays where it was
    # Back to the protocol: the next move follows it again.
    posed.set_label_order(env.id, "protocol")
    s.next()
    assert s.label_order == "protocol" and s.order == [c.id for c in protocol_order(posed.captures(env.id))]


def test_the_label_tab_shows_share_progress_in_the_active_order(posed):
    env = posed.environments()[0]
    posed.set_label_order(env.id, "active")
    for c in training(posed, env.id)[:3]:
        posed.save_boxes(c.id, [], author="ana", base_version=0)
    panel = share_panel(posed, env.id)
    assert "| QD15 (active) | 2 / 2 ✓ |" in panel and "| QD25 (active) | 3 / 4 |" in panel
    assert "| QD75 (active) | 3 / 12 |" in panel and "quarter 4 (test) | 0 / 4" in panel
    assert share_progress(posed, env.id) == [(15, 2, 2), (25, 3, 4), (50, 3, 8), (75, 3, 12)]


# --- the triggers and the rows ----------------------------------------------------------------

@pytest.fixture
def active(store, env):
    """16 drawn captures (4 a quarter), the environment in the active order, a general detector."""
    from app.worker.settings import LOCAL_GENERAL
    from models import Detector

    truth = add_scenes(store, env.id, 16, seed=3)
    Detector.build("small").save(store.data_dir / LOCAL_GENERAL)
    store.set_label_order(env.id, "active")
    return truth


def label(store, captures, truth):
    for c in captures:
        store.save_boxes(c.id, truth[c.id], author="ana", base_version=store.capture(c.id).version)


def triggers(store):
    return Triggers(store, JobQueue(store), WorkerSettings(debounce_s=0.0, prelabel=False, assist=False))


def test_a_share_is_complete_when_its_first_captures_are_done(store, env, active):
    label(store, store.captures(env.id, quarter=4), active)
    pool = [c for c in store.captures(env.id) if c.quarter != 4]
    picked = [pool[7], pool[0]]  # labelled in this order, from two quarters
    label(store, picked, active)
    assert [c.id for c in share_captures(store, env.id, 15)] == [picked[0].id, picked[1].id]
    assert share_captures(store, env.id, 25) is None
    jobs = triggers(store).sync()
    assert sorted((j.kind, j.key) for j in jobs) == [("evaluate", f"evaluate:{env.id}:GD"),
                                                     ("qualify", f"qualify:{env.id}:active:15")]
    qualify = next(j for j in jobs if j.kind == "qualify")
    assert qualify.payload["order"] == "active" and qualify.payload["fraction"] == 15
    # Labelling more leaves QD15's captures alone; an edit of one changes its fingerprint.
    general = Results(store).model(qualify.payload["general_id"])
    before = training_fingerprint(store, env.id, general, 15, "active")
    label(store, [pool[3], pool[4]], active)
    assert training_fingerprint(store, env.id, general, 15, "active") == before
    assert [c.id for c in share_captures(store, env.id, 25)] == [picked[0].id, picked[1].id, pool[3].id, pool[4].id]
    label(store, [picked[1]], active)
    assert training_fingerprint(store, env.id, general, 15, "active") != before
    keys = sorted(j.key for j in triggers(store).sync())
    assert keys == [f"qualify:{env.id}:active:15", f"qualify:{env.id}:active:25"]
    # No protocol row in the active order, though quarter 1 may be complete by now.
    label(store, store.captures(env.id, quarter=1), active)
    assert not any(j.key == f"qualify:{env.id}:25" for j in triggers(store).sync())


def scores(mode, closed, opened):
    return {"mode": mode, "ap": {"closed": closed, "open": opened}, "tp": 3, "fp": 1, "bfd": 0, "gt": 4,
            "tp_pct": 75.0, "fp_pct": 25.0, "bfd_pct": 0.0, "duplicates": 0, "detections": 4, "iou": 0.5,
            "rho_c": 0.75, "images": 4, "negative_images": 0}


def test_report_and_dashboard_rows_name_their_order(store, env, tmp_path):
    from models import Detector
    from models.config import get_config

    results = Results(store)
    path = store.data_dir / "models" / "any.pt"
    Detector.build(get_config("small").with_(input_short=64, input_max=96)).save(path)
    gd = results.general_model(path)
    made = {("GD", "protocol"): gd}
    for order, fractions in (("active", (15, 25)), ("protocol", (25,))):
        for fraction in fractions:
            made[(f"QD{fraction}", order)] = results.add_model(
                "qualified", path, environment_id=env.id, fraction=fraction, parent_id=gd.id, name=f"QD{fraction}",
                label_hours=fraction / 100, label_order=order)
    aps = {("GD", "protocol"): 0.2, ("QD15", "active"): 0.5, ("QD25", "active"): 0.6, ("QD25", "protocol"): 0.4}
    for key, ap in aps.items():
        for mode in ("paper", "standard"):
            results.add_evaluation(made[key].id, env.id, TEST_SPLIT, scores(mode, ap, ap), fingerprint="f")

    # The protocol's report: exactly its rows, the active models left out.
    report = build_report(store, env)
    assert [(r["name"], r.get("order"), r["ap"]["closed"]) for r in report["rows"]] == [
        ("GD", None, 0.2), ("QD25", None, 0.4)]
    assert [r.label for r in dashboard.qualification_rows(store, env.id)] == ["GD", "QD25"]

    store.set_label_order(env.id, "active")
    report = build_report(store, env)
    assert [(r["name"], r.get("order"), r["ap"]["closed"]) for r in report["rows"]] == [
        ("GD", None, 0.2), ("QD15", "active", 0.5), ("QD25", "active", 0.6)]
    assert [r["label_hours"] for r in report["rows"]] == [0.0, 0.15, 0.25]
    text = format_report(report)
    assert re.search(r"QD15 \(active\) +Closed +50", text) and "QD25 (active) 0.25 h" in text
    rows = dashboard.qualification_rows(store, env.id)
    assert [(r.label, r.label_hours) for r in rows] == [("GD", 0.0), ("QD15 (active)", 0.15),
                                                        ("QD25 (active)", 0.25)]
    assert "| QD15 (active) | 50.0 | +30.0 |" in dashboard.table_markdown(rows)
    assert dashboard.plot_data(rows)[0].tolist() == [0, 15, 25]
    from app.report import write_report
    assert {p.name for p in write_report(store, env, report, tmp_path / "out")} >= {"report.json", "ap_vs_data.png"}


@pytest.mark.slow
def test_a_worker_trains_the_active_shares(store, env, active):
    import torch

    from app.worker.run import run_worker
    from tests.worker_support import tiny_general, tiny_settings

    torch.set_num_threads(1)
    tiny_general(store)
    tiny_settings(store)
    label(store, store.captures(env.id, quarter=4), active)
    pool = [c for c in store.captures(env.id) if c.quarter != 4]
    label(store, [pool[9], pool[2]], active)
    store.skip(pool[5].id, author="ana")  # done: counts towards QD25, trains nothing
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    report = build_report(store, env)
    assert [(r["name"], r.get("order")) for r in report["rows"]] == [("GD", None), ("QD15", "active")]
    [model] = Results(store).models(environment_id=env.id, kind="qualified")
    assert (model.fraction, model.label_order, model.name) == (15, "active", "QD15")
    label(store, [pool[0]], active)
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    report = build_report(store, env)
    assert [(r["name"], r.get("order"), r["train_images"]) for r in report["rows"]] == [
        ("GD", None, None), ("QD15", "active", 2), ("QD25", "active", 3)]


def test_the_captures_outside_an_active_share_are_what_self_training_pseudo_labels(store, env, active):
    from app.worker.training_sets import unlabelled_samples

    label(store, store.captures(env.id, quarter=4), active)
    pool = [c for c in store.captures(env.id) if c.quarter != 4]
    label(store, [pool[9], pool[2]], active)
    store.skip(pool[5].id, author="ana")
    label(store, [pool[0]], active)  # labelled, but after the share: its labels are not QD15's
    others = unlabelled_samples(store, env.id, 15, "active")
    assert sorted(s.image_id for s in others) == sorted(c.id for c in pool if c not in (pool[9], pool[2], pool[5]))
    assert all(s.boxes.shape == (0, 4) for s in others)                    # no labels go with them
    assert all(Path(s.image) == store.image_path(s.image_id) for s in others)
    assert unlabelled_samples(store, env.id, 25, "protocol") == []         # the paper's rows stay as they are


@pytest.mark.slow
def test_an_active_share_self_trains_when_the_recipe_gives_pseudo_labels_a_share(store, env, active):
    import torch

    from app.worker.run import model_file, run_worker
    from models import Detector
    from tests.worker_support import tiny_general, tiny_settings

    torch.set_num_threads(1)
    tiny_general(store)
    # Score 0: every detection of the (random) teacher is a box, so every other capture is used.
    tiny_settings(store, batch_size=4, recipe={"pseudo_share": 0.5, "pseudo_min_score": 0.0})
    label(store, store.captures(env.id, quarter=4), active)
    pool = [c for c in store.captures(env.id) if c.quarter != 4]
    label(store, [pool[9], pool[2]], active)
    run_worker(store.data_dir, threads=1, exit_when_idle=True)
    [model] = Results(store).models(environment_id=env.id, kind="qualified")
    meta = Detector.load(model_file(Results(store), model)).meta
    assert (meta["unlabelled_images"], meta["pseudo_images"]) == (len(pool) - 2, len(pool) - 2)
    assert meta["recipe"]["mixed_share"] == 0.5
    assert meta["train_images"] == 2
    report = build_report(store, env)
    assert [(r["name"], r.get("order"), r["train_images"], r.get("pseudo_images"), r.get("unlabelled_images"))
            for r in report["rows"]] == [("GD", None, None, None, None),
                                         ("QD15", "active", 2, len(pool) - 2, len(pool) - 2)]
    others = len(pool) - 2
    assert (f"self-training: QD15 (active) {others} of {others} other training captures pseudo-labelled"
            in format_report(report))
    rows = dashboard.qualification_rows(store, env.id)
    assert [(r.label, r.pseudo_images, r.unlabelled_images) for r in rows] == [
        ("GD", None, None), ("QD15 (active)", others, others)]
    assert f"Self-training: QD15 (active) {others} of {others} other" in dashboard.table_markdown(rows)


# --- the command line and an old database ------------------------------------------------------

def test_env_set_order_command(store, env, capsys):
    data = str(store.data_dir)
    assert main(["env", "set", env.name, "--order", "active", "--data", data, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["label_order"] == "active"
    assert store.environment(env.name).label_order == "active"
    assert main(["env", "list", "--data", data]) == 0
    assert re.search(rf"{env.name} +0 +active", capsys.readouterr().out)
    assert main(["env", "set", env.name, "--order", "protocol", "--data", data]) == 0
    assert "quarters 1, 2, 3" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["env", "set", env.name, "--order", "random", "--data", data])
    assert main(["env", "set", "nowhere", "--order", "active", "--data", data]) == 2


def test_an_old_database_keeps_its_models_and_evaluations_and_learns_first_done(tmp_path):
    from storage.schema import MIGRATIONS, _statements

    conn = sqlite3.connect(tmp_path / "doorqual.db", isolation_level=None)
    conn.execute("PRAGMA foreign_keys = ON")
    for script in MIGRATIONS[:3]:
        for statement in _statements(script):
            conn.execute(statement)
    conn.execute("PRAGMA user_version = 3")
    conn.execute("INSERT INTO environments (id, name, seed, created) VALUES (1, 'old', 5, 'then')")
    for cid, version in ((1, 2), (2, 0)):
        conn.execute("INSERT INTO captures (id, environment_id, sha256, ext, width, height, quarter, quarter_key,"
                     " state, version, labelled_at, created) VALUES (?, 1, ?, 'jpg', 4, 4, 1, 'k', ?, ?, ?, 'c')",
                     [cid, f"{cid:064x}", "labelled" if version else "unlabelled", version,
                      "t2" if version else None])
    conn.execute("INSERT INTO label_history (capture_id, version, state, boxes, author, saved_at, replaced_by,"
                 " replaced_at) VALUES (1, 1, 'labelled', '[]', 'ana', 't1', 'ben', 't2')")
    (tmp_path / "m.pt").write_bytes(b"weights")
    conn.execute("INSERT INTO models (id, kind, path, created) VALUES (1, 'general', 'm.pt', 'then')")
    conn.execute("INSERT INTO models (id, kind, environment_id, fraction, parent_id, path, created)"
                 " VALUES (2, 'qualified', 1, 25, 1, 'm.pt', 'then')")
    conn.execute("INSERT INTO evaluations (model_id, environment_id, split, mode, created)"
                 " VALUES (2, 1, 'quarter4', 'paper', 'then')")
    conn.close()
    with Store.open(tmp_path) as store:
        assert store.db.execute("PRAGMA user_version").fetchone()[0] == len(MIGRATIONS)
        assert store.db.execute("PRAGMA foreign_keys").fetchone()[0] == 1
        results = Results(store)
        assert [(m.id, m.fraction, m.parent_id, m.label_order) for m in results.models()] == [
            (1, None, None, "protocol"), (2, 25, 1, "protocol")]
        assert len(results.evaluations(model_id=2)) == 1  # the rebuild deleted nothing by cascade
        assert [c.first_done_at for c in store.captures(1)] == ["t1", None]  # the first save, not the last
        assert store.environment("old").label_order == "protocol"
        qd15 = results.add_model("qualified", tmp_path / "m.pt", environment_id=1, fraction=15, parent_id=1,
                                 label_order="active")
        assert (qd15.row_name, qd15.label_order) == ("QD15", "active")
        with pytest.raises(StoreError, match="label order"):
            results.add_model("qualified", tmp_path / "m.pt", fraction=15, label_order="random")
        with pytest.raises(sqlite3.IntegrityError):  # references are enforced again
            store.db.execute("INSERT INTO evaluations (model_id, split, mode, created) VALUES (99, 'q', 'paper', 'x')")
