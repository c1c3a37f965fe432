"""The protocol's words that the layering makes two packages write down (storage and models import
nothing of ours, so neither can import the other's): the copies must agree with their owners."""
from __future__ import annotations

from models import metrics, protocol
from storage import quarters, records, results
from storage.results import ModelRecord


def test_quarters_and_the_test_quarter_agree():
    assert protocol.QUARTERS == quarters.QUARTERS
    assert protocol.TEST_QUARTER == quarters.TEST_QUARTER
    assert protocol.TEST_QUARTER in protocol.QUARTERS


def test_evaluation_modes_agree():
    assert results.MODES == metrics.MODES


def test_storages_training_fractions_are_the_qualified_rows():
    assert results.FRACTIONS == tuple(protocol.fraction(row) for row in protocol.TABLE_ROWS if row != "GD")
    assert all(set(q) <= set(protocol.QUARTERS) for q in protocol.TRAINING_QUARTERS.values())


def test_the_protocols_rows_and_shares_agree_with_its_quarters():
    # The protocol order's table is the paper's, each row's share the part of the quarters it uses.
    assert protocol.table_rows_of("protocol") == protocol.ROW_ORDER
    assert {row: protocol.fraction(row) for row in protocol.TRAINING_QUARTERS} == {
        row: 100 * len(q) // len(protocol.QUARTERS) for row, q in protocol.TRAINING_QUARTERS.items()}
    assert protocol.ORDERED_ROWS["protocol"] == tuple(r for r in protocol.ROW_ORDER if r not in ("GD", "QD100"))
    every = [row for order in protocol.ORDERS for row in protocol.table_rows_of(order)]
    assert [row for row in protocol.TABLE_ROWS if row in every] == list(protocol.TABLE_ROWS)


def test_storages_label_orders_are_the_protocols():
    assert records.LABEL_ORDERS == protocol.ORDERS
    assert set(protocol.ORDERED_ROWS) == set(protocol.ORDERS)


def test_storages_row_names_are_the_tables_rows():
    def record(kind: str, fraction: int | None) -> ModelRecord:
        return ModelRecord(id=1, kind=kind, environment_id=None, fraction=fraction, parent_id=None, name=None,
                           path="m.pt", sha256=None, recipe=None, created="", fingerprint=None,
                           label_hours=None, stale=False, job_id=None)

    names = [record("general", None).row_name] + [record("qualified", f).row_name for f in results.FRACTIONS]
    assert tuple(names) == protocol.TABLE_ROWS
    assert [protocol.fraction(name) for name in names] == [0, *results.FRACTIONS]


def test_the_app_takes_the_owners_words():
    from app import report, triggers
    from app.ui import dashboard
    from labeling import quarters as labeling_quarters

    assert triggers.TEST_SPLIT == f"quarter{quarters.TEST_QUARTER}"
    assert triggers.FRACTION_QUARTERS == {protocol.fraction(r): q for r, q in protocol.TRAINING_QUARTERS.items()}
    assert dashboard.table_rows_of is protocol.table_rows_of  # the rows of the environment's order
    assert dashboard.ROW_QUARTERS == {"GD": (quarters.TEST_QUARTER,), **protocol.TRAINING_QUARTERS}
    assert list(report.FRACTION_OF) == list(protocol.TABLE_ROWS)
    assert triggers.ORDER_FRACTIONS == {o: tuple(protocol.fraction(r) for r in rows)
                                        for o, rows in protocol.ORDERED_ROWS.items()}
    assert labeling_quarters.LABEL_ORDER == (4, 1, 2, 3)
    assert not hasattr(labeling_quarters, "TRAINING_QUARTERS")  # models.protocol owns it
