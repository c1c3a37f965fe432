"""The protocol's words: written once in `vocabulary`, consistent with each other, and taken
from there by every layer (not copied)."""
from __future__ import annotations

import ast
from pathlib import Path

import vocabulary as words
from models import metrics, rows
from storage import quarters, queue, records, results
from storage.results import ModelRecord

ROOT = Path(__file__).resolve().parents[1]


def test_the_rows_shares_and_quarters_agree():
    assert words.TEST_QUARTER in words.QUARTERS
    assert words.TEST_SPLIT == f"quarter{words.TEST_QUARTER}"
    assert set(words.SHARE_QUARTERS) == set(words.QUARTERS) - {words.TEST_QUARTER}
    # A protocol row's share is the part of the building its quarters hold.
    assert {row: words.SHARES[row] for row in words.TRAINING_QUARTERS} == {
        row: 100 * len(q) // len(words.QUARTERS) for row, q in words.TRAINING_QUARTERS.items()}
    assert words.ROW_ORDER == (words.GENERAL_ROW, *words.TRAINING_QUARTERS)
    assert words.TABLE_ROWS == (words.GENERAL_ROW, *words.SHARES)
    assert words.FRACTIONS == tuple(words.SHARES.values())
    assert set(words.ORDERED_ROWS) == set(words.ORDERS)
    assert words.ORDERED_ROWS[words.PROTOCOL] == tuple(r for r in words.ROW_ORDER if r not in ("GD", "QD100"))
    assert set(words.LIVE_STATES) < set(words.JOB_STATES)


def test_every_layer_takes_the_vocabularys_words():
    from app import report
    from app.worker import training_sets, triggers
    from app.ui import dashboard
    from labeling import quarters as labeling_quarters

    assert quarters.QUARTERS is words.QUARTERS and quarters.TEST_QUARTER == words.TEST_QUARTER
    assert records.LABEL_ORDERS is words.ORDERS and results.FRACTIONS is words.FRACTIONS
    assert results.MODES is words.MODES and metrics.MODES is words.MODES
    assert queue.STATES is words.JOB_STATES and queue.LIVE_STATES is words.LIVE_STATES
    assert list(triggers.PRIORITY) == list(words.JOB_KINDS)
    assert training_sets.FRACTION_QUARTERS == {words.SHARES[r]: q for r, q in words.TRAINING_QUARTERS.items()}
    assert dashboard.table_rows_of is rows.table_rows_of  # the rows of the environment's order
    assert list(report.FRACTION_OF) == list(words.TABLE_ROWS)
    assert labeling_quarters.LABEL_ORDER == (4, 1, 2, 3)


def test_the_quarter_panel_is_generated_from_the_vocabulary():
    from app.ui.view import quarter_trigger

    assert quarter_trigger(words.TEST_QUARTER).startswith("the GD baseline")
    assert quarter_trigger(1) == "QD25: fine-tune on quarter 1, evaluate on quarter 4"
    assert quarter_trigger(3) == "QD75: fine-tune on quarters 1–3, evaluate on quarter 4"


def test_storages_row_names_are_the_tables_rows():
    def record(kind: str, fraction: int | None) -> ModelRecord:
        return ModelRecord(id=1, kind=kind, environment_id=None, fraction=fraction, parent_id=None, name=None,
                           path="m.pt", sha256=None, recipe=None, created="", fingerprint=None,
                           label_hours=None, stale=False, job_id=None)

    names = [record("general", None).row_name] + [record("qualified", f).row_name for f in results.FRACTIONS]
    assert tuple(names) == words.TABLE_ROWS


def test_the_vocabulary_is_a_leaf():
    # Constants only: it imports nothing of ours and no library, so every layer may import it.
    tree = ast.parse((ROOT / "vocabulary" / "__init__.py").read_text())
    imported = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.module}
    assert imported <= {"__future__"}


def test_no_layer_writes_rho_c_or_the_test_quarter_as_a_literal_default():
    offenders = []
    for path in [*ROOT.glob("models/*.py"), *ROOT.glob("storage/*.py"), *ROOT.glob("app/**/*.py")]:
        text = path.read_text()
        for literal in ("rho_c: float = 0.75", "iou: float = 0.5", "default=0.75", "== 4 else"):
            if literal in text:
                offenders.append(f"{path.relative_to(ROOT)}: {literal}")
    assert not offenders
