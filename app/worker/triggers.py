"""What the labelling state asks of the worker: the qualification protocol's jobs.

    Triggers(store, queue, settings).sync()      # every worker calls this while it polls

- test quarter (4) complete -> `evaluate` the general detector on it (the GD row);
- quarters 1..k and 4 complete -> `qualify` k (QD25, QD50, QD75; QD100 as `deploy` when the
  settings ask for it); a model whose test labels changed is `evaluate`d again;
- in an environment labelled in the active order, a share complete instead of a quarter ->
  `qualify` that share (QD15, QD25, QD50, QD75; see `app.worker.training_sets.share_captures` for when one is);
- enough captures labelled (any quarter) -> `assist`: a quick fine-tune on all of them (the
  newest fifth held out to check it, `assist_check_split`), again as the labels grow
  (`assist_threshold`), an older one still running cancelled;
- unlabelled captures a model has not seen yet -> `prelabel` them with the suggestion model:
  the fresh assist model when it trained on more labels than the best qualified one, else that
  qualified model, else the general detector.

Each result remembers the `fingerprint` of the labels it came from (ids, versions and states of
the captures used). When the labels change, the result is marked stale and a re-run is queued to
start `debounce_s` after the last edit, not one per click. Jobs carry a key (one live job per key,
enforced by the database), so several workers running the triggers queue each job once. A job
that failed or was cancelled for the current labels is not queued again until they change.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from app.errors import UsageError
from app.worker.settings import WorkerSettings, general_checkpoint
from app.worker.training_sets import (FRACTION_QUARTERS, ORDER_FRACTIONS, assist_threshold, label_fingerprint,
                               picks_captures, training_fingerprint)
from storage.clock import utc
from storage.errors import AlreadyExists
from storage.quarters import TEST_QUARTER
from storage.queue import Job, JobQueue
from storage.results import ModelRecord, Results
from vocabulary import JOB_KINDS, PROTOCOL, TEST_SPLIT

# Lower runs first, in the vocabulary's order of the job kinds.
PRIORITY = {kind: rank for rank, kind in enumerate(JOB_KINDS)}


@dataclass(frozen=True)
class Want:
    """A job the labelling state calls for; `payload["fingerprint"]` names the labels it is for."""

    kind: str
    key: str
    payload: dict[str, Any]


class Triggers:
    def __init__(self, store, queue: JobQueue, settings: WorkerSettings):
        self.store, self.queue, self.settings = store, queue, settings
        self.results = Results(store)
        self._general: tuple[tuple, ModelRecord] | None = None  # (path, mtime, size) -> row

    def sync(self) -> list[Job]:
        """Mark stale results, queue or postpone what the labels call for; returns those jobs."""
        touched = []
        for env in self.store.environments():
            self.mark_stale(env.id)
            for want in self.wants(env.id):
                job = self._ensure(want)
                if job is not None:
                    touched.append(job)
        return touched

    # --- what is wanted ---------------------------------------------------------------------

    def general(self) -> ModelRecord:
        """The general detector's models row (UsageError when none is configured)."""
        path = general_checkpoint(self.store, self.settings)
        stat = os.stat(path)
        identity = (str(path), stat.st_mtime_ns, stat.st_size)
        if self._general is None or self._general[0] != identity:  # hash the file only when it changed
            self._general = (identity, self.results.general_model(path))
        return self._general[1]

    def wants(self, env_id: int) -> list[Want]:
        counts = self.store.quarter_counts(env_id)
        try:
            general = self.general()
        except UsageError:
            general = None
        wants = self._protocol(env_id, counts, general) if counts[TEST_QUARTER].complete else []
        if general is None:
            return wants
        if self.settings.assist:  # from the first labels, whatever their quarter
            wants.extend(self._assist(env_id, general))
        # Before the test quarter is complete the UI runs the general detector itself; stored
        # suggestions are wanted there only from a model that learnt the building.
        if self.settings.prelabel and (counts[TEST_QUARTER].complete
                                       or self.suggestion_model(env_id, general).kind == "assist"):
            wants.extend(self._prelabel(env_id, general))
        return wants

    def _protocol(self, env_id: int, counts, general: ModelRecord | None) -> list[Want]:
        """The protocol's jobs once the test quarter is labelled: the GD baseline, each row due."""
        test = label_fingerprint(self.store, env_id, (TEST_QUARTER,))
        if general is None:
            # Queue the baseline anyway: its job fails at once with the reason, where the
            # technician sees it (`doorqual jobs`, the dashboard), instead of nothing happening.
            return [Want("evaluate", f"evaluate:{env_id}:GD",
                         {"environment_id": env_id, "model_id": None, "fingerprint": f"no-general:{test}"})]
        wants = []
        if not self._evaluated(general.id, env_id, test):
            wants.append(Want("evaluate", f"evaluate:{env_id}:GD", {
                "environment_id": env_id, "model_id": general.id,
                "fingerprint": f"{general.id}:{test}"}))
        order = self.store.environment(env_id).label_order
        # QD100 trains on the test quarter too: only when deploying.
        fractions = sorted(f for f in FRACTION_QUARTERS if f < 100 or self.settings.deploy)
        if order != PROTOCOL:
            fractions = [*ORDER_FRACTIONS[order], *(f for f in fractions if f == 100)]
        for fraction in fractions:
            if picks_captures(order, fraction):
                trained_on = training_fingerprint(self.store, env_id, general, fraction, order)
                if trained_on is None:
                    continue
            elif all(counts[q].complete for q in FRACTION_QUARTERS[fraction]):
                trained_on = training_fingerprint(self.store, env_id, general, fraction)
            else:
                continue
            model = self._model(env_id, fraction, trained_on)
            if model is None:
                kind = "deploy" if fraction == 100 else "qualify"
                payload = {"environment_id": env_id, "fraction": fraction, "general_id": general.id,
                           "fingerprint": trained_on}
                key = f"{kind}:{env_id}:{fraction}"
                if picks_captures(order, fraction):  # its own job: a protocol one may still be running
                    payload["order"], key = order, f"{kind}:{env_id}:{order}:{fraction}"
                wants.append(Want(kind, key, payload))
            elif not self._evaluated(model.id, env_id, test):
                wants.append(Want("evaluate", f"evaluate:{env_id}:{model.id}", {
                    "environment_id": env_id, "model_id": model.id, "fingerprint": f"{model.id}:{test}"}))
        return wants

    def suggestion_model(self, env_id: int, general: ModelRecord) -> ModelRecord:
        """The model whose detections are the suggestions: the fresh assist model when it trained
        on more labelled captures than the fresh qualified model trained on the most data (a
        qualified model that recorded no count wins), else that qualified model, else the GD."""
        qualified = self.results.deployed_model(env_id, parent_id=general.id)
        assist = self.results.assist_model(env_id, parent_id=general.id) if self.settings.assist else None
        if assist is not None and (qualified is None or (qualified.train_images is not None
                                                         and assist.train_images > qualified.train_images)):
            return assist
        return qualified or general

    def _assist(self, env_id: int, general: ModelRecord) -> list[Want]:
        labelled = self.store.capture_count(env_id).labelled
        due = assist_threshold(labelled, self.settings.assist_first, self.settings.assist_growth)
        if due is None:
            return []
        made = self.results.assist_model(env_id, parent_id=general.id)
        if made is not None and made.train_images >= due:
            return []
        key = f"assist:{env_id}"
        latest = self.queue.latest(key)
        if latest is not None and latest.state == "running" and latest.payload.get("labelled", 0) < due:
            self.queue.cancel(latest.id)  # superseded: more labels arrived than it trains on
        return [Want("assist", key, {"environment_id": env_id, "general_id": general.id, "labelled": due,
                                     "fingerprint": f"{general.id}:{due}"})]

    def _prelabel(self, env_id: int, general: ModelRecord) -> list[Want]:
        model = self.suggestion_model(env_id, general)
        if not self.store.count_to_prelabel(env_id, model.label):
            return []
        newest = self.store.newest_capture_id(env_id)
        # New captures (a higher newest id) or a new model make a new fingerprint; labelling
        # the pending ones does not, so the job isn't postponed while the technician works.
        return [Want("prelabel", f"prelabel:{env_id}", {
            "environment_id": env_id, "model_id": model.id, "fingerprint": f"{model.label}:{newest}"})]

    def _model(self, env_id: int, fraction: int, trained_on: str) -> ModelRecord | None:
        found = [m for m in self.results.models(environment_id=env_id, fraction=fraction, fresh_only=True)
                 if m.fingerprint == trained_on]
        return found[-1] if found else None

    def _evaluated(self, model_id: int, env_id: int, test: str) -> bool:
        return any(e.fingerprint == test for e in self.results.evaluations(
            environment_id=env_id, model_id=model_id, split=TEST_SPLIT, fresh_only=True))

    # --- staleness --------------------------------------------------------------------------

    def mark_stale(self, env_id: int) -> int:
        """Flag results made from labels that have changed since; returns how many."""
        test = label_fingerprint(self.store, env_id, (TEST_QUARTER,))
        marked = 0
        for evaluation in self.results.evaluations(environment_id=env_id, split=TEST_SPLIT, fresh_only=True):
            if evaluation.fingerprint != test:
                self.results.mark_evaluation_stale(evaluation.id)
                self._mark_job(evaluation.job_id)
                marked += 1
        for model in self.results.models(environment_id=env_id, kind="qualified", fresh_only=True):
            if model.parent_id is None or not (model.fraction in FRACTION_QUARTERS
                                               or picks_captures(model.label_order, model.fraction)):
                continue
            parent = self.results.model(model.parent_id)
            if model.fingerprint != training_fingerprint(self.store, env_id, parent, model.fraction,
                                                         model.label_order):
                self.results.mark_model_stale(model.id)
                self._mark_job(model.job_id)
                marked += 1
        return marked

    def _mark_job(self, job_id: int | None) -> None:
        if job_id is not None:
            self.queue.mark_stale(job_id)

    # --- queueing ---------------------------------------------------------------------------

    def request_deploy(self, env_id: int) -> Job:
        """Queue QD100 (all four quarters) for an environment now, or return the job that
        already covers its current labels."""
        counts = self.store.quarter_counts(env_id)
        missing = [q for q in FRACTION_QUARTERS[100] if not counts[q].complete]
        if missing:
            raise UsageError(f"QD100 trains on all four quarters; finish labelling quarter(s) "
                             f"{', '.join(map(str, missing))} first")
        general = self.general()
        trained_on = training_fingerprint(self.store, env_id, general, 100)
        want = Want("deploy", f"deploy:{env_id}:100", {
            "environment_id": env_id, "fraction": 100, "general_id": general.id, "fingerprint": trained_on})
        job = self._ensure(want, start=None)
        return job if job is not None else self.queue.latest(want.key)

    def _ensure(self, want: Want, start: str | None = "debounce") -> Job | None:
        """Queue `want` unless a job already covers it; postpone a queued one whose labels moved."""
        latest = self.queue.latest(want.key)
        if start == "debounce":
            start = utc(self.settings.debounce_s) if self.settings.debounce_s > 0 else None
        if latest is not None:
            same = latest.payload.get("fingerprint") == want.payload["fingerprint"]
            if latest.state == "running" or (latest.state == "queued" and same):
                return None  # in hand; a running job's result is checked again when it is done
            if latest.state == "queued":
                return self.queue.get(latest.id) if self.queue.reschedule(latest.id, want.payload, start) else None
            if same:
                return None  # done, failed or cancelled for exactly these labels: respect that
        try:
            return self.queue.enqueue(want.kind, want.payload, key=want.key, run_after=start,
                                      priority=PRIORITY[want.kind])
        except AlreadyExists:
            return None  # another worker's triggers queued it a moment ago

