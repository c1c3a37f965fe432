"""The qualification table of one environment, read from the rows the worker stored.

The shape is DESIGN.md's `report --json`: one row per model (GD, QD25, QD50, QD75, QD100) with
its AP per status on the test quarter, the increment over the row above, TP/FP/BFD as % of the
ground-truth doors, and the person-hours spent labelling the quarters it was trained on.
"""
from __future__ import annotations

from typing import Any

from storage.results import Results

TEST_SPLIT = "quarter4"          # the worker's name for the test quarter (app.triggers)
ROW_ORDER = ("GD", "QD25", "QD50", "QD75", "QD100")
TRAINING_QUARTERS = {"GD": (), "QD25": (1,), "QD50": (1, 2), "QD75": (1, 2, 3), "QD100": (1, 2, 3, 4)}
QD100_NOTE = "QD100 is trained on all four quarters, the test quarter included: it has no honest test set"


def _increment(ap: dict, above: dict | None) -> dict[str, float | None]:
    if above is None:
        return {"closed": None, "open": None}
    return {status: (None if ap[status] is None or above[status] is None else ap[status] - above[status])
            for status in ("closed", "open")}


def qualification_report(store, environment, *, mode: str = "paper") -> dict[str, Any]:
    """{"environment", "mode", "split", "rows": [...], "notes": [...]} for `environment`."""
    results = Results(store)
    latest: dict[str, tuple[Any, Any]] = {}
    for evaluation in results.evaluations(environment_id=environment.id, mode=mode, split=TEST_SPLIT):
        model = results.model(evaluation.model_id)
        if model.kind == "qualified" and model.environment_id != environment.id:
            continue
        latest[model.row_name] = (model, evaluation)  # oldest first: the last one wins
    rows: list[dict[str, Any]] = []
    for name in (n for n in ROW_ORDER if n in latest):
        model, evaluation = latest[name]
        quarters = TRAINING_QUARTERS[name]
        rows.append({
            "name": name,
            "ap": evaluation.ap,
            "increment": _increment(evaluation.ap, rows[-1]["ap"] if rows else None),
            "tp": evaluation.tp, "fp": evaluation.fp, "bfd": evaluation.bfd, "gt": evaluation.gt,
            "tp_pct": evaluation.tp_pct, "fp_pct": evaluation.fp_pct, "bfd_pct": evaluation.bfd_pct,
            "label_hours": store.label_hours(environment.id, quarters) if quarters else 0.0,
            "stale": bool(evaluation.stale or model.stale),
            "model_sha256": model.sha256,
            "evaluated": evaluation.created,
        })
    notes = [QD100_NOTE] if "QD100" in latest else []
    return {"environment": environment.name, "mode": mode, "split": TEST_SPLIT, "rows": rows, "notes": notes}
