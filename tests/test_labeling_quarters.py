"""The quarter split: balanced as captures arrive, stable under re-import and file order."""
from __future__ import annotations

import hashlib
import random

from hypothesis import given
from hypothesis import strategies as st

from labeling.quarters import LABEL_ORDER, ingest_order, next_quarter_to_label, split
from storage import QuarterCount, Store
from tests.conftest import encode_image

shas = st.lists(st.binary(min_size=1, max_size=8), min_size=0, max_size=60, unique=True).map(
    lambda blobs: [hashlib.sha256(b).hexdigest() for b in blobs])


def sizes(quarters, start=None):
    count = dict(start or {1: 0, 2: 0, 3: 0, 4: 0})
    for q in quarters:
        count[q] += 1
    return count


@given(seed=st.integers(0, 2**31 - 1), batches=st.lists(shas, min_size=1, max_size=5))
def test_balanced_after_every_batch(seed, batches):
    counts = {1: 0, 2: 0, 3: 0, 4: 0}
    seen = set()
    for batch in batches:
        batch = [s for s in batch if s not in seen]
        seen.update(batch)
        quarters = split(seed, batch, counts)
        assert set(quarters) <= {1, 2, 3, 4}
        counts = sizes(quarters, counts)
        assert max(counts.values()) - min(counts.values()) <= 1


@given(seed=st.integers(0, 2**31 - 1), batch=shas, shuffle_seed=st.integers(0, 1000))
def test_file_order_does_not_matter(seed, batch, shuffle_seed):
    shuffled = list(batch)
    random.Random(shuffle_seed).shuffle(shuffled)
    by_sha = dict(zip(batch, split(seed, batch)))
    assert dict(zip(shuffled, split(seed, shuffled))) == by_sha


@given(batch=shas)
def test_ingest_order_is_a_permutation(batch):
    assert sorted(ingest_order(3, batch)) == list(range(len(batch)))


def test_seed_changes_the_split():
    batch = [hashlib.sha256(str(i).encode()).hexdigest() for i in range(40)]
    assert split(1, batch) != split(2, batch)


def test_store_assigns_what_split_predicts_and_reimport_keeps_it(tmp_path):
    images = [encode_image(16, 12, seed=i) for i in range(13)]
    digests = [hashlib.sha256(data).hexdigest() for data in images]
    expected = dict(zip(digests, split(11, digests)))
    with Store.open(tmp_path) as store:
        for name, order in (("a", list(range(13))), ("b", list(reversed(range(13))))):
            env = store.create_environment(name, seed=11)
            for index in ingest_order(11, [digests[i] for i in order]):
                store.add_capture(env.id, images[order[index]])
            got = {c.sha256: c.quarter for c in store.captures(env.id)}
            assert got == expected
            again = [store.add_capture(env.id, data) for data in images]  # re-import
            assert {c.sha256: c.quarter for c in again} == expected
            assert len(store.captures(env.id)) == 13


def test_next_quarter_to_label_starts_with_the_test_quarter():
    def counts(done):
        return {q: QuarterCount(q, 5, 5 if q in done else 2, 0) for q in (1, 2, 3, 4)}

    assert LABEL_ORDER[0] == 4
    assert next_quarter_to_label(counts(set())) == 4
    assert next_quarter_to_label(counts({4})) == 1
    assert next_quarter_to_label(counts({4, 1, 2})) == 3
    assert next_quarter_to_label(counts({1, 2, 3, 4})) is None
