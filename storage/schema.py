"""The SQLite schema as a list of forward migrations; `PRAGMA user_version` counts those applied.

A later part that needs a column or a table appends a migration to `MIGRATIONS`; an applied
migration is never edited (databases in the field already ran it).
"""
from __future__ import annotations

import sqlite3

from storage.errors import StoreError

# Migration 1: environments, captures and their labels, labelling time, models, evaluations, jobs,
# robot tokens, users and pre-label suggestions.
SCHEMA_1 = """
CREATE TABLE environments (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    seed INTEGER NOT NULL,                -- drives the quarter split
    created TEXT NOT NULL
);

CREATE TABLE captures (
    id INTEGER PRIMARY KEY,
    environment_id INTEGER NOT NULL REFERENCES environments(id) ON DELETE CASCADE,
    sha256 TEXT NOT NULL,                 -- of the image bytes: the file images/ab/abcd....ext
    ext TEXT NOT NULL CHECK (ext IN ('jpg', 'png')),
    width INTEGER NOT NULL CHECK (width > 0),
    height INTEGER NOT NULL CHECK (height > 0),
    captured_at TEXT,
    robot TEXT,
    pose_x REAL, pose_y REAL, pose_yaw REAL,
    camera_height REAL,
    lighting TEXT NOT NULL DEFAULT 'unknown' CHECK (lighting IN ('day', 'night', 'unknown')),
    quarter INTEGER NOT NULL CHECK (quarter BETWEEN 1 AND 4),
    quarter_key TEXT NOT NULL,            -- seeded hash of sha256: the split's permutation
    state TEXT NOT NULL DEFAULT 'unlabelled'
        CHECK (state IN ('unlabelled', 'labelled', 'skipped')),
    version INTEGER NOT NULL DEFAULT 0,
    labelled_by TEXT,
    labelled_at TEXT,
    created TEXT NOT NULL,
    UNIQUE (environment_id, sha256)
);
CREATE INDEX captures_by_quarter ON captures (environment_id, quarter, state);
CREATE INDEX captures_by_sha256 ON captures (sha256);

CREATE TABLE boxes (
    id INTEGER PRIMARY KEY,
    capture_id INTEGER NOT NULL REFERENCES captures(id) ON DELETE CASCADE,
    x1 REAL NOT NULL, y1 REAL NOT NULL, x2 REAL NOT NULL, y2 REAL NOT NULL,
    status INTEGER NOT NULL CHECK (status IN (0, 1)),
    source TEXT NOT NULL DEFAULT 'human' CHECK (source IN ('human', 'prelabel', 'imported')),
    author TEXT,
    CHECK (x1 < x2 AND y1 < y2)
);
CREATE INDEX boxes_by_capture ON boxes (capture_id);

CREATE TABLE label_history (
    id INTEGER PRIMARY KEY,
    capture_id INTEGER NOT NULL REFERENCES captures(id) ON DELETE CASCADE,
    version INTEGER NOT NULL,             -- the capture's version while this set was current
    state TEXT NOT NULL,
    boxes TEXT NOT NULL,                  -- JSON list of {x1, y1, x2, y2, status, source}
    author TEXT,                          -- who saved this set
    saved_at TEXT,
    replaced_by TEXT,
    replaced_at TEXT NOT NULL
);
CREATE INDEX label_history_by_capture ON label_history (capture_id, version);

CREATE TABLE label_time (
    id INTEGER PRIMARY KEY,
    capture_id INTEGER NOT NULL REFERENCES captures(id) ON DELETE CASCADE,
    author TEXT,
    seconds REAL NOT NULL CHECK (seconds >= 0),
    recorded TEXT NOT NULL
);
CREATE INDEX label_time_by_capture ON label_time (capture_id);

CREATE TABLE models (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL CHECK (kind IN ('general', 'qualified')),
    environment_id INTEGER REFERENCES environments(id) ON DELETE SET NULL,
    fraction INTEGER CHECK (fraction IN (25, 50, 75, 100)),
    parent_id INTEGER REFERENCES models(id) ON DELETE SET NULL,
    name TEXT,
    path TEXT NOT NULL,                   -- checkpoint, relative to the data directory
    sha256 TEXT,
    recipe TEXT,                          -- JSON
    created TEXT NOT NULL
);

CREATE TABLE evaluations (
    id INTEGER PRIMARY KEY,
    model_id INTEGER NOT NULL REFERENCES models(id) ON DELETE CASCADE,
    environment_id INTEGER REFERENCES environments(id) ON DELETE CASCADE,
    split TEXT NOT NULL,                  -- the test split, e.g. 'quarter4'
    mode TEXT NOT NULL CHECK (mode IN ('paper', 'standard')),
    ap_closed REAL, ap_open REAL,
    tp INTEGER, fp INTEGER, bfd INTEGER, gt INTEGER,
    tp_pct REAL, fp_pct REAL, bfd_pct REAL,
    thresholds TEXT,                      -- JSON: iou, rho_c
    sweep TEXT,                           -- JSON: the confidence sweep
    result TEXT,                          -- JSON: the whole evaluation document
    stale INTEGER NOT NULL DEFAULT 0,
    created TEXT NOT NULL
);

CREATE TABLE jobs (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL,
    payload TEXT NOT NULL DEFAULT '{}',   -- JSON
    state TEXT NOT NULL DEFAULT 'queued'
        CHECK (state IN ('queued', 'running', 'done', 'failed', 'cancelled')),
    progress REAL NOT NULL DEFAULT 0,
    epoch INTEGER, epochs INTEGER, loss REAL, eta_s REAL,
    heartbeat TEXT,
    attempts INTEGER NOT NULL DEFAULT 0,
    error TEXT,
    worker TEXT,
    result TEXT,                          -- JSON
    stale INTEGER NOT NULL DEFAULT 0,
    created TEXT NOT NULL,
    started TEXT,
    finished TEXT
);
CREATE INDEX jobs_by_state ON jobs (state, id);

CREATE TABLE tokens (
    id INTEGER PRIMARY KEY,
    robot TEXT NOT NULL,
    salt TEXT NOT NULL,
    hash TEXT NOT NULL,                   -- salted hash only, never the token
    created TEXT NOT NULL,
    last_used TEXT,
    revoked INTEGER NOT NULL DEFAULT 0
);

CREATE TABLE users (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    salt TEXT NOT NULL,
    hash TEXT NOT NULL,                   -- salted hash only, never the password
    created TEXT NOT NULL,
    last_login TEXT
);

CREATE TABLE suggestions (
    id INTEGER PRIMARY KEY,
    capture_id INTEGER NOT NULL REFERENCES captures(id) ON DELETE CASCADE,
    model TEXT,                           -- which detector proposed it (name or checkpoint sha256)
    x1 REAL NOT NULL, y1 REAL NOT NULL, x2 REAL NOT NULL, y2 REAL NOT NULL,
    status INTEGER NOT NULL CHECK (status IN (0, 1)),
    score REAL NOT NULL,
    created TEXT NOT NULL
);
CREATE INDEX suggestions_by_capture ON suggestions (capture_id);
"""

# Migration 2, for the server: which environments a robot token may write to, technicians'
# sessions (cookie hashes only) and recent login attempts for rate limiting.
SCHEMA_2_ACCOUNTS = """
CREATE TABLE token_environments (
    token_id INTEGER NOT NULL REFERENCES tokens(id) ON DELETE CASCADE,
    environment_id INTEGER NOT NULL REFERENCES environments(id) ON DELETE CASCADE,
    PRIMARY KEY (token_id, environment_id)
);

CREATE TABLE sessions (
    id INTEGER PRIMARY KEY,
    user_id INTEGER NOT NULL REFERENCES users(id) ON DELETE CASCADE,
    hash TEXT NOT NULL UNIQUE,            -- SHA-256 of the cookie value, never the value
    created REAL NOT NULL,                -- unix seconds
    expires REAL NOT NULL
);

CREATE TABLE login_attempts (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    remote TEXT,
    at REAL NOT NULL,                     -- unix seconds
    ok INTEGER NOT NULL
);
CREATE INDEX login_attempts_by_name ON login_attempts (name, at);
CREATE INDEX login_attempts_by_remote ON login_attempts (remote, at);
"""

# Migration 3, for the worker: what the triggers need to keep one live job per purpose
# (`key`, unique among queued/running jobs), to debounce re-runs (`run_after`) and to order the
# queue (`priority`); which labels a model or evaluation was made from (`fingerprint`, a hash of
# the captures' ids, versions and states), so an edit can mark them stale; the job that made a
# model or evaluation (one row per job, whatever crashed); which captures a model has pre-labelled
# (an image where it found nothing has no suggestion rows); the worker's settings as JSON.
SCHEMA_3_WORKER = """
ALTER TABLE jobs ADD COLUMN key TEXT;
ALTER TABLE jobs ADD COLUMN run_after TEXT;
ALTER TABLE jobs ADD COLUMN priority INTEGER NOT NULL DEFAULT 0;
CREATE UNIQUE INDEX jobs_live_key ON jobs (key) WHERE key IS NOT NULL AND state IN ('queued', 'running');
CREATE INDEX jobs_by_key ON jobs (key, id);
CREATE INDEX jobs_claim_order ON jobs (state, priority, id);

ALTER TABLE models ADD COLUMN fingerprint TEXT;
ALTER TABLE models ADD COLUMN label_hours REAL;
ALTER TABLE models ADD COLUMN stale INTEGER NOT NULL DEFAULT 0;
ALTER TABLE models ADD COLUMN job_id INTEGER REFERENCES jobs(id) ON DELETE SET NULL;
CREATE UNIQUE INDEX models_by_job ON models (job_id) WHERE job_id IS NOT NULL;
CREATE INDEX models_by_environment ON models (environment_id, fraction, id);

ALTER TABLE evaluations ADD COLUMN fingerprint TEXT;
ALTER TABLE evaluations ADD COLUMN job_id INTEGER REFERENCES jobs(id) ON DELETE SET NULL;
CREATE UNIQUE INDEX evaluations_by_job ON evaluations (job_id, mode) WHERE job_id IS NOT NULL;
CREATE INDEX evaluations_by_model ON evaluations (model_id, environment_id, split, mode, id);

CREATE TABLE prelabelled (
    capture_id INTEGER NOT NULL REFERENCES captures(id) ON DELETE CASCADE,
    model TEXT NOT NULL,                  -- the suggestions' model label
    created TEXT NOT NULL,
    PRIMARY KEY (capture_id, model)
);

CREATE TABLE settings (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL                   -- JSON
);
"""

# Migration 4, for the active labelling order: the order each environment's training captures
# are offered in (`label_order`); when each capture was first labelled or skipped
# (`first_done_at`, kept through later edits: the order the building was labelled in, by which
# the active order's rows pick their training captures; filled from the label history here);
# and, on models, the order whose captures a model was trained on, with QD15's training fraction
# allowed. SQLite cannot change a CHECK in place, so `models` is rebuilt the way SQLite documents
# it (migrate() runs with foreign keys off, so dropping the old table deletes nothing that refers
# to it, and checks every reference before it commits).
SCHEMA_4_ACTIVE_ORDER = """
ALTER TABLE environments ADD COLUMN label_order TEXT NOT NULL DEFAULT 'protocol'
    CHECK (label_order IN ('protocol', 'active'));

ALTER TABLE captures ADD COLUMN first_done_at TEXT;
UPDATE captures SET first_done_at = COALESCE(
    (SELECT h.saved_at FROM label_history h WHERE h.capture_id = captures.id ORDER BY h.version, h.id LIMIT 1),
    labelled_at, created)
    WHERE version > 0;
CREATE INDEX captures_by_first_done ON captures (environment_id, first_done_at);

CREATE TABLE models_4 (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL CHECK (kind IN ('general', 'qualified')),
    environment_id INTEGER REFERENCES environments(id) ON DELETE SET NULL,
    fraction INTEGER CHECK (fraction IN (15, 25, 50, 75, 100)),
    parent_id INTEGER REFERENCES models(id) ON DELETE SET NULL,
    name TEXT,
    path TEXT NOT NULL,                   -- checkpoint, relative to the data directory
    sha256 TEXT,
    recipe TEXT,                          -- JSON
    created TEXT NOT NULL,
    fingerprint TEXT,
    label_hours REAL,
    stale INTEGER NOT NULL DEFAULT 0,
    job_id INTEGER REFERENCES jobs(id) ON DELETE SET NULL,
    label_order TEXT NOT NULL DEFAULT 'protocol' CHECK (label_order IN ('protocol', 'active'))
);
INSERT INTO models_4 (id, kind, environment_id, fraction, parent_id, name, path, sha256, recipe, created,
                      fingerprint, label_hours, stale, job_id)
    SELECT id, kind, environment_id, fraction, parent_id, name, path, sha256, recipe, created,
           fingerprint, label_hours, stale, job_id FROM models;
DROP TABLE models;
ALTER TABLE models_4 RENAME TO models;
CREATE UNIQUE INDEX models_by_job ON models (job_id) WHERE job_id IS NOT NULL;
CREATE INDEX models_by_environment ON models (environment_id, fraction, id);
"""

# Assist models (fine-tuned on every capture labelled so far, for suggestions only) are a third
# kind of model row, and a model records how many labelled images it trained on.
SCHEMA_5_ASSIST = """
CREATE TABLE models_5 (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL CHECK (kind IN ('general', 'qualified', 'assist')),
    environment_id INTEGER REFERENCES environments(id) ON DELETE SET NULL,
    fraction INTEGER CHECK (fraction IN (15, 25, 50, 75, 100)),
    parent_id INTEGER REFERENCES models(id) ON DELETE SET NULL,
    name TEXT,
    path TEXT NOT NULL,                   -- checkpoint, relative to the data directory
    sha256 TEXT,
    recipe TEXT,                          -- JSON
    created TEXT NOT NULL,
    fingerprint TEXT,
    label_hours REAL,
    stale INTEGER NOT NULL DEFAULT 0,
    job_id INTEGER REFERENCES jobs(id) ON DELETE SET NULL,
    label_order TEXT NOT NULL DEFAULT 'protocol' CHECK (label_order IN ('protocol', 'active')),
    train_images INTEGER
);
INSERT INTO models_5 (id, kind, environment_id, fraction, parent_id, name, path, sha256, recipe, created,
                      fingerprint, label_hours, stale, job_id, label_order)
    SELECT id, kind, environment_id, fraction, parent_id, name, path, sha256, recipe, created,
           fingerprint, label_hours, stale, job_id, label_order FROM models;
DROP TABLE models;
ALTER TABLE models_5 RENAME TO models;
CREATE UNIQUE INDEX models_by_job ON models (job_id) WHERE job_id IS NOT NULL;
CREATE INDEX models_by_environment ON models (environment_id, fraction, id);
"""

# Append only. Each entry is a script run in one transaction; its index + 1 is the user_version.
MIGRATIONS: list[str] = [SCHEMA_1, SCHEMA_2_ACCOUNTS, SCHEMA_3_WORKER, SCHEMA_4_ACTIVE_ORDER, SCHEMA_5_ASSIST]


def migrate(conn: sqlite3.Connection) -> int:
    """Bring the database up to the latest schema; returns the resulting user_version.

    Runs under BEGIN IMMEDIATE so two processes opening a fresh directory don't both migrate.
    `conn` must be in autocommit mode (isolation_level None).
    """
    if conn.execute("PRAGMA user_version").fetchone()[0] == len(MIGRATIONS):
        return len(MIGRATIONS)  # the common case: no write lock for every new connection
    # A table rebuilt (the only way to change a CHECK) is dropped and replaced: with foreign keys
    # on, the drop would delete every row that refers to it. Off for the migration (it can only
    # change outside a transaction), the references are checked before COMMIT instead.
    foreign_keys = conn.execute("PRAGMA foreign_keys").fetchone()[0]
    conn.execute("PRAGMA foreign_keys = OFF")
    try:
        conn.execute("BEGIN IMMEDIATE")
        try:
            current = conn.execute("PRAGMA user_version").fetchone()[0]
            if current > len(MIGRATIONS):
                raise StoreError(
                    f"the database has schema version {current}, newer than this doorqual "
                    f"({len(MIGRATIONS)}); upgrade doorqual"
                )
            for number, script in enumerate(MIGRATIONS[current:], start=current + 1):
                # executescript would COMMIT first; run the statements one by one inside ours.
                for statement in _statements(script):
                    conn.execute(statement)
                conn.execute(f"PRAGMA user_version = {number}")
            broken = conn.execute("PRAGMA foreign_key_check").fetchall()
            if broken:
                raise StoreError(f"migrating the database would break {len(broken)} reference(s) between its rows "
                                 f"(the first: table {broken[0][0]}, row {broken[0][1]}); nothing was changed")
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
    finally:
        conn.execute(f"PRAGMA foreign_keys = {'ON' if foreign_keys else 'OFF'}")
    return len(MIGRATIONS)


def _statements(script: str) -> list[str]:
    """Split a migration script into complete statements (sqlite3.complete_statement decides)."""
    statements, pending = [], ""
    for line in script.splitlines(keepends=True):
        pending += line
        if sqlite3.complete_statement(pending):
            statements.append(pending.strip())
            pending = ""
    if pending.strip():
        statements.append(pending.strip())
    return statements
