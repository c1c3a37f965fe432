"""The order the technician is offered an environment's captures in, for the labelling tab and
for the worker (whose `prelabel` jobs go through the captures in the same order, so the next
few the technician opens get a new model's suggestions first).

The environment's `label_order` setting picks it: the protocol's (`protocol_order`: the test
quarter, then quarters 1, 2, 3, each by capture id) or the active order (the test quarter, then
the training captures ranked by `app.active_order`).
"""
from __future__ import annotations

from typing import Sequence

from app.active_order import active_order
from labeling.quarters import LABEL_ORDER
from storage import Store
from storage.records import Capture
from vocabulary import ACTIVE

# The active order picks only its next few places one by one (each counted as labelled before the
# next is valued): it is ranked again on every "next", so places further on would be redone.
ACTIVE_LOOKAHEAD = 32


def protocol_order(captures: Sequence[Capture]) -> list[Capture]:
    """Captures in the order the technician labels them: quarter 4, 1, 2, 3, then capture id."""
    rank = {q: i for i, q in enumerate(LABEL_ORDER)}
    return sorted(captures, key=lambda c: (rank.get(c.quarter, len(rank)), c.id))


def capture_order(store: Store, env_id: int, label_order: str, *, labelled_too: Sequence[int] = ()) -> list[int]:
    """Capture ids in the order the technician is offered them under `label_order`: the
    protocol's (`protocol_order`) or the active one (`app.active_order.active_order`, which
    counts `labelled_too` as labelled)."""
    if label_order == ACTIVE:
        return [c.id for c in active_order(store, env_id, labelled_too=labelled_too, greedy=ACTIVE_LOOKAHEAD)]
    return [c.id for c in protocol_order(store.captures(env_id))]
