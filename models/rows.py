"""Row arithmetic of the qualification table: which rows an order has, what share of the
building each trains on, how many captures a share is, how a row is named.

The rows, shares, quarters and orders themselves are the vocabulary's (`vocabulary`).
"""
from __future__ import annotations

from typing import Any, Mapping

from models.config import ModelError
from vocabulary import ORDERED_ROWS, ORDERS, PROTOCOL, SHARES, TABLE_ROWS, TRAINING_SHARE


def fraction(row: str) -> int:
    """The percent of the environment's captures `row` is fine-tuned on: 0 for GD, 15 for QD15,
    25 for QD25, ... 100 for QD100 (how the worker's jobs and storage's model rows name a
    qualified row)."""
    if row not in TABLE_ROWS:
        raise ModelError(f"unknown table row {row!r}; rows are {list(TABLE_ROWS)}")
    return SHARES.get(row, 0)


def table_rows_of(order: str) -> tuple[str, ...]:
    """The rows of an order's table, top to bottom: GD, the rows the order picks captures for,
    QD100 (the protocol's: ROW_ORDER)."""
    if order not in ORDERS:
        raise ModelError(f"unknown label order {order!r}; orders are {list(ORDERS)}")
    return ("GD", *ORDERED_ROWS[order], "QD100")


def share_size(share: int, training_images: int) -> int:
    """How many of a building's `training_images` (its training quarters' captures) a row at
    `share` percent of the building trains on, in the active order: share / 75 of them, rounded
    half up, at least one (so QD25 is a quarter's worth and QD75 is every training capture,
    as in the protocol); 0 when there are none."""
    if not 0 < share <= 100:
        raise ModelError(f"a share is a percent of the building in (0, 100], got {share}")
    if training_images <= 0:
        return 0
    wanted = int(training_images * min(share, TRAINING_SHARE) / TRAINING_SHARE + 0.5)
    return max(1, min(training_images, wanted))


def ordered_row(name: str, order: str | None) -> bool:
    """Whether `name` is a row whose captures `order` picked and which is not the protocol's
    (such a row names its order)."""
    return order is not None and order != PROTOCOL and name in ORDERED_ROWS.get(order, ())


def row_label(row: Mapping[str, Any]) -> str:
    """A table row's name as printed: with its order when an order other than the protocol's
    picked its captures ("QD15 (active)")."""
    return f"{row['name']} ({row['order']})" if row.get("order") else row["name"]
