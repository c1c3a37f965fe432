"""Two `doorqual worker` processes on one data directory and many queued jobs: each job runs
exactly once (one set of result rows per job), both workers take part, and their triggers
queue each wanted job once."""
from __future__ import annotations

import signal
import subprocess
import sys
import time

import torch

from storage.queue import JobQueue
from storage.results import Results
from tests.worker_support import add_scenes, label_quarter, tiny_general, tiny_settings

torch.set_num_threads(1)
JOBS = 24


def test_two_workers_run_each_job_exactly_once(store, env):
    truth = add_scenes(store, env.id, 8, seed=11)
    tiny_general(store)
    tiny_settings(store)
    gd = Results(store).general_model(store.data_dir / "models" / "general.pt")
    workers = [subprocess.Popen([sys.executable, "-m", "app.cli", "worker", "--data", str(store.data_dir),
                                 "--threads", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
               for _ in range(2)]
    try:
        # Wait until both are polling, then give them work all at once.
        deadline, ready = time.monotonic() + 60, set()
        while len(ready) < 2:
            for n, w in enumerate(workers):
                if n not in ready and "worker " in w.stderr.readline():  # its first log line
                    ready.add(n)
            assert time.monotonic() < deadline and all(w.poll() is None for w in workers)
        label_quarter(store, env.id, 4, truth)  # their triggers want the GD baseline: queued once
        queue = JobQueue(store)
        # Ours evaluate the GD too: one of them done first would answer the triggers' want.
        while not queue.jobs():
            assert time.monotonic() < deadline + 120 and all(w.poll() is None for w in workers)
            time.sleep(0.05)
        ids = [queue.enqueue("evaluate", {"environment_id": env.id, "model_id": gd.id, "n": n}).id
               for n in range(JOBS)]
        while queue.jobs(states=["queued", "running"]) or len(queue.jobs()) < JOBS + 1:
            assert time.monotonic() < deadline + 300, [j.state for j in queue.jobs()]
            assert all(w.poll() is None for w in workers)
            time.sleep(0.2)
    finally:
        for w in workers:
            w.send_signal(signal.SIGTERM)
        codes = [w.wait(60) for w in workers]
    assert codes == [0, 0]

    jobs = JobQueue(store).jobs()
    assert len(jobs) == JOBS + 1  # ours and one baseline from the two workers' triggers
    assert [j.key for j in jobs if j.key] == [f"evaluate:{env.id}:GD"]
    assert all(j.state == "done" and j.attempts == 1 for j in jobs)
    evaluations = Results(store).evaluations(environment_id=env.id)
    per_job = sorted(e.job_id for e in evaluations)
    assert per_job == sorted([j.id for j in jobs] * 2)  # paper + standard, once per job
    assert set(ids) <= {j.id for j in jobs}
    assert len({j.worker for j in jobs}) == 2  # both took part
