"""Several threads and processes on one data directory: no lost save, no corruption."""
from __future__ import annotations

import multiprocessing
import os
import random
import signal
import subprocess
import sys
import threading
from pathlib import Path

from storage import Box, StaleVersion, Store
from tests.conftest import encode_image

REPO = Path(__file__).resolve().parents[1]

# Saves labels (and now and then ingests an image) in a loop, printing each completed step.
SAVER = """
import sys
from storage import Box, Store
from tests.conftest import encode_image
store = Store.open(sys.argv[1])
env = store.environment("crash")
cap = store.captures(env.id)[0]
version = cap.version
for i in range(1, 100000):
    box = Box(1, 1, 10 + i % 300, 20, i % 2)
    version = store.save_boxes(cap.id, [box], author=f"w{i}", base_version=version).version
    print(f"save {version} {box.x2} {box.status.value}", flush=True)
    if i % 7 == 0:
        image = store.add_capture(env.id, encode_image(32, 24, seed=i))
        print(f"image {image.id} {image.sha256}", flush=True)
"""


def test_sigkill_loses_no_printed_save(tmp_path):
    with Store.open(tmp_path) as store:
        env = store.create_environment("crash")
        store.add_capture(env.id, encode_image(320, 240, seed=0))
    child = subprocess.Popen([sys.executable, "-c", SAVER, str(tmp_path)], cwd=REPO,
                             stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": str(REPO)})
    printed = []
    stop_after = random.randint(30, 300)
    for line in child.stdout:
        printed.append(line.split())
        if len(printed) >= stop_after:
            break
    child.send_signal(signal.SIGKILL)
    child.wait()
    assert len(printed) >= stop_after, "the saver died by itself"

    with Store.open(tmp_path) as store:
        assert store.db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        env = store.environment("crash")
        cap = store.captures(env.id)[0]
        kept = {entry.version: entry.boxes for entry in store.history(cap.id)}
        kept[store.capture(cap.id).version] = store.boxes(cap.id)
        for fields in printed:
            if fields[0] == "save":
                version, x2, status = int(fields[1]), float(fields[2]), int(fields[3])
                assert kept[version] == [Box(1, 1, x2, 20, status)]
            else:
                image = store.capture(int(fields[1]))
                assert image.sha256 == fields[2] and store.image_path(image.id).is_file()
        for capture in store.captures(env.id):  # every row has its image
            assert store.image_path(capture.id).is_file()


def _race(data_dir: str, barrier, results, rounds: int) -> None:
    store = Store.open(data_dir)
    cap = store.captures(store.environment("race").id)[0]
    for round_ in range(rounds):
        barrier.wait()
        try:
            store.save_boxes(cap.id, [Box(1, 1, 10 + round_, 20, 0)], author=str(os.getpid()),
                             base_version=round_)
            results.put((round_, "won"))
        except StaleVersion:
            results.put((round_, "stale"))


def test_two_processes_on_one_base_version_exactly_one_wins(tmp_path):
    with Store.open(tmp_path) as store:
        env = store.create_environment("race")
        cap = store.add_capture(env.id, encode_image(seed=1))
    rounds = 15
    context = multiprocessing.get_context("spawn")
    barrier, results = context.Barrier(2), context.Queue()
    workers = [context.Process(target=_race, args=(str(tmp_path), barrier, results, rounds))
               for _ in range(2)]
    for worker in workers:
        worker.start()
    outcomes = [results.get(timeout=120) for _ in range(2 * rounds)]
    for worker in workers:
        worker.join(timeout=60)
        assert worker.exitcode == 0
    for round_ in range(rounds):
        assert sorted(o for r, o in outcomes if r == round_) == ["stale", "won"]
    with Store.open(tmp_path) as store:
        assert store.capture(cap.id).version == rounds
        assert len(store.history(cap.id)) == rounds - 1


def test_threads_share_a_store(store, env):
    shared = store.add_capture(env.id, encode_image(seed=0))
    wins, errors = [], []

    def work(worker: int) -> None:
        try:
            for i in range(10):
                cap = store.add_capture(env.id, encode_image(40, 30, seed=1000 * worker + i))
                store.save_boxes(cap.id, [Box(1, 1, 20, 20, 1)], author=str(worker), base_version=0)
                while True:  # contend on one capture: retry from the fresh version when stale
                    try:
                        store.save_boxes(shared.id, [Box(1, 1, 5 + worker, 9, 0)], author=str(worker),
                                         base_version=store.capture(shared.id).version)
                        wins.append(worker)
                        break
                    except StaleVersion:
                        continue
        except Exception as error:  # surfaced by the assertion below
            errors.append(error)

    threads = [threading.Thread(target=work, args=(w,)) for w in range(6)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == []
    assert len(store.captures(env.id, labelled=True)) == 61  # and the shared one
    assert store.capture(shared.id).version == len(wins) == 60
    assert len(store.history(shared.id)) == 59
    sizes = [c.total for c in store.quarter_counts(env.id).values()]
    assert max(sizes) - min(sizes) <= 1


def _add_in_child(data_dir: str, results) -> None:
    from storage import NewCapture

    store = Store.open(data_dir)
    env = store.environment("fork")
    added = store.add_captures(env.id, [NewCapture(encode_image(20, 10, seed=100 + i)) for i in range(4)])
    results.put(len(added))


def test_a_forked_child_can_add_captures_after_the_parent_did(tmp_path):
    from storage import NewCapture

    with Store.open(tmp_path) as store:
        env = store.create_environment("fork")
        store.add_captures(env.id, [NewCapture(encode_image(20, 10, seed=i)) for i in range(4)])  # pool started
    context = multiprocessing.get_context("fork")
    results = context.Queue()
    child = context.Process(target=_add_in_child, args=(str(tmp_path), results))
    child.start()
    assert results.get(timeout=60) == 4
    child.join(timeout=30)
    assert child.exitcode == 0
    with Store.open(tmp_path) as store:
        assert len(store.captures(store.environment("fork").id)) == 8
