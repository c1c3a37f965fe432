"""A labelling session's store writes: queued in order, each save on the version the one before made.

Two technicians may edit the same capture. Every box save names the capture version it builds
on (`Store.save_boxes(..., base_version=)`); the store refuses it when someone else saved in
between. `SaveQueue` keeps those versions, runs the writes through one writer (at once, or on
the UI's writer thread) and keeps what they found for the session to show.
"""
from __future__ import annotations

import threading
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Callable

from labeling import Box
from storage import StaleVersion, Store
from storage.records import Capture

WriteFn = Callable[[Callable[[], None]], Future]


def write_now(write: Callable[[], None]) -> Future:
    """Run a store write at once (tests, scripts); the UI passes a background writer instead."""
    done: Future = Future()
    write()
    done.set_result(None)
    return done


@dataclass(frozen=True)
class Refusal:
    """A save the store refused because another technician saved the capture first: the boxes
    we sent, the boxes it holds now and the capture as it is now."""

    mine: list[Box]
    theirs: list[Box]
    now: Capture


class SaveQueue:
    """The box saves and label times of one session, written in the order they were queued.

    `save` runs on the UI thread; the writes run wherever `run_write` puts them, and take only
    this queue's lock: never the session's, which the UI thread may hold while it waits for a
    write (`wait_for`). After a refusal the saves still queued for that capture are dropped,
    since they were built on the version the other technician replaced.
    """

    def __init__(self, store: Store, author: str, run_write: WriteFn = write_now) -> None:
        self.store = store
        self.author = author
        self.run_write = run_write
        self._lock = threading.Lock()
        self._versions: dict[int, int] = {}  # capture id -> version the next save builds on
        self._generation: dict[int, int] = {}  # bumped by a refusal: saves queued before are void
        self._pending: dict[int, Future] = {}  # capture id -> its last queued save (UI thread only)
        self._saved: dict[int, Capture] = {}
        self._refused: dict[int, Refusal] = {}

    def set_base(self, capture: Capture) -> None:
        """The capture was just read: its next save builds on this version."""
        with self._lock:
            self._versions[capture.id] = capture.version

    def wait_for(self, capture_id: int) -> None:
        """Block until the last save queued for this capture is written (re-raises its error)."""
        pending = self._pending.get(capture_id)
        if pending is not None:
            pending.result()

    def save(self, capture_id: int, boxes: list[Box]) -> None:
        """Queue a save of `boxes` as the capture's whole box list, with the version check."""
        with self._lock:
            generation = self._generation.get(capture_id, 0)
        self._pending[capture_id] = self.run_write(lambda: self._write(capture_id, boxes, generation))

    def record_label_time(self, capture_id: int, seconds: float) -> None:
        """Queue the active seconds spent on a capture (after the saves queued before it)."""
        self.run_write(lambda: self.store.record_label_time(capture_id, seconds, author=self.author))

    def take_finished(self) -> tuple[dict[int, Capture], dict[int, Refusal]]:
        """What the writes finished since the last call found: per capture, the capture as the
        last save left it, or the refusal of a save."""
        with self._lock:
            saved, self._saved = self._saved, {}
            refused, self._refused = self._refused, {}
        return saved, refused

    def _write(self, capture_id: int, mine: list[Box], generation: int) -> None:
        """One save, on the writer thread."""
        with self._lock:
            if self._generation.get(capture_id, 0) != generation:
                return  # built on a version a refusal replaced: it would overwrite theirs
            base = self._versions[capture_id]
        try:
            saved = self.store.save_boxes(capture_id, mine, author=self.author, base_version=base)
        except StaleVersion:
            theirs, now = self.store.boxes(capture_id), self.store.capture(capture_id)
            with self._lock:
                self._versions[capture_id] = now.version
                self._generation[capture_id] = self._generation.get(capture_id, 0) + 1
                self._refused[capture_id] = Refusal(mine, theirs, now)
            return
        with self._lock:
            self._versions[capture_id] = saved.version
            self._saved[capture_id] = saved
