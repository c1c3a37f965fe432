"""Where the dashed suggestion boxes come from: stored pre-labels, else the detector on the fly.

`prelabel` jobs store a model's detections per capture (`Store.suggestions`). When none are
stored, the current best model (the deployed qualified one when there is one, else the shipped
general detector) runs on the image in a background thread, so changing capture never waits
for it; results are cached per capture.
"""
from __future__ import annotations

import logging
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable, Iterable

from labeling import Box
from storage import Store
from storage.records import Capture, Suggestion, box_problem
from storage.results import Results, is_assist_label

log = logging.getLogger(__name__)

MIN_SCORE = 0.5  # detections below this are noise to a technician, not a suggestion
# An assist model has trained for a minute or two on a few dozen captures: its doors score
# lower than a general or qualified detector's, so it is shown from a lower score (chosen by
# the scripted technician's actions: docs/worker.md, "Assist models").
ASSIST_MIN_SCORE = 0.2


def shown_from(model: str | None, min_score: float = MIN_SCORE) -> float:
    """The score from which suggestions made by `model` (a ModelRecord.label) are shown:
    `min_score`, or for an assist model ASSIST_MIN_SCORE when that is lower."""
    return min(min_score, ASSIST_MIN_SCORE) if is_assist_label(model) else min_score


def suggestions_from(detections: Iterable, width: int, height: int, model: str | None,
                     min_score: float = MIN_SCORE) -> list[Suggestion]:
    """The suggestions a detector's `detections` (models.Detection: x1, y1, x2, y2, status,
    score) make in a `width` x `height` image, best score first, each named after `model`.

    The one rule for stored pre-labels and on-the-fly suggestions alike: a detection scoring at
    least `min_score` becomes a "prelabel" box, clipped to the image, and is kept when that box
    is valid there (storage.records.box_problem: at least 2 px each way).
    """
    out = []
    for d in detections:
        if d.score < min_score:
            continue
        x1, y1 = max(0.0, float(d.x1)), max(0.0, float(d.y1))
        x2, y2 = min(float(width), float(d.x2)), min(float(height), float(d.y2))
        box = Box(x1, y1, x2, y2, int(d.status), source="prelabel")
        if box_problem(box, width, height) is None:
            out.append(Suggestion(box, float(d.score), model))
    out.sort(key=lambda s: -s.score)
    return out


def shipped_model_path() -> Path | None:
    """The general detector shipped with the package (None when its file is missing)."""
    from models import ModelError
    from models.weights import shipped_general_path

    try:
        path = Path(shipped_general_path())
    except ModelError:  # not trained yet: labelling works, without on-the-fly suggestions
        return None
    return path if path.exists() else None


class Suggester:
    """Suggestions for captures of one store, computed at most once per capture."""

    def __init__(self, store: Store, model_path: str | Path | None = None, *,
                 min_score: float = MIN_SCORE, threads: int = 1, enabled: bool = True,
                 on_the_fly: bool = True) -> None:
        self.store = store
        self.enabled = enabled  # off: the technician labels from scratch (a measured baseline)
        # on_the_fly off: stored pre-labels only, no model in this process
        self.model_path = None if not (enabled and on_the_fly) else (Path(model_path) if model_path
                                                                    else shipped_model_path())
        self.min_score = min_score
        self.threads = threads
        self._detector = None
        self._lock = threading.Lock()
        self._cache: dict[int, tuple[str | None, list[Suggestion]]] = {}
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="doorqual-suggest")

    @property
    def model_name(self) -> str | None:
        return self.model_path.name if self.model_path else None

    def stored(self, capture: Capture) -> tuple[str | None, list[Suggestion]] | None:
        """The pre-labels a job stored for this capture, or None when there are none."""
        every = self.store.suggestions(capture.id)  # read once: this runs each time a capture opens
        if not every:
            return None
        shown = [s for s in every if s.score >= shown_from(s.model, self.min_score)]
        return (shown[0].model if shown else None), shown

    def compute(self, capture: Capture) -> tuple[str | None, list[Suggestion]]:
        """Stored pre-labels, else the model's detections on the image (slow: call off-thread).
        Stored ones are read each time (a prelabel job may have replaced them since); only the
        on-the-fly detections are cached."""
        if not self.enabled:
            return None, []
        stored = self.stored(capture)
        if stored is not None:
            return stored
        if capture.id not in self._cache:
            self._cache[capture.id] = self._predict(capture)
        return self._cache[capture.id]

    def submit(self, capture: Capture, done: Callable[[int, str | None, list[Suggestion]], None]) -> Future:
        """Compute in the background; `done(capture_id, model, suggestions)` is called after."""
        def run():
            try:
                model, suggestions = self.compute(capture)
            except Exception:  # a broken checkpoint must not break labelling; it is logged
                log.exception("suggestions for capture %s failed", capture.id)
                model, suggestions = None, []
            done(capture.id, model, suggestions)
        return self._pool.submit(run)

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)

    def _predict(self, capture: Capture) -> tuple[str | None, list[Suggestion]]:
        detector = self._load()
        if detector is None:
            return None, []
        rgb = self.store.image(capture.id)
        detections = detector.predict(rgb)
        return self.model_name, suggestions_from(detections, capture.width, capture.height, self.model_name,
                                                 self.min_score)

    def _load(self):
        with self._lock:
            if self._detector is None and self.model_path is not None:
                import torch
                from models import Detector

                torch.set_num_threads(self.threads)
                self._detector = Detector.load(self.model_path)
            return self._detector


def suggestion_source(store: Store, env_id: int, model: str, now: datetime | None = None) -> str:
    """Where a capture's suggestions come from, as the labelling tab says it: an assist model
    as "assist model, 24 labels, 3 min ago" (it learns the building while the technician
    labels, so its age and labels matter), any other model as "model `LABEL`"."""
    for record in Results(store).models(environment_id=env_id, kind="assist"):
        if record.label == model:
            made = datetime.fromisoformat(record.created)
            minutes = max(0, int(((now or datetime.now(timezone.utc)) - made).total_seconds() // 60))
            ago = "just now" if minutes == 0 else f"{minutes} min ago" if minutes < 120 else f"{minutes // 60} h ago"
            return f"assist model, {record.train_images} labels, {ago}"
    return f"model `{model}`"
