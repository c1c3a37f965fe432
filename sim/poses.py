"""Capture poses along a navigation graph: positions at least D apart, 8 yaws, camera heights."""
from __future__ import annotations

import math

import numpy as np

from sim.camera import Pose
from sim.errors import SimError
from sim.navgraph import NavGraph

DEFAULT_HEIGHTS = (0.1, 0.7)


def sample_positions(nav: NavGraph, spacing: float = 1.0, step: float = 0.2) -> np.ndarray:
    """[N, 2] points of the graph, each at least `spacing` m from every other (greedy, stable).

    Candidates every `step` m along the edges (the paper's code samples every 0.20 m); junctions
    come first so that crossings get a pose.
    """
    if not (spacing > 0 and math.isfinite(spacing)):
        raise SimError(f"spacing must be a positive number of metres, got {spacing}")
    g = nav.graph
    junctions = [g.nodes[n]["xy"] for n in sorted(g.nodes) if g.degree(n) >= 3]
    candidates = np.concatenate([np.asarray(junctions, dtype=np.float64).reshape(-1, 2),
                                 nav.points(step)])
    kept: list[np.ndarray] = []
    for p in candidates:
        if not kept or np.min(np.hypot(*(np.asarray(kept) - p).T)) >= spacing - 1e-9:
            kept.append(p)
    return np.asarray(kept).reshape(-1, 2)


def poses_at(positions: np.ndarray, yaws: int = 8, heights=DEFAULT_HEIGHTS) -> list[Pose]:
    """Every position x `yaws` headings (0, 45, ... degrees) x every camera height."""
    if yaws < 1:
        raise SimError(f"yaws must be at least 1, got {yaws}")
    for h in heights:
        if not (0 < h < 2.0):
            raise SimError(f"camera height {h} m is outside 0..2 m: give heights like 0.1,0.7")
    return [Pose(float(x), float(y), 2 * math.pi * k / yaws, float(h))
            for x, y in positions for h in heights for k in range(yaws)]
