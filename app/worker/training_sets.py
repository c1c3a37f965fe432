"""Which captures each qualified row trains on, and the fingerprints that say when they changed.

The protocol's rows train on whole quarters; an environment labelled in the active order has
rows by labelled share (QD15, QD25, ...), each on the first captures labelled towards it. The
triggers (app/worker/triggers.py) queue jobs from these; the worker reads the same sets to run them.
"""
from __future__ import annotations

import math

from app.datasets import environment_samples
from models.rows import share_size
from storage.records import Capture
from storage.results import ModelRecord
from vocabulary import ACTIVE, ORDERED_ROWS, PROTOCOL, QUARTERS, SHARE_QUARTERS, SHARES, TRAINING_QUARTERS

# {training fraction (as jobs and model rows name a qualified row): the quarters it trains on}.
FRACTION_QUARTERS = {SHARES[row]: quarters for row, quarters in TRAINING_QUARTERS.items()}
# {order: the training fractions whose captures it picks}; QD100 (all four quarters) is the
# same in every order, and trains on FRACTION_QUARTERS[100].
ORDER_FRACTIONS = {order: tuple(SHARES[row] for row in rows)
                   for order, rows in ORDERED_ROWS.items()}
def label_fingerprint(store, env_id: int, quarters: tuple[int, ...]) -> str:
    """A hash of (id, version, state) of every capture of these quarters: any save, skip or new
    capture changes it (`Store.label_fingerprint`)."""
    return store.label_fingerprint(env_id, quarters)


def picks_captures(order: str, fraction: int) -> bool:
    """Whether `order` (not the protocol's quarters) picks the training captures at `fraction`."""
    return order != PROTOCOL and fraction in ORDER_FRACTIONS.get(order, ())


def share_captures(store, env_id: int, fraction: int) -> list[Capture] | None:
    """The training captures the active order's row at `fraction` trains on, or None while
    that share of the building is not complete.

    A share is complete when at least `models.rows.share_size(fraction, N)` of the N
    captures of the training quarters are done (labelled or skipped); the row trains on the
    first that many done, in the order they were first done (`Capture.first_done_at`, which
    later edits keep), of which the skipped are left out as in the protocol. Labelling more
    never changes an earlier share's captures; a new capture in the training quarters may make
    a share need one more.
    """
    training = [c for c in store.captures(env_id) if c.quarter in SHARE_QUARTERS]
    needed = share_size(fraction, len(training))
    done = sorted((c for c in training if c.first_done_at is not None), key=lambda c: (c.first_done_at, c.id))
    return done[:needed] if needed and len(done) >= needed else None


def share_progress(store, env_id: int) -> list[tuple[int, int, int]]:
    """[(fraction, captures done towards it, captures it needs)] for each row of the active
    order, smallest first (the needed count is 0 while the training quarters are empty)."""
    training = [c for c in store.captures(env_id) if c.quarter in SHARE_QUARTERS]
    done = sum(1 for c in training if c.first_done_at is not None)
    return [(fraction, min(done, share_size(fraction, len(training))),
             share_size(fraction, len(training))) for fraction in ORDER_FRACTIONS[ACTIVE]]


def training_fingerprint(store, env_id: int, general: ModelRecord, fraction: int,
                         order: str = PROTOCOL) -> str | None:
    """Which labels and which general detector a qualified model at `fraction` comes from, its
    training captures picked by `order`; None when an order's share is not complete yet."""
    if not picks_captures(order, fraction):
        return f"{(general.sha256 or '')[:12]}:{label_fingerprint(store, env_id, FRACTION_QUARTERS[fraction])}"
    chosen = share_captures(store, env_id, fraction)
    if chosen is None:
        return None
    return f"{(general.sha256 or '')[:12]}:{order}:{store.captures_fingerprint(c.id for c in chosen)}"


def training_samples(store, env_id: int, fraction: int, order: str = PROTOCOL) -> list:
    """The labelled captures a qualified model at `fraction` trains on, as models.Sample: its
    quarters (`environment_samples`), or the share `order` picked (empty while incomplete)."""
    if not picks_captures(order, fraction):
        return environment_samples(store, env_id, FRACTION_QUARTERS[fraction])
    chosen = {c.id for c in share_captures(store, env_id, fraction) or ()}
    return [s for s in environment_samples(store, env_id, SHARE_QUARTERS) if s.image_id in chosen]


def unlabelled_samples(store, env_id: int, fraction: int, order: str = PROTOCOL) -> list:
    """The training captures outside the row at `fraction` that a self-training fine-tune may
    pseudo-label (app.worker.compute.qualify_samples), as models.Sample without boxes: for a row
    `order` picked, every capture of the training quarters it does not train on (their labels,
    when they have some by now, unused; skipped ones left out); for the protocol's rows none, so
    that they stay the paper's quarters exactly."""
    from models import Sample

    if not picks_captures(order, fraction):
        return []
    chosen = {c.id for c in share_captures(store, env_id, fraction) or ()}
    return [Sample(str(store.image_path(c.id)), [], [], image_id=c.id) for c in store.captures(env_id)
            if c.quarter in SHARE_QUARTERS and c.id not in chosen and c.state != "skipped"]


def training_label_hours(store, env_id: int, fraction: int, order: str = PROTOCOL) -> float:
    """The hours spent labelling what a qualified model at `fraction` trains on."""
    if not picks_captures(order, fraction):
        return store.label_hours(env_id, FRACTION_QUARTERS[fraction])
    return store.capture_label_hours(c.id for c in share_captures(store, env_id, fraction) or ())


def assist_threshold(labelled: int, first: int, growth: float) -> int | None:
    """The assist model due with `labelled` captures labelled: the largest of first, first *
    growth, first * growth**2, ... (each rounded up, each at least one more than the last) that
    is at most `labelled`, or None below `first`. Each model trains on everything labelled when
    it runs, so the work of all of them is a few times that of the last."""
    if labelled < first:
        return None
    threshold = first
    while True:
        following = max(threshold + 1, math.ceil(threshold * growth))
        if following > labelled:
            return threshold
        threshold = following


def assist_samples(store, env_id: int) -> list:
    """What an assist model trains on: every labelled capture of the environment, the test
    quarter's included (it is never scored there)."""
    return environment_samples(store, env_id, QUARTERS)


# An assist model replaces the suggestions' model only where its suggestions cost the technician
# no more than the general detector's, and not clearly more than its start's, on labels it did
# not train on (app.worker.run.assist_offered): the newest fifth of the
# labelled captures, held out of its training, once that is at least three (below 15 labels
# every label trains it). A general detector that is already good in a building can lose to a
# few minutes of fine-tuning.
ASSIST_CHECK_SHARE = 0.2
ASSIST_CHECK_MIN = 3


def assist_check_split(store, env_id: int, samples: list) -> tuple[list, list]:
    """(the samples an assist model trains on, the newest ASSIST_CHECK_SHARE of them it is
    checked on), newest by when each capture was first labelled (`Capture.first_done_at`);
    no check captures while that share is under ASSIST_CHECK_MIN."""
    count = int(len(samples) * ASSIST_CHECK_SHARE)
    if count < ASSIST_CHECK_MIN:
        return samples, []
    first_done = {c.id: c.first_done_at or "" for c in store.captures(env_id)}
    newest = sorted(samples, key=lambda s: (first_done[s.image_id], s.image_id))[-count:]
    held = {s.image_id for s in newest}
    return [s for s in samples if s.image_id not in held], [s for s in samples if s.image_id in held]
