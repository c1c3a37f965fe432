"""The active labelling order: which unlabelled training capture to label next.

After the (random) test quarter, an environment set to the active order is offered its
unlabelled training captures ranked by what the latest model does not know and by how far
they are, on the map, from what is labelled already:

    value(c) = UNCERTAINTY_WEIGHT * u(c) + (1 - UNCERTAINTY_WEIGHT) * g(c)

- u(c) = U(c) / max U over the candidates, where U(c) = sum over the model's detections d of c
  of h(score_d), h the binary entropy in bits (1 at a score of 0.5, 0 at 0 or 1): a DETR query
  the model is unsure of is a door it may be missing or imagining. The detections are the
  stored pre-labels (the `prelabel` jobs store the best model's detections down to the worker
  setting `prelabel_min_score`, and store them again for every unlabelled capture when a newer
  model arrives), so the ranking follows the newest model by itself. A capture no model has
  looked at yet gets the mean of the others' U.
- g(c) = D(c) / max D over the candidates, where D(c) is the distance from c's pose to the
  nearest labelled training capture: hypot(dx, dy) + YAW_METRES * |dyaw| / pi (turning round
  on the spot shows a view as new as walking YAW_METRES). With nothing labelled yet every g is
  1; a capture without a pose (photos) gets NO_POSE_COVERAGE, so without poses the order is
  by uncertainty alone (and by capture id while u does not count, below). `rank(...,
  coverage="facility")` values coverage another way, for measuring (COVERAGES below).

Until COVERAGE_FIRST_SHARE % of the building's training captures are labelled, the weight of u is
0: with so few labels, a ranking by coverage alone taught the model more than one that also
chased its uncertain captures (probably the odd views, which a few labels cannot generalise
from; bench/README.md, "Active order against random order"); after that, both count.

The ranking is greedy: the best capture is taken, counted as labelled (its neighbours' D
shrink), and the rest are valued again, so one uncertain room does not take all the next
places. The order is computed again on each "next" in the UI, so every label saved and every
model that arrives changes what comes after.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from models.rows import share_size
from storage.quarters import TEST_QUARTER
from storage.records import Capture

UNCERTAINTY_WEIGHT = 0.5
COVERAGE_FIRST_SHARE = 15
YAW_METRES = 2.0
NO_POSE_COVERAGE = 0.5
# How coverage is valued: "nearest" (g above: the farthest capture from what is labelled) or
# "facility" (how much nearer to a labelled capture every candidate gets, each distance capped
# at COVER_METRES: favours the middle of many similar views over a lone far one).
COVERAGES = ("nearest", "facility")
COVERAGE = "nearest"
COVER_METRES = 3.0


@dataclass(frozen=True)
class Candidate:
    """An unlabelled training capture: its pose on the map (None without one) and the
    uncertainty U of the latest model's detections on it (None when no model has looked)."""

    capture_id: int
    pose: tuple[float, float, float] | None
    uncertainty: float | None


def uncertainty_weight(labelled: int, training: int) -> float:
    """The weight of u once `labelled` of the building's `training` captures are labelled: 0
    below COVERAGE_FIRST_SHARE % of them, UNCERTAINTY_WEIGHT from there."""
    return 0.0 if labelled < share_size(COVERAGE_FIRST_SHARE, training) else UNCERTAINTY_WEIGHT


def query_uncertainty(scores: Iterable[float]) -> float:
    """U: the sum of the binary entropies (bits) of a model's detection scores on one image."""
    total = 0.0
    for score in scores:
        p = min(max(float(score), 0.0), 1.0)
        if 0.0 < p < 1.0:
            total -= p * math.log2(p) + (1.0 - p) * math.log2(1.0 - p)
    return total


def pose_distances(poses: np.ndarray, others: np.ndarray) -> np.ndarray:
    """[len(poses), len(others)] distances between (x, y, yaw) poses: metres apart plus
    YAW_METRES per half turn between their headings."""
    poses, others = np.asarray(poses, float).reshape(-1, 3), np.asarray(others, float).reshape(-1, 3)
    dx = poses[:, None, 0] - others[None, :, 0]
    dy = poses[:, None, 1] - others[None, :, 1]
    turn = np.abs((poses[:, None, 2] - others[None, :, 2] + np.pi) % (2 * np.pi) - np.pi)
    return np.hypot(dx, dy) + YAW_METRES * turn / np.pi


def rank(candidates: Sequence[Candidate], labelled_poses: Sequence[tuple[float, float, float]] = (), *,
         greedy: int | None = None, weight: float = UNCERTAINTY_WEIGHT, coverage: str = COVERAGE) -> list[int]:
    """The candidates' capture ids, the one to label first first (see the module's formula).

    `labelled_poses`: the poses of the training captures labelled so far. The first `greedy`
    places (all when None) are picked one by one, each counted as labelled before the next is
    valued; the rest follow by their value after those picks. Ties keep the candidates' order.
    """
    n = len(candidates)
    if n == 0:
        return []
    known = [c.uncertainty for c in candidates if c.uncertainty is not None]
    neutral = float(np.mean(known)) if known else 0.0
    u = np.array([neutral if c.uncertainty is None else float(c.uncertainty) for c in candidates])
    u = u / u.max() if u.max() > 0 else np.zeros(n)
    posed = np.array([c.pose is not None for c in candidates])
    poses = np.array([c.pose if c.pose is not None else (0.0, 0.0, 0.0) for c in candidates], float)
    labelled = np.asarray(list(labelled_poses), float).reshape(-1, 3)
    nearest = np.full(n, np.inf)
    if len(labelled) and posed.any():
        nearest[posed] = pose_distances(poses[posed], labelled).min(axis=1)
    if coverage not in COVERAGES:
        raise ValueError(f"coverage {coverage!r}: one of {', '.join(COVERAGES)}")
    between = pose_distances(poses[posed], poses[posed]) if coverage == "facility" else None
    remaining = np.ones(n, bool)
    order: list[int] = []
    steps = n if greedy is None else max(0, min(int(greedy), n))
    for _ in range(steps):
        values = _values(u, nearest, posed, remaining, weight, between)
        best = int(np.argmax(np.where(remaining, values, -np.inf)))
        order.append(best)
        remaining[best] = False
        if posed[best]:
            nearest = np.minimum(nearest, pose_distances(poses, poses[best:best + 1])[:, 0])
    if remaining.any():
        values = _values(u, nearest, posed, remaining, weight, between)
        rest = [i for i in range(n) if remaining[i]]
        order += sorted(rest, key=lambda i: -values[i])  # stable: ties keep their order
    return [candidates[i].capture_id for i in order]


def _values(u: np.ndarray, nearest: np.ndarray, posed: np.ndarray, remaining: np.ndarray,
            weight: float, between: np.ndarray | None = None) -> np.ndarray:
    """value(c) for every candidate, the coverage g normalised over the remaining posed ones;
    with `between` (the posed candidates' pose distances [P, P]) the facility coverage instead."""
    coverage = np.full(len(u), NO_POSE_COVERAGE)
    pool = posed & remaining
    if pool.any() and between is not None:
        covered = np.minimum(nearest, COVER_METRES)[posed]                     # [P] now
        gain = np.maximum(covered[:, None] - between, 0.0).sum(axis=0)     # [P] if each were added
        top = gain[pool[posed]].max()
        coverage[posed] = gain / top if top > 0 else 0.0
    elif pool.any():
        distances = nearest[pool]
        if np.isinf(distances).all():
            coverage[posed] = 1.0
        else:
            finite = distances[np.isfinite(distances)]
            top = finite.max() if finite.size else 0.0
            scaled = np.where(np.isinf(nearest), 1.0, nearest / top if top > 0 else 0.0)
            coverage[posed] = np.minimum(scaled[posed], 1.0)
    return weight * u + (1.0 - weight) * coverage


# --- from the store -------------------------------------------------------------------------------

def candidates_from(captures: Sequence[Capture], suggestions: Mapping[int, Sequence],
                    looked_at: Iterable[int]) -> list[Candidate]:
    """Candidates for `captures`: U from each one's stored pre-labels (`suggestions`
    {capture id: [Suggestion]}), None for those no model has pre-labelled (`looked_at`: ids
    some model has)."""
    seen = set(looked_at)
    return [Candidate(c.id, c.pose, query_uncertainty(s.score for s in suggestions.get(c.id, ()))
                      if c.id in seen or c.id in suggestions else None)
            for c in captures]


def active_order(store, env_id: int, *, labelled_too: Iterable[int] = (), greedy: int | None = None) -> list[Capture]:
    """The environment's captures in the active order: the test quarter first (by id, as in the
    protocol), then the training captures already labelled or skipped in the order they were
    first done, then the unlabelled ones ranked (`rank`). `labelled_too`: ids to count as
    labelled although the store does not say so yet (a save still on its way)."""
    extra = set(labelled_too)
    captures = store.captures(env_id)
    test = [c for c in captures if c.quarter == TEST_QUARTER]
    training = [c for c in captures if c.quarter != TEST_QUARTER]
    done = sorted((c for c in training if c.state != "unlabelled"), key=lambda c: (c.first_done_at or "", c.id))
    pending = [c for c in training if c.state == "unlabelled"]
    labelled = [c for c in training if c.labelled or c.id in extra]
    candidates = candidates_from([c for c in pending if c.id not in extra], store.environment_suggestions(env_id),
                                 store.prelabelled_captures(env_id))
    by_id = {c.id: c for c in pending}
    ranked = [by_id[i] for i in rank(candidates, [c.pose for c in labelled if c.pose is not None], greedy=greedy,
                                     weight=uncertainty_weight(len(labelled), len(training)))]
    return test + done + [c for c in pending if c.id in extra] + ranked
