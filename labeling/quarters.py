"""The quarter split of the qualification protocol, as labelling sees it.

Storage assigns each capture its quarter at ingest (`storage.quarters`: a seeded permutation
kept balanced as captures arrive); this module holds what labelling does with them: the order
in which quarters are labelled (the test quarter first, then the training quarters) and the
ingest order that makes a batch's quarters independent of the order its files came in. Which
quarters train which row is `vocabulary.TRAINING_QUARTERS`.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

from storage.quarters import QUARTERS, TEST_QUARTER, pick_quarter, quarter_key
from storage.records import QuarterCount

# The test quarter first (the baseline row GD needs it), then the training quarters in order.
LABEL_ORDER = (TEST_QUARTER, *(q for q in QUARTERS if q != TEST_QUARTER))

__all__ = ["LABEL_ORDER", "QUARTERS", "TEST_QUARTER", "ingest_order", "next_quarter_to_label", "pick_quarter",
           "quarter_key", "split"]


def ingest_order(seed: int, sha256s: Sequence[str]) -> list[int]:
    """Indices of `sha256s` in the environment's permutation: adding a batch in this order gives
    every image the same quarter whatever order the files were listed in."""
    return sorted(range(len(sha256s)), key=lambda i: quarter_key(seed, sha256s[i]))


def split(seed: int, sha256s: Sequence[str], counts: Mapping[int, int] | None = None) -> list[int]:
    """The quarter each of `sha256s` gets when added as one batch to an environment whose
    quarters already hold `counts` (what `Store.add_capture` does, image by image)."""
    sizes = {q: (counts or {}).get(q, 0) for q in QUARTERS}
    quarters = [0] * len(sha256s)
    for index in ingest_order(seed, sha256s):
        quarter = pick_quarter(sizes, quarter_key(seed, sha256s[index]))
        quarters[index] = quarter
        sizes[quarter] += 1
    return quarters


def next_quarter_to_label(counts: Mapping[int, QuarterCount]) -> int | None:
    """The quarter the technician should work on now, or None when all four are complete."""
    for quarter in LABEL_ORDER:
        count = counts.get(quarter)
        if count is not None and count.total and not count.complete:
            return quarter
    return None
