"""`Results`: the `models` and `evaluations` rows the worker writes and reports read.

A model row is a checkpoint file (path relative to the data directory when it lies inside it)
with what made it: kind (general / qualified), environment, training fraction (15/25/50/75/100)
and the label order that picked its training captures, parent, recipe, the `fingerprint` of the
labels it was trained on and their labelling cost.
An evaluation row is one model on one environment's test split in one mode (`paper` /
`standard`): AP per status, TP/FP/BFD at rho_c (counts and % of GT), the rho_c sweep and the
fingerprint of the test labels. Both carry the job that made them (one row per job, whatever
crashed in between) and a `stale` flag, set when the labels they were made from changed.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from storage.errors import StoreError
from storage.clock import utc
from storage.records import LABEL_ORDERS
from vocabulary import FRACTIONS, MODES, PROTOCOL  # noqa: F401  (re-exported: the API and CLI take MODES from here)

MODEL_KINDS = ("general", "qualified", "assist")
# An assist model's name in the table of models (it is never a row of the qualification table).
ASSIST_NAME = "assist"


@dataclass(frozen=True)
class ModelRecord:
    id: int
    kind: str
    environment_id: int | None
    fraction: int | None
    parent_id: int | None
    name: str | None
    path: str
    sha256: str | None
    recipe: dict[str, Any] | None
    created: str
    fingerprint: str | None
    label_hours: float | None
    stale: bool
    job_id: int | None
    # The order that picked its training captures (one of LABEL_ORDERS): the quarters of the
    # protocol, or the first captures labelled in the active order.
    label_order: str = PROTOCOL
    train_images: int | None = None  # the labelled images it was trained on (None: not recorded)

    @property
    def row_name(self) -> str:
        """The table's row name: GD, QD15, QD25, QD50, QD75, QD100; an assist model's is
        "assist", which no table has."""
        if self.kind == "assist":
            return ASSIST_NAME
        return "GD" if self.kind == "general" else f"QD{self.fraction}"

    @property
    def label(self) -> str:
        """How suggestions name the model that made them: row name and checkpoint hash."""
        return f"{self.name or self.row_name}@{(self.sha256 or '')[:12]}"


def is_assist_label(label: str | None) -> bool:
    """Whether suggestions named `label` (ModelRecord.label) came from an assist model."""
    return label is not None and label.split("@", 1)[0] == ASSIST_NAME


@dataclass(frozen=True)
class EvaluationRecord:
    id: int
    model_id: int
    environment_id: int | None
    split: str
    mode: str
    ap_closed: float | None
    ap_open: float | None
    tp: int | None
    fp: int | None
    bfd: int | None
    gt: int | None
    tp_pct: float | None
    fp_pct: float | None
    bfd_pct: float | None
    thresholds: dict[str, Any] | None
    sweep: list[dict[str, Any]] | None
    result: dict[str, Any] | None
    stale: bool
    created: str
    fingerprint: str | None
    job_id: int | None

    @property
    def ap(self) -> dict[str, float | None]:
        return {"closed": self.ap_closed, "open": self.ap_open}


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


class Results:
    def __init__(self, store):
        self.store = store

    # --- models -----------------------------------------------------------------------------

    def add_model(self, kind: str, path: str | Path, *, environment_id: int | None = None,
                  fraction: int | None = None, parent_id: int | None = None, name: str | None = None,
                  sha256: str | None = None, recipe: dict[str, Any] | None = None,
                  fingerprint: str | None = None, label_hours: float | None = None,
                  job_id: int | None = None, label_order: str = PROTOCOL,
                  train_images: int | None = None) -> ModelRecord:
        """Record a checkpoint file (it must exist; its sha256 is computed when not given)."""
        if kind not in MODEL_KINDS:
            raise StoreError(f"model kind must be one of {', '.join(MODEL_KINDS)}, got {kind!r}")
        if fraction is not None and fraction not in FRACTIONS:
            raise StoreError(f"training fraction must be one of {FRACTIONS}, got {fraction!r}")
        if label_order not in LABEL_ORDERS:
            raise StoreError(f"label order must be one of {', '.join(LABEL_ORDERS)}, got {label_order!r}")
        absolute = self.resolve(path)
        if not absolute.is_file():
            raise StoreError(f"checkpoint {absolute} does not exist; train or copy it first")
        with self.store.transaction() as db:
            cursor = db.execute(
                "INSERT INTO models (kind, environment_id, fraction, parent_id, name, path, sha256,"
                " recipe, created, fingerprint, label_hours, job_id, label_order, train_images)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [kind, environment_id, fraction, parent_id, name, self._relative(absolute),
                 sha256 or file_sha256(absolute), None if recipe is None else json.dumps(recipe),
                 utc(), fingerprint, label_hours, job_id, label_order, train_images])
            model_id = cursor.lastrowid
        return self.model(model_id)

    def general_model(self, path: str | Path, *, name: str | None = None) -> ModelRecord:
        """The row of a general detector checkpoint, recorded on first use (by its sha256)."""
        absolute = self.resolve(path)
        if not absolute.is_file():
            raise StoreError(f"general detector {absolute} does not exist")
        sha256 = file_sha256(absolute)
        with self.store.transaction() as db:
            row = db.execute("SELECT id FROM models WHERE kind = 'general' AND sha256 = ?"
                             " ORDER BY id LIMIT 1", [sha256]).fetchone()
            if row is not None:
                return self.model(row[0])
            return self.add_model("general", absolute, name=name or "GD", sha256=sha256)

    def model(self, model_id: int) -> ModelRecord:
        return _model(self._row("models", model_id, "model"))

    def models(self, *, environment_id: int | None = None, kind: str | None = None,
               fraction: int | None = None, label_order: str | None = None,
               fresh_only: bool = False) -> list[ModelRecord]:
        """Model rows, oldest first."""
        rows = self._rows("models", {"environment_id": environment_id, "kind": kind, "fraction": fraction,
                                     "label_order": label_order}, fresh_only)
        return [_model(row) for row in rows]

    def current_model(self, environment_id: int, fraction: int) -> ModelRecord | None:
        """The newest fresh qualified model of an environment at a training fraction."""
        found = self.models(environment_id=environment_id, kind="qualified", fraction=fraction,
                            fresh_only=True)
        return found[-1] if found else None

    def assist_model(self, environment_id: int, parent_id: int | None = None) -> ModelRecord | None:
        """The environment's newest fresh assist model (fine-tuned from `parent_id` when given)."""
        found = [m for m in self.models(environment_id=environment_id, kind="assist", fresh_only=True)
                 if parent_id is None or m.parent_id == parent_id]
        return found[-1] if found else None

    def deployed_model(self, environment_id: int, parent_id: int | None = None) -> ModelRecord | None:
        """The model to deploy for an environment: its fresh qualified model trained on the most
        data (QD100, else QD75, ...), only among those fine-tuned from `parent_id` when given."""
        for fraction in sorted(FRACTIONS, reverse=True):
            model = self.current_model(environment_id, fraction)
            if model is not None and (parent_id is None or model.parent_id == parent_id):
                return model
        return None

    def _row(self, table: str, row_id: int, what: str) -> dict[str, Any]:
        rows = list(self.store.db[table].rows_where("id = ?", [int(row_id)]))
        if not rows:
            raise StoreError(f"no {what} with id {row_id}")
        return rows[0]

    def _rows(self, table: str, equal: dict[str, Any], fresh_only: bool):
        """Rows of `table` whose columns equal the non-None values of `equal`, oldest first."""
        clauses = [f"{column} = ?" for column, value in equal.items() if value is not None]
        params = [value for value in equal.values() if value is not None]
        if fresh_only:
            clauses.append("stale = 0")
        return self.store.db[table].rows_where(" AND ".join(clauses) or None, params, order_by="id")

    def resolve(self, path: str | Path) -> Path:
        """A stored model path as a file path (relative ones are inside the data directory)."""
        path = Path(path)
        return path if path.is_absolute() else self.store.data_dir / path

    def _relative(self, absolute: Path) -> str:
        try:
            return str(absolute.resolve().relative_to(self.store.data_dir.resolve()))
        except ValueError:
            return str(absolute.resolve())

    # --- evaluations ------------------------------------------------------------------------

    def add_evaluation(self, model_id: int, environment_id: int, split: str, scores: dict[str, Any], *,
                       sweep: list[dict[str, Any]] | None = None, fingerprint: str | None = None,
                       job_id: int | None = None) -> EvaluationRecord:
        """Record one mode's scores as `models.metrics.evaluate` returns them ("mode", "ap",
        "tp", "fp", "bfd", "gt", "tp_pct", ..., "iou", "rho_c")."""
        mode = scores.get("mode")
        if mode not in MODES:
            raise StoreError(f"evaluation mode must be one of {', '.join(MODES)}, got {mode!r}")
        self.model(model_id)
        ap = scores.get("ap") or {}
        with self.store.transaction() as db:
            cursor = db.execute(
                "INSERT INTO evaluations (model_id, environment_id, split, mode, ap_closed, ap_open,"
                " tp, fp, bfd, gt, tp_pct, fp_pct, bfd_pct, thresholds, sweep, result, created,"
                " fingerprint, job_id) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [int(model_id), int(environment_id), split, mode, ap.get("closed"), ap.get("open"),
                 scores.get("tp"), scores.get("fp"), scores.get("bfd"), scores.get("gt"),
                 scores.get("tp_pct"), scores.get("fp_pct"), scores.get("bfd_pct"),
                 json.dumps({"iou": scores.get("iou"), "rho_c": scores.get("rho_c")}),
                 None if sweep is None else json.dumps(sweep), json.dumps(scores, default=float),
                 utc(), fingerprint, job_id])
            evaluation_id = cursor.lastrowid
        return self.evaluation(evaluation_id)

    def evaluation(self, evaluation_id: int) -> EvaluationRecord:
        return _evaluation(self._row("evaluations", evaluation_id, "evaluation"))

    def evaluations(self, *, environment_id: int | None = None, model_id: int | None = None,
                    mode: str | None = None, split: str | None = None,
                    fresh_only: bool = False) -> list[EvaluationRecord]:
        """Evaluation rows, oldest first."""
        rows = self._rows("evaluations", {"environment_id": environment_id, "model_id": model_id,
                                          "mode": mode, "split": split}, fresh_only)
        return [_evaluation(row) for row in rows]

    def latest_evaluation(self, model_id: int, environment_id: int, split: str,
                          mode: str = "paper") -> EvaluationRecord | None:
        found = self.evaluations(environment_id=environment_id, model_id=model_id, mode=mode, split=split)
        return found[-1] if found else None

    # --- staleness --------------------------------------------------------------------------

    def mark_model_stale(self, model_id: int) -> None:
        """The model's training labels changed: it and its evaluations are stale."""
        with self.store.transaction() as db:
            db.execute("UPDATE models SET stale = 1 WHERE id = ?", [int(model_id)])
            db.execute("UPDATE evaluations SET stale = 1 WHERE model_id = ?", [int(model_id)])

    def mark_evaluation_stale(self, evaluation_id: int) -> None:
        with self.store.transaction() as db:
            db.execute("UPDATE evaluations SET stale = 1 WHERE id = ?", [int(evaluation_id)])


def _loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _model(row: dict) -> ModelRecord:
    return ModelRecord(
        id=row["id"], kind=row["kind"], environment_id=row["environment_id"], fraction=row["fraction"],
        parent_id=row["parent_id"], name=row["name"], path=row["path"], sha256=row["sha256"],
        recipe=_loads(row["recipe"]), created=row["created"], fingerprint=row["fingerprint"],
        label_hours=row["label_hours"], stale=bool(row["stale"]), job_id=row["job_id"],
        label_order=row["label_order"], train_images=row["train_images"],
    )


def _evaluation(row: dict) -> EvaluationRecord:
    return EvaluationRecord(
        id=row["id"], model_id=row["model_id"], environment_id=row["environment_id"], split=row["split"],
        mode=row["mode"], ap_closed=row["ap_closed"], ap_open=row["ap_open"], tp=row["tp"], fp=row["fp"],
        bfd=row["bfd"], gt=row["gt"], tp_pct=row["tp_pct"], fp_pct=row["fp_pct"], bfd_pct=row["bfd_pct"],
        thresholds=_loads(row["thresholds"]), sweep=_loads(row["sweep"]), result=_loads(row["result"]),
        stale=bool(row["stale"]), created=row["created"], fingerprint=row["fingerprint"],
        job_id=row["job_id"],
    )
