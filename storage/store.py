"""`Store`: the data directory — SQLite (through sqlite-utils) plus the content-addressed images.

One SQLite connection per thread (`store.db` is this thread's `sqlite_utils.Database`), WAL mode,
foreign keys on, a busy timeout, so several threads and processes can share one directory.
Writes that read-then-write run in `store.transaction()` (BEGIN IMMEDIATE): the read and the
write see the same database, which is what makes the version check of `save_boxes` sound.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import math
import secrets
import sqlite3
import threading
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import sqlite_utils

from storage import filesystems
from storage.clock import utc
from storage.errors import AlreadyExists, StaleVersion, StoreError
from storage.images import ImageFiles, ImageInfo, decode_rgb, probe
from storage.quarters import QUARTERS, pick_quarter, quarter_key
from storage.records import (
    LABEL_ORDERS,
    LABEL_STATES,
    LIGHTING,
    Box,
    Capture,
    CaptureCount,
    Environment,
    HistoryEntry,
    NewCapture,
    QuarterCount,
    Suggestion,
    TechnicianWork,
    box_problem,
)
from storage.schema import migrate

DB_NAME = "doorqual.db"
BUSY_TIMEOUT_S = 30.0
BOX_SOURCES = ("human", "prelabel", "imported")
MAX_NAME = 100
MAX_PARAMS = 500  # bound parameters per query, well under SQLite's limit


class Store:
    """The data directory. Create with `Store.open(dir)`; safe to share between threads."""

    def __init__(self, data_dir: Path):
        self.data_dir = data_dir
        self.db_path = data_dir / DB_NAME
        self.images = ImageFiles(data_dir / "images")
        self._local = threading.local()
        self._connections: list[sqlite3.Connection] = []
        self._lock = threading.Lock()

    @classmethod
    def open(cls, data_dir: str | Path) -> Store:
        """Open (creating the directory and schema when missing) the store at `data_dir`."""
        path = Path(data_dir)
        if path.exists() and not path.is_dir():
            raise StoreError(f"data directory {path} is a file; pass a directory with --data")
        try:
            (path / "images").mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise StoreError(f"cannot create data directory {path}: {error.strerror}") from None
        remote = filesystems.network_filesystem(path)
        if remote:
            raise StoreError(f"data directory {path} is on a network file system ({remote}): SQLite's WAL mode "
                             "needs memory shared on one machine and corrupts or locks over the network; keep it on "
                             "a local disk and run every doorqual process on that machine")
        store = cls(path)
        store.db  # connect and migrate now, so a bad directory fails here
        return store

    # --- connections -------------------------------------------------------------------------

    @property
    def db(self) -> sqlite_utils.Database:
        """This thread's sqlite-utils Database (opened on first use). Only `storage` writes SQL
        against it; other layers call the typed methods, so table and column names stay here."""
        db = getattr(self._local, "db", None)
        if db is None:
            db = self._local.db = sqlite_utils.Database(self._connect())
        return db

    def _connect(self) -> sqlite3.Connection:
        try:
            # Autocommit at the driver level: transactions are explicit (BEGIN IMMEDIATE).
            conn = sqlite3.connect(
                self.db_path, timeout=BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False
            )
            conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
            conn.execute("PRAGMA journal_mode = WAL")
            conn.execute("PRAGMA foreign_keys = ON")
            # WAL + NORMAL: a commit survives a killed process (the OS holds the WAL) and the
            # database is never corrupted; only a power cut can drop the last commits. FULL would
            # fsync per commit and cap label saves at the disk's fsync rate (bench/README.md, bench.storage).
            conn.execute("PRAGMA synchronous = NORMAL")
            migrate(conn)
        except sqlite3.DatabaseError as error:
            raise StoreError(
                f"{self.db_path} is not a usable doorqual database ({error}); "
                "point --data at another directory"
            ) from None
        with self._lock:
            self._connections.append(conn)
        return conn

    @contextlib.contextmanager
    def transaction(self) -> Iterator[sqlite_utils.Database]:
        """A write transaction on this thread's connection (nested calls join the outer one)."""
        db = self.db
        if db.conn.in_transaction:
            with db.atomic():  # a savepoint
                yield db
            return
        db.conn.execute("BEGIN IMMEDIATE")
        try:
            yield db
        except BaseException:
            if db.conn.in_transaction:
                db.conn.execute("ROLLBACK")
            raise
        db.conn.execute("COMMIT")

    def close(self) -> None:
        """Close every thread's connection (the store must not be used afterwards)."""
        with self._lock:
            for conn in self._connections:
                conn.close()
            self._connections.clear()
        self._local = threading.local()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- environments ------------------------------------------------------------------------

    def create_environment(self, name: str, *, seed: int | None = None) -> Environment:
        """A new environment; `seed` (random when None) fixes its quarter split."""
        name = _check_name(name)
        seed = secrets.randbits(31) if seed is None else int(seed)
        try:
            with self.transaction() as db:
                db.execute(
                    "INSERT INTO environments (name, seed, created) VALUES (?, ?, ?)",
                    [name, seed, utc()],
                )
        except sqlite3.IntegrityError:
            raise AlreadyExists(f"environment {name!r} exists already; use it or pick another name") from None
        return self.environment(name)

    def environments(self) -> list[Environment]:
        return [_environment(row) for row in self.db["environments"].rows_where(order_by="id")]

    def environment(self, name_or_id: str | int) -> Environment:
        """The environment called `name_or_id` (or with that id); StoreError when there is none."""
        if isinstance(name_or_id, int):
            rows = list(self.db["environments"].rows_where("id = ?", [name_or_id]))
        else:
            rows = list(self.db["environments"].rows_where("name = ?", [name_or_id]))
        if not rows:
            raise StoreError(
                f"no environment {name_or_id!r}; create it with `doorqual env create NAME` "
                "or list them with `doorqual env list`"
            )
        return _environment(rows[0])

    def set_label_order(self, env_id: int, order: str) -> Environment:
        """Make `order` (one of LABEL_ORDERS) the order the environment's training captures are
        offered in after the test quarter; returns the environment as it now is."""
        if order not in LABEL_ORDERS:
            raise StoreError(f"label order must be one of {', '.join(LABEL_ORDERS)}, got {order!r}")
        env = self.environment(int(env_id))
        with self.transaction() as db:
            db.execute("UPDATE environments SET label_order = ? WHERE id = ?", [order, env.id])
        return self.environment(env.id)

    def capture_count(self, env_id: int) -> CaptureCount:
        """How many captures the environment has, and how many are labelled or skipped."""
        total, labelled, skipped = self.db.execute(
            "SELECT COUNT(*), COALESCE(SUM(state = 'labelled'), 0), COALESCE(SUM(state = 'skipped'), 0)"
            " FROM captures WHERE environment_id = ?", [int(env_id)]).fetchone()
        return CaptureCount(int(env_id), total, labelled, skipped)

    # --- captures ----------------------------------------------------------------------------

    def add_capture(
        self,
        env_id: int,
        data: bytes,
        *,
        robot: str | None = None,
        pose: Sequence[float] | None = None,
        camera_height: float | None = None,
        lighting: str = "unknown",
        captured_at: str | None = None,
    ) -> Capture:
        """Store an image (JPEG/PNG bytes) as a capture of `env_id`; the same bytes again return
        the existing capture. Raises StoreError for an undecodable or oversized image."""
        (result,) = self.add_captures(env_id, [NewCapture(
            data, robot=robot, pose=pose, camera_height=camera_height, lighting=lighting,
            captured_at=captured_at)])
        if isinstance(result, StoreError):
            raise result
        return result

    def add_captures(self, env_id: int, batch: Iterable[NewCapture]) -> list[Capture | StoreError]:
        """`add_capture` for several images at once, in order: the files are fsynced in parallel
        (the disk groups them into one flush) and the rows go in one transaction. Returns, per
        item, its Capture or the StoreError that refused it (the others are still added)."""
        env = self.environment(int(env_id))
        results: list[Capture | StoreError | None] = []
        shas: list[str] = []
        fresh: dict[str, tuple[int, NewCapture, ImageInfo]] = {}  # sha256 -> first new item
        for index, item in enumerate(batch):
            try:
                sha256 = hashlib.sha256(item.data).hexdigest()
                shas.append(sha256)
                existing = self.find_capture(env.id, sha256)
                if existing is None and sha256 not in fresh:
                    _check_metadata(item)
                    fresh[sha256] = (index, item, probe(item.data))  # decoded before any write
                results.append(existing)
            except StoreError as error:
                results.append(error)
        try:
            written = self.images.put_many(
                [(item.data, sha256, info.ext) for sha256, (_, item, info) in fresh.items()])
        except OSError as error:
            raise StoreError(f"cannot write images under {self.images.root}: {error.strerror}; "
                             "free disk space or fix the folder's permissions") from None
        try:
            with self.transaction() as db:
                counts = dict(db.execute(
                    "SELECT quarter, COUNT(*) FROM captures WHERE environment_id = ? "
                    "GROUP BY quarter", [env.id]).fetchall())
                ids = {}
                # In key order: a batch gets the same quarters whatever order it was listed in.
                for sha256, (index, item, info) in sorted(
                        fresh.items(), key=lambda entry: quarter_key(env.seed, entry[0])):
                    existing = self.find_capture(env.id, sha256)  # another process won the race
                    if existing is not None:
                        ids[sha256] = existing.id
                        continue
                    key = quarter_key(env.seed, sha256)
                    quarter = pick_quarter(counts, key)
                    counts[quarter] = counts.get(quarter, 0) + 1
                    pose = _check_pose(item.pose) or (None, None, None)
                    ids[sha256] = db.execute(
                        "INSERT INTO captures (environment_id, sha256, ext, width, height,"
                        " captured_at, robot, pose_x, pose_y, pose_yaw, camera_height, lighting,"
                        " quarter, quarter_key, created)"
                        " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                        [env.id, sha256, info.ext, info.width, info.height, item.captured_at,
                         item.robot, *pose, item.camera_height, item.lighting, quarter, key, utc()],
                    ).lastrowid
                by_sha = {sha256: self.capture(capture_id) for sha256, capture_id in ids.items()}
        except BaseException:
            for sha256 in written:  # no orphan file for a row that never was
                if not self._sha_referenced(sha256):
                    self.images.remove(sha256, fresh[sha256][2].ext)
            raise
        for sha256, (index, _, _) in fresh.items():
            results[index] = by_sha[sha256]
        for index, result in enumerate(results):  # the same bytes twice in one batch
            if result is None:
                results[index] = by_sha[shas[index]]
        return results  # type: ignore[return-value]

    def captures(
        self,
        env_id: int,
        *,
        quarter: int | None = None,
        labelled: bool | None = None,
        state: str | None = None,
    ) -> list[Capture]:
        """Captures of an environment in the order they arrived. `labelled=True` keeps the
        labelled ones, `False` the rest (unlabelled and skipped); `state` picks one state."""
        where, params = ["environment_id = ?"], [int(env_id)]
        if quarter is not None:
            if quarter not in QUARTERS:
                raise StoreError(f"quarter must be 1, 2, 3 or 4, got {quarter!r}")
            where.append("quarter = ?")
            params.append(quarter)
        if labelled is not None:
            where.append("state = 'labelled'" if labelled else "state != 'labelled'")
        if state is not None:
            if state not in LABEL_STATES:
                raise StoreError(f"state must be one of {', '.join(LABEL_STATES)}, got {state!r}")
            where.append("state = ?")
            params.append(state)
        rows = self.db["captures"].rows_where(" AND ".join(where), params, order_by="id")
        return [_capture(row) for row in rows]

    def capture(self, capture_id: int) -> Capture:
        rows = list(self.db["captures"].rows_where("id = ?", [int(capture_id)]))
        if not rows:
            raise StoreError(f"no capture with id {capture_id}; list them with `doorqual env list`")
        return _capture(rows[0])

    def image_path(self, capture_id: int) -> Path:
        capture = self.capture(capture_id)
        return self.images.path(capture.sha256, capture.ext)

    def image(self, capture_id: int) -> np.ndarray:
        """The capture's pixels, RGB uint8 [H, W, 3]."""
        return decode_rgb(self.image_path(capture_id))

    def find_capture(self, env_id: int, sha256: str) -> Capture | None:
        """The environment's capture of the image with this SHA-256, or None."""
        rows = list(self.db["captures"].rows_where(
            "environment_id = ? AND sha256 = ?", [env_id, sha256]))
        return _capture(rows[0]) if rows else None

    def known_hashes(self, env_id: int, sha256s: Iterable[str]) -> set[str]:
        """The SHA-256s among `sha256s` of images the environment already has a capture of."""
        wanted = list(dict.fromkeys(sha256s))
        present: set[str] = set()
        for start in range(0, len(wanted), MAX_PARAMS):
            chunk = wanted[start:start + MAX_PARAMS]
            present.update(row[0] for row in self.db.execute(
                f"SELECT sha256 FROM captures WHERE environment_id = ? AND sha256 IN ({_marks(chunk)})",
                [int(env_id), *chunk]))
        return present

    def newest_capture_id(self, env_id: int) -> int | None:
        """The id of the environment's most recent capture (ids grow as captures arrive), or None
        when it has none."""
        return self.db.execute("SELECT MAX(id) FROM captures WHERE environment_id = ?",
                               [int(env_id)]).fetchone()[0]

    def _sha_referenced(self, sha256: str) -> bool:
        return self.db.execute(
            "SELECT 1 FROM captures WHERE sha256 = ? LIMIT 1", [sha256]).fetchone() is not None

    # --- labels ------------------------------------------------------------------------------

    def save_boxes(
        self, capture_id: int, boxes: Iterable[Box], *, author: str | None, base_version: int
    ) -> Capture:
        """Replace the capture's boxes as a whole (an empty list means "no doors here", which
        counts as labelled). `base_version` is the version the edit started from; if someone
        saved since, StaleVersion is raised and nothing changes. The previous set goes to
        label_history. Returns the capture with its new version."""
        boxes = list(boxes)
        with self.transaction():
            capture = self._check_version(capture_id, base_version)
            for index, box in enumerate(boxes):
                _check_box(box, index, capture)
            self._replace_labels(capture, boxes, "labelled", author)
            # Read back inside the transaction: after COMMIT another save could already have
            # bumped the version, and handing that out as "yours" would hide their edit.
            return self.capture(capture_id)

    def skip(
        self, capture_id: int, *, author: str | None = None, base_version: int | None = None
    ) -> Capture:
        """Mark the capture as not worth labelling (left out of training and evaluation);
        its current boxes go to label_history. With `base_version`, checked like save_boxes."""
        with self.transaction():
            capture = self.capture(capture_id) if base_version is None else self._check_version(
                capture_id, base_version)
            self._replace_labels(capture, [], "skipped", author)
            return self.capture(capture_id)

    def boxes(self, capture_id: int) -> list[Box]:
        rows = self.db["boxes"].rows_where("capture_id = ?", [int(capture_id)], order_by="id")
        return [Box(r["x1"], r["y1"], r["x2"], r["y2"], r["status"], r["source"]) for r in rows]

    def box_counts(self, env_id: int) -> dict[int, int]:
        """{capture id: number of boxes} for the environment's captures that have any box."""
        return dict(self.db.execute(
            "SELECT b.capture_id, COUNT(*) FROM boxes b JOIN captures c ON c.id = b.capture_id"
            " WHERE c.environment_id = ? GROUP BY b.capture_id", [int(env_id)]).fetchall())

    def label_fingerprint(self, env_id: int, quarters: Iterable[int]) -> str:
        """16 hex digits that hash (id, version, state) of every capture in these quarters of the
        environment: any save, skip or new capture there changes it, nothing else does."""
        quarters = list(quarters)
        rows = self.db.execute(
            "SELECT id, version, state FROM captures WHERE environment_id = ?"
            f" AND quarter IN ({_marks(quarters)}) ORDER BY id", [int(env_id), *quarters]).fetchall()
        return hashlib.sha256(json.dumps([list(r) for r in rows]).encode()).hexdigest()[:16]

    def captures_fingerprint(self, capture_ids: Iterable[int]) -> str:
        """`label_fingerprint`'s hash over these captures instead of whole quarters: any save or
        skip of one of them changes it, nothing else does."""
        wanted = sorted({int(i) for i in capture_ids})
        rows = []
        for start in range(0, len(wanted), MAX_PARAMS):
            chunk = wanted[start:start + MAX_PARAMS]
            rows += self.db.execute(f"SELECT id, version, state FROM captures WHERE id IN ({_marks(chunk)})"
                                    " ORDER BY id", chunk).fetchall()
        return hashlib.sha256(json.dumps([list(r) for r in rows]).encode()).hexdigest()[:16]

    def history(self, capture_id: int) -> list[HistoryEntry]:
        """Every box set a save replaced, oldest first."""
        rows = self.db["label_history"].rows_where(
            "capture_id = ?", [int(capture_id)], order_by="id")
        return [
            HistoryEntry(
                capture_id=r["capture_id"], version=r["version"], state=r["state"],
                boxes=[Box(**b) for b in json.loads(r["boxes"])], author=r["author"],
                saved_at=r["saved_at"], replaced_by=r["replaced_by"], replaced_at=r["replaced_at"],
            )
            for r in rows
        ]

    def _check_version(self, capture_id: int, base_version: int) -> Capture:
        capture = self.capture(capture_id)
        if capture.version != base_version:
            raise StaleVersion(
                f"capture {capture_id} was saved by someone else since you loaded it (it is at "
                f"version {capture.version}, your edit started from {base_version}); "
                "reload it and redo the edit"
            )
        return capture

    def _replace_labels(self, capture: Capture, boxes: list[Box], state: str, author: str | None) -> None:
        db, stamp = self.db, utc()
        if capture.version > 0:  # a set that some save put there: keep it for undo and audit
            old = self.boxes(capture.id)
            row = db.execute("SELECT labelled_by, labelled_at FROM captures WHERE id = ?",
                             [capture.id]).fetchone()
            db.execute(
                "INSERT INTO label_history (capture_id, version, state, boxes, author, saved_at,"
                " replaced_by, replaced_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                [capture.id, capture.version, capture.state, json.dumps([_box_dict(b) for b in old]),
                 row[0], row[1], author, stamp],
            )
        db.execute("DELETE FROM boxes WHERE capture_id = ?", [capture.id])
        db.conn.executemany(
            "INSERT INTO boxes (capture_id, x1, y1, x2, y2, status, source, author)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            [(capture.id, float(b.x1), float(b.y1), float(b.x2), float(b.y2), int(b.status),
              b.source, author) for b in boxes],
        )
        db.execute(
            "UPDATE captures SET version = version + 1, state = ?, labelled_by = ?, labelled_at = ?,"
            " first_done_at = COALESCE(first_done_at, ?) WHERE id = ?", [state, author, stamp, stamp, capture.id],
        )

    # --- labelling cost ----------------------------------------------------------------------

    def record_label_time(self, capture_id: int, seconds: float, author: str | None) -> None:
        """Add `seconds` a technician spent on the capture (the UI measures it)."""
        if not isinstance(seconds, (int, float)) or not math.isfinite(seconds) or seconds < 0:
            raise StoreError(f"label time must be a finite number of seconds >= 0, got {seconds!r}")
        self.capture(capture_id)
        with self.transaction() as db:
            db.execute(
                "INSERT INTO label_time (capture_id, author, seconds, recorded) VALUES (?, ?, ?, ?)",
                [int(capture_id), author, float(seconds), utc()],
            )

    def label_hours(self, env_id: int, quarters: Iterable[int] = QUARTERS) -> float:
        """Person-hours spent labelling the given quarters of an environment."""
        quarters = list(quarters)
        if not quarters:
            return 0.0
        marks = ", ".join("?" * len(quarters))
        total = self.db.execute(
            "SELECT COALESCE(SUM(t.seconds), 0) FROM label_time t JOIN captures c"
            f" ON c.id = t.capture_id WHERE c.environment_id = ? AND c.quarter IN ({marks})",
            [int(env_id), *quarters],
        ).fetchone()[0]
        return total / 3600.0

    def capture_label_hours(self, capture_ids: Iterable[int]) -> float:
        """Person-hours spent labelling these captures."""
        wanted = sorted({int(i) for i in capture_ids})
        total = 0.0
        for start in range(0, len(wanted), MAX_PARAMS):
            chunk = wanted[start:start + MAX_PARAMS]
            total += self.db.execute(
                f"SELECT COALESCE(SUM(seconds), 0) FROM label_time WHERE capture_id IN ({_marks(chunk)})",
                chunk).fetchone()[0]
        return total / 3600.0

    def technician_work(self, env_id: int) -> list[TechnicianWork]:
        """One TechnicianWork per author who saved labels or recorded labelling time in the
        environment, by name (saves without an author are nobody's).

        A capture counts as labelled by everyone who ever saved it as labelled. It counts as
        changed by others for an author when, after one of their labelled saves, the first save
        that left different boxes or another state was someone else's; re-saving the same boxes
        changes nothing, and correcting oneself is not a change by others.
        """
        env_id = int(env_id)
        seconds = dict(self.db.execute(
            "SELECT t.author, SUM(t.seconds) FROM label_time t JOIN captures c ON c.id = t.capture_id"
            " WHERE c.environment_id = ? AND t.author IS NOT NULL GROUP BY t.author", [env_id]).fetchall())
        saves = self._label_saves(env_id)
        labelled: dict[str, set[int]] = {}
        changed: dict[str, set[int]] = {}
        for capture_id, versions in saves.items():
            for index, (author, state, boxes) in enumerate(versions):
                if author is None or state != "labelled":
                    continue
                labelled.setdefault(author, set()).add(capture_id)
                later = next((save for save in versions[index + 1:] if save[1:] != (state, boxes)), None)
                if later is not None and later[0] != author:
                    changed.setdefault(author, set()).add(capture_id)
        return [TechnicianWork(author, len(labelled.get(author, ())), float(seconds.get(author, 0.0)),
                               len(changed.get(author, ())))
                for author in sorted(set(seconds) | set(labelled))]

    def _label_saves(self, env_id: int) -> dict[int, list[tuple[str | None, str, tuple]]]:
        """{capture id: [(author, state, boxes), ...]}: every save of the environment's captures,
        oldest first (the sets label_history keeps, then the current one); boxes as a sorted
        tuple of (x1, y1, x2, y2, status), so that equal sets compare equal."""
        found: dict[int, list[tuple[int, str | None, str, tuple]]] = {}
        for capture_id, version, state, boxes, author in self.db.execute(
                "SELECT h.capture_id, h.version, h.state, h.boxes, h.author FROM label_history h"
                " JOIN captures c ON c.id = h.capture_id WHERE c.environment_id = ? ORDER BY h.id", [env_id]):
            drawn = tuple(sorted((b["x1"], b["y1"], b["x2"], b["y2"], int(b["status"])) for b in json.loads(boxes)))
            found.setdefault(capture_id, []).append((version, author, state, drawn))
        current: dict[int, list[tuple]] = {}
        for capture_id, *coords, status in self.db.execute(
                "SELECT b.capture_id, b.x1, b.y1, b.x2, b.y2, b.status FROM boxes b"
                " JOIN captures c ON c.id = b.capture_id WHERE c.environment_id = ?", [env_id]):
            current.setdefault(capture_id, []).append((*coords, int(status)))
        for capture_id, version, state, author in self.db.execute(
                "SELECT id, version, state, labelled_by FROM captures WHERE environment_id = ? AND version > 0",
                [env_id]):
            found.setdefault(capture_id, []).append(
                (version, author, state, tuple(sorted(current.get(capture_id, [])))))
        return {capture_id: [save[1:] for save in sorted(versions, key=lambda save: save[0])]
                for capture_id, versions in found.items()}

    def quarter_counts(self, env_id: int) -> dict[int, QuarterCount]:
        """{quarter: QuarterCount} for quarters 1..4 (empty quarters included)."""
        counts = {q: [0, 0, 0] for q in QUARTERS}
        for quarter, state, n in self.db.execute(
            "SELECT quarter, state, COUNT(*) FROM captures WHERE environment_id = ?"
            " GROUP BY quarter, state", [int(env_id)],
        ):
            counts[quarter][0] += n
            counts[quarter][1] += n if state == "labelled" else 0
            counts[quarter][2] += n if state == "skipped" else 0
        return {q: QuarterCount(q, *c) for q, c in counts.items()}

    # --- pre-labels --------------------------------------------------------------------------

    def save_suggestions(
        self, capture_id: int, suggestions: Iterable[Suggestion], *, model: str | None = None
    ) -> None:
        """Replace the capture's pre-labels with a detector's proposals."""
        suggestions = list(suggestions)
        with self.transaction() as db:
            capture = self.capture(capture_id)
            for index, suggestion in enumerate(suggestions):
                _check_box(suggestion.box, index, capture)
                if not 0.0 <= suggestion.score <= 1.0:
                    raise StoreError(f"suggestion {index}: score must be in 0..1, got {suggestion.score}")
            db.execute("DELETE FROM suggestions WHERE capture_id = ?", [capture.id])
            stamp = utc()
            db.conn.executemany(
                "INSERT INTO suggestions (capture_id, model, x1, y1, x2, y2, status, score, created)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [(capture.id, suggestion.model or model, *map(float, _coords(suggestion.box)),
                  int(suggestion.box.status), float(suggestion.score), stamp)
                 for suggestion in suggestions],
            )

    def suggestions(self, capture_id: int) -> list[Suggestion]:
        """The capture's pre-labels, most confident first."""
        rows = self.db["suggestions"].rows_where(
            "capture_id = ?", [int(capture_id)], order_by="score DESC, id")
        return [
            Suggestion(Box(r["x1"], r["y1"], r["x2"], r["y2"], r["status"], "prelabel"),
                       r["score"], r["model"])
            for r in rows
        ]

    def environment_suggestions(self, env_id: int) -> dict[int, list[Suggestion]]:
        """{capture id: its pre-labels, most confident first} for every capture of the
        environment that has any (one query, where `suggestions` is one per capture)."""
        found: dict[int, list[Suggestion]] = {}
        for r in self.db.execute(
                "SELECT s.capture_id, s.x1, s.y1, s.x2, s.y2, s.status, s.score, s.model FROM suggestions s"
                " JOIN captures c ON c.id = s.capture_id WHERE c.environment_id = ?"
                " ORDER BY s.capture_id, s.score DESC, s.id", [int(env_id)]):
            found.setdefault(r[0], []).append(
                Suggestion(Box(r[1], r[2], r[3], r[4], r[5], "prelabel"), r[6], r[7]))
        return found

    def prelabelled_captures(self, env_id: int) -> set[int]:
        """Ids of the environment's captures some detector has pre-labelled (`mark_prelabelled`),
        whether or not it proposed anything there."""
        return {row[0] for row in self.db.execute(
            "SELECT DISTINCT p.capture_id FROM prelabelled p JOIN captures c ON c.id = p.capture_id"
            " WHERE c.environment_id = ?", [int(env_id)])}

    def mark_prelabelled(self, capture_id: int, model: str) -> None:
        """Record that detector `model` (its suggestions' model label) has looked at the capture,
        whether or not it proposed anything, so it is not offered to that model again."""
        with self.transaction() as db:
            self.capture(capture_id)
            db.execute("INSERT OR REPLACE INTO prelabelled (capture_id, model, created) VALUES (?, ?, ?)",
                       [int(capture_id), model, utc()])

    def captures_to_prelabel(self, env_id: int, model: str) -> list[Capture]:
        """The environment's unlabelled captures that `model` has not pre-labelled, in arrival order."""
        rows = self.db["captures"].rows_where(
            "environment_id = ? AND state = 'unlabelled' AND " + _NOT_PRELABELLED,
            [int(env_id), model], order_by="id")
        return [_capture(row) for row in rows]

    def count_to_prelabel(self, env_id: int, model: str) -> int:
        """How many captures `captures_to_prelabel(env_id, model)` would return."""
        return self.db.execute(
            "SELECT COUNT(*) FROM captures WHERE environment_id = ? AND state = 'unlabelled' AND "
            + _NOT_PRELABELLED, [int(env_id), model]).fetchone()[0]

    # --- settings ----------------------------------------------------------------------------

    def setting(self, key: str, default: Any = None) -> Any:
        """The JSON value stored under `key`, or `default` when nothing is."""
        row = self.db.execute("SELECT value FROM settings WHERE key = ?", [key]).fetchone()
        return default if row is None else json.loads(row[0])

    def set_setting(self, key: str, value: Any) -> None:
        """Store `value` (anything JSON can hold) under `key`, replacing what was there."""
        try:
            text = json.dumps(value, sort_keys=True)
        except (TypeError, ValueError) as error:
            raise StoreError(f"setting {key!r} must be JSON-able ({error})") from None
        with self.transaction() as db:
            db.execute("INSERT INTO settings (key, value) VALUES (?, ?)"
                       " ON CONFLICT (key) DO UPDATE SET value = excluded.value", [key, text])


# Keeps the `captures` rows that the model bound to its `?` has not pre-labelled.
_NOT_PRELABELLED = ("NOT EXISTS (SELECT 1 FROM prelabelled p WHERE p.capture_id = captures.id"
                    " AND p.model = ?)")


def _marks(values: Sequence[object]) -> str:
    """`?, ?, ?` for an IN list of `values`."""
    return ", ".join("?" * len(values))


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not name.strip():
        raise StoreError("an environment needs a non-empty name, e.g. `lab-floor-1`")
    name = name.strip()
    if len(name) > MAX_NAME or any(not ch.isprintable() for ch in name):
        raise StoreError(f"environment names are at most {MAX_NAME} printable characters")
    return name


def _check_metadata(item: NewCapture) -> None:
    if item.lighting not in LIGHTING:
        raise StoreError(f"lighting must be one of {', '.join(LIGHTING)}, got {item.lighting!r}")
    _check_pose(item.pose)
    height = item.camera_height
    if height is not None and (isinstance(height, bool) or not isinstance(height, (int, float))
                               or not math.isfinite(height)):
        raise StoreError(f"camera height must be a finite number of metres, got {height!r}")
    for name in ("robot", "captured_at"):
        if not isinstance(getattr(item, name), (str, type(None))):
            raise StoreError(f"{name} must be text, got {getattr(item, name)!r}")


def _check_pose(pose: Sequence[float] | None) -> tuple[float, float, float] | None:
    if pose is None:
        return None
    try:
        values = tuple(float(v) for v in pose)
    except (TypeError, ValueError):
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise StoreError(f"pose must be three finite numbers (x, y, yaw), got {pose!r}")
    return values  # type: ignore[return-value]


def _check_box(box: Box, index: int, capture: Capture) -> None:
    if not isinstance(box, Box):
        raise StoreError(f"capture {capture.id}, box {index}: expected a Box, got {type(box).__name__}")
    if box.source not in BOX_SOURCES:
        raise StoreError(f"capture {capture.id}, box {index}: source must be one of {BOX_SOURCES}")
    problem = box_problem(box, capture.width, capture.height)
    if problem:
        raise StoreError(f"capture {capture.id}, box {index} {problem}")


def _coords(box: Box) -> tuple[float, float, float, float]:
    return (box.x1, box.y1, box.x2, box.y2)


def _box_dict(box: Box) -> dict:
    return {"x1": box.x1, "y1": box.y1, "x2": box.x2, "y2": box.y2,
            "status": int(box.status), "source": box.source}


def _environment(row: dict) -> Environment:
    return Environment(row["id"], row["name"], row["seed"], row["created"], row["label_order"])


def _capture(row: dict) -> Capture:
    pose = None if row["pose_x"] is None else (row["pose_x"], row["pose_y"], row["pose_yaw"])
    return Capture(
        id=row["id"], environment_id=row["environment_id"], sha256=row["sha256"], ext=row["ext"],
        width=row["width"], height=row["height"], quarter=row["quarter"], state=row["state"],
        version=row["version"], captured_at=row["captured_at"], robot=row["robot"], pose=pose,
        camera_height=row["camera_height"], lighting=row["lighting"], created=row["created"],
        first_done_at=row["first_done_at"],
    )
