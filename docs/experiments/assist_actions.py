"""Experiment: what assist models save the technician, and what they cost the QD25 row.

    .venv/bin/python docs/experiments/assist_actions.py --coco DIR [--general CKPT] [--assist on|off]
        [--seconds-per-action 2] [--threads 1] [--json OUT]

A real data directory (SQLite, the images imported as a robot's upload would be), the shipped
worker (`app.worker.run.Worker`: its triggers, queue and job handlers, assist models on or off)
and the scripted technician of tests/technician.py, labelling the environment in the protocol's
order from its first capture: the test quarter, then quarter 1. For each capture it counts the
technician's actions on the suggestions the labelling tab would show at that moment
(`docs/experiments/suggestion_actions.py`'s count: stored pre-labels, else the general detector
on the fly, from the tab's score thresholds, `app.ui.suggestions.shown_from`), then saves the
ground truth as the labels.

Time is the technician's: each action takes `--seconds-per-action`. The worker is one process
running one job at a time; every job really runs here (the fine-tunes included) and takes the
wall-clock seconds it took, starting when the worker is free and the labels it reads are
there. A `prelabel` job stores each capture's suggestions as it goes (in the order the
technician opens them), and each is shown from the moment it was stored; a fine-tune still
running leaves the technician with the older suggestions. The figures: actions
per capture over the test quarter and quarter 1 (against labelling from scratch: 3 per door
+ 1), and the minutes from the first capture until the QD25 row exists. With debounce 0 (the
row's wait after the last edit is the same with and without assist models).

A job runs here from start to end, so what the worker does to a running assist job is put in
after it: cancelled when a newer one falls due before its end, stepped aside when it is still
running as QD25's last label is saved (the QD25 row then starts at once). An assist model
running as the test quarter's last label is saved runs on here, and the GD baseline after it,
where the worker would run the baseline first: its suggestions come here an evaluation's time
(seconds) sooner than they would.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
os.environ.setdefault("MUJOCO_GL", "osmesa")

ENVIRONMENT = "experiment"
LABELLED_QUARTERS = (4, 1)  # what QD25 needs: the test quarter, then quarter 1


def imported(coco_dir: Path):
    """A fresh data directory holding the COCO folder's images as one environment, imported as a
    robot's upload would be: (store, environment, the captures of LABELLED_QUARTERS in the
    protocol's order, {capture id: its doors})."""
    from app.label_order import protocol_order
    from labeling.importer import import_path
    from storage import Store
    from tests.technician import truth_by_image

    coco = json.loads((coco_dir / "annotations.json").read_text())
    doors = truth_by_image(coco)
    by_sha = {hashlib.sha256((coco_dir / "images" / Path(i["file_name"]).name).read_bytes()).hexdigest(): i["id"]
              for i in coco["images"]}
    store = Store.open(Path(tempfile.mkdtemp(prefix="doorqual-assist-")))
    env = store.create_environment(ENVIRONMENT, seed=0)
    import_path(store, coco_dir / "images", ENVIRONMENT, fmt="images", robot="experiment")
    captures = [c for c in protocol_order(store.captures(env.id)) if c.quarter in LABELLED_QUARTERS]
    return store, env, captures, {c.id: doors[by_sha[c.sha256]] for c in captures}


def run(coco_dir: Path, general: Path, assist: bool, seconds_per_action: float, threads: int) -> dict:
    import torch

    from app.ui.geometry import ImagePlane
    from app.ui.session import shown_suggestions
    from app.ui.suggestions import Suggester
    from app.report import qualification_table
    from app.worker.run import Worker
    from app.worker.settings import WorkerSettings
    from app.worker.training_sets import assist_threshold
    from storage.queue import JobQueue
    from storage.results import Results
    from suggestion_actions import actions_with

    torch.set_num_threads(threads)
    store, env, captures, truth = imported(coco_dir)
    settings = WorkerSettings(general=str(general), debounce_s=0.0, assist=assist, seed=0)
    settings.save(store)
    results = Results(store)

    # What the tab shows when no job stored suggestions: the general detector, run on the fly.
    on_the_fly = Suggester(store, general, threads=threads)
    live = {c.id: on_the_fly.compute(c) for c in captures}  # nothing is stored yet: the detector runs
    on_the_fly.close()
    stored_view = Suggester(store, general, on_the_fly=False)

    def stored_now() -> dict:
        return {c.id: stored_view.stored(c) for c in store.captures(env.id, state="unlabelled")}

    # {capture id: [(from when, its stored suggestions), ...]}, one entry per prelabel job that
    # reached it, from the moment that job stored them (it stores each capture's as it goes).
    shown_from: dict[int, list] = {}
    worker = Worker(store, "experiment", threads=threads)
    stop = threading.Event()
    free_at, events = 0.0, []

    def cost(capture, at: float) -> tuple[int, dict, str | None]:
        """The technician's actions on `capture` opened at time `at`, how its suggestions sorted,
        and the model they came from."""
        stored = next((view for since, view in reversed(shown_from.get(capture.id, [])) if since <= at), None)
        model, suggestions = stored if stored is not None else live[capture.id]
        shown = shown_suggestions(suggestions, [])
        plane = ImagePlane.for_image(capture.width, capture.height)
        actions, sorts = actions_with([s.box for s in shown], truth[capture.id], plane)
        return actions, sorts, model

    def due(labelled: int):
        return assist_threshold(labelled, settings.assist_first, settings.assist_growth) if assist else None

    def next_assist_due(index: int, saved_at: float, start: float) -> float:
        """When, labelling on from capture `index` (saved at `saved_at`) with the suggestions
        shown at `start`, a newer assist model falls due: the worker then cancels a running one."""
        labelled, t = index + 1, saved_at
        while due(labelled) == due(labelled - 1):
            if labelled >= len(captures):
                return float("inf")
            t += cost(captures[labelled], start)[0] * seconds_per_action
            labelled += 1
        return t

    def work_until(until: float, labels_at: float, index: int) -> None:
        """Run the jobs the worker starts before `until`, the labels as they are at `labels_at`
        (capture `index`, the one being labelled, saved at `until`)."""
        nonlocal free_at
        while free_at < until:
            queue = JobQueue(store, stale_after_s=settings.stale_after_s)
            worker.housekeeping(queue, settings)
            job = queue.claim(worker.name)
            if job is None:
                return
            start = max(free_at, labels_at)
            cancel_at = next_assist_due(index, until, start) if job.kind == "assist" else float("inf")
            began, began_wall = time.perf_counter(), time.time()
            worker.run(job, queue, settings, stop)
            free_at = start + time.perf_counter() - began
            done = queue.find(job.id)
            event = {"kind": job.kind, "start_s": round(start, 1), "seconds": round(free_at - start, 1),
                     "state": done.state, "result": done.result}
            if free_at > cancel_at:  # superseded before it finished: the worker cancelled it then
                if "model_id" in done.result:  # kept (one its check turned down was never recorded)
                    results.mark_model_stale(done.result["model_id"])
                free_at = cancel_at
                event.update(state="cancelled", seconds=round(cancel_at - start, 1), would_take_s=event["seconds"])
            events.append(event)
            if job.kind == "prelabel":
                stored_at = {capture_id: datetime.fromisoformat(created).timestamp() for capture_id, created in
                             store.db.execute("SELECT capture_id, created FROM prelabelled WHERE model = ?",
                                              [results.model(job.payload["model_id"]).label])}
                for capture_id, view in stored_now().items():
                    if capture_id in stored_at:
                        since = min(free_at, start + max(0.0, stored_at[capture_id] - began_wall))
                        shown_from.setdefault(capture_id, []).append((since, view))

    clock, per_capture = 0.0, []
    for index, capture in enumerate(captures):
        actions, sorts, model = cost(capture, clock)
        finish = clock + actions * seconds_per_action
        work_until(finish, labels_at=clock, index=index)
        store.save_boxes(capture.id, truth[capture.id], author="technician", base_version=capture.version)
        store.record_label_time(capture.id, actions * seconds_per_action, "technician")
        per_capture.append({"capture": capture.id, "quarter": capture.quarter, "doors": len(truth[capture.id]),
                            "actions": actions, "suggestions_from": model, "at_s": round(clock, 1), **sorts})
        clock = finish

    labelled_at = clock
    last = events[-1] if events else None
    if last is not None and last["kind"] == "assist" and last["state"] == "done" and free_at > labelled_at:
        # Running when QD25's last label was saved: the worker's assist job steps aside for the
        # row (app.worker.run.YIELDS_TO) at its next report once the row has waited two polls,
        # and resumes after it, so its model is not there for the row's jobs.
        aside_at = labelled_at + 2 * settings.poll_s + settings.heartbeat_s
        if "model_id" in last["result"]:
            results.mark_model_stale(last["result"]["model_id"])
        last.update(state="stepped aside", seconds=round(aside_at - last["start_s"], 1),
                    left_s=round(free_at - aside_at, 1))
        free_at = aside_at
    while not results.models(environment_id=env.id, fraction=25):
        before = len(events)
        work_until(float("inf"), labels_at=clock, index=len(captures))
        if len(events) == before:
            raise RuntimeError("the worker has nothing left to run and no QD25 row exists")
        clock = max(clock, free_at)
    qd25 = next(e for e in events if e["kind"] == "qualify")
    table = qualification_table(store, env.id)
    return {
        "coco": str(coco_dir), "general": str(general), "assist": assist, "threads": threads,
        "seconds_per_action": seconds_per_action,
        "captures": {str(q): sum(1 for c in captures if c.quarter == q) for q in LABELLED_QUARTERS},
        "actions_per_capture": {str(q): mean([p["actions"] for p in per_capture if p["quarter"] == q])
                                for q in LABELLED_QUARTERS} | {"both": mean([p["actions"] for p in per_capture])},
        "from_scratch_per_capture": mean([1 + 3 * p["doors"] for p in per_capture]),
        "labelled_min": round(labelled_at / 60, 2),
        "qd25_min": round((qd25["start_s"] + qd25["seconds"]) / 60, 2),
        "qd25_waited_min": round((qd25["start_s"] - labelled_at) / 60, 2),
        "assist_cancelled": sum(1 for e in events if e["kind"] == "assist" and e["state"] == "cancelled"),
        "assist_stepped_aside": sum(1 for e in events if e["kind"] == "assist" and e["state"] == "stepped aside"),
        "assist_not_offered": sum(1 for e in events if e["kind"] == "assist" and e["state"] == "done"
                                  and e["result"].get("offered") is False),
        "worker_seconds": {k: round(sum(e["seconds"] for e in events if e["kind"] == k), 1)
                           for k in sorted({e["kind"] for e in events})},
        "rows": [{k: r.get(k) for k in ("name", "ap_paper", "ap_standard", "train_images")} for r in table["rows"]],
        "events": events, "per_capture": per_capture, "data_dir": str(store.data_dir),
    }


def mean(values) -> float:
    return round(sum(values) / max(1, len(values)), 3)


def summary(result: dict) -> str:
    a = result["actions_per_capture"]
    return (f"{result['coco']} with {Path(result['general']).name}, assist {'on' if result['assist'] else 'off'}:"
            f" actions per capture test quarter {a['4']:.2f}, quarter 1 {a['1']:.2f}, both {a['both']:.2f}"
            f" (from scratch {result['from_scratch_per_capture']:.2f}); labelled in {result['labelled_min']:.1f} min,"
            f" QD25 at {result['qd25_min']:.1f} min (waited {result['qd25_waited_min']:.1f});"
            f" worker seconds {result['worker_seconds']}; assist models cancelled {result['assist_cancelled']},"
            f" stepped aside {result['assist_stepped_aside']}, turned down by their check {result['assist_not_offered']};"
            f" rows {json.dumps(result['rows'])}")


if __name__ == "__main__":
    from models.weights import shipped_general_path

    parser = argparse.ArgumentParser()
    parser.add_argument("--coco", required=True, help="a COCO folder (annotations.json, images/) to label")
    parser.add_argument("--general", help="general detector checkpoint (default: the shipped one)")
    parser.add_argument("--assist", choices=("on", "off"), required=True)
    parser.add_argument("--seconds-per-action", type=float, default=2.0)
    parser.add_argument("--threads", type=int, default=1, help="the worker's torch threads (its default here)")
    parser.add_argument("--json", help="append the full result to this JSON-lines file")
    args = parser.parse_args()
    if not (Path(args.coco) / "annotations.json").is_file():
        parser.error(f"--coco {args.coco} is not a COCO folder (no annotations.json); render one with "
                     "`doorqual simulate` or give another")
    result = run(Path(args.coco).resolve(), Path(args.general or shipped_general_path()).resolve(), args.assist == "on",
                 args.seconds_per_action, args.threads)
    print(summary(result), flush=True)
    if args.json:
        with open(args.json, "a") as out:
            out.write(json.dumps(result) + "\n")
