"""The seeded quarter split, kept balanced as captures arrive.

Each capture gets a key, a hash of (environment seed, image sha256): sorting by key is the
environment's random permutation of its images. A new capture joins one of the quarters that
currently have the fewest captures (so sizes never differ by more than one), chosen by its key.
Adding a batch in key order therefore gives the same quarters whatever order the files came in,
and re-adding the same bytes returns the existing capture with its quarter.
"""
from __future__ import annotations

import hashlib

from vocabulary import QUARTERS, TEST_QUARTER  # noqa: F401  (re-exported: storage's callers use them)


def quarter_key(seed: int, sha256: str) -> str:
    """The capture's place in its environment's permutation (64 hex digits)."""
    return hashlib.sha256(f"{seed}:{sha256}".encode()).hexdigest()


def pick_quarter(counts: dict[int, int], key: str) -> int:
    """The quarter (1..4) a capture with `key` joins, given current sizes {quarter: count}."""
    smallest = min(counts.get(q, 0) for q in QUARTERS)
    candidates = [q for q in QUARTERS if counts.get(q, 0) == smallest]
    return candidates[int(key[:16], 16) % len(candidates)]
