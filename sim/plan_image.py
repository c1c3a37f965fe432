"""A picture of a capture plan: the map, its navigation graph and the sampled poses."""
from __future__ import annotations

import math

import cv2
import numpy as np

from sim.navgraph import NavGraph
from sim.occupancy import OccupancyGrid


def draw_plan(grid: OccupancyGrid, nav: NavGraph, positions: np.ndarray, yaws: int = 8,
              scale: int = 3) -> np.ndarray:
    """RGB [H*scale, W*scale, 3]: graph edges blue, positions red dots with yaw ticks."""
    img = cv2.cvtColor(grid.cells, cv2.COLOR_GRAY2RGB)
    img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)

    def px(xy) -> tuple[int, int]:
        r, c = grid.to_cell(np.asarray(xy, dtype=np.float64))[0]
        return int(round(c * scale)), int(round(r * scale))

    g = nav.graph
    for a, b in g.edges:
        cv2.line(img, px(g.nodes[a]["xy"]), px(g.nodes[b]["xy"]), (40, 90, 230), 1, cv2.LINE_AA)
    tick = 0.25  # m
    for x, y in positions:
        centre = px((x, y))
        for k in range(yaws):
            yaw = 2 * math.pi * k / yaws
            cv2.line(img, centre, px((x + tick * math.cos(yaw), y + tick * math.sin(yaw))),
                     (230, 120, 30), 1, cv2.LINE_AA)
        cv2.circle(img, centre, max(2, scale), (220, 30, 30), -1, cv2.LINE_AA)
    return img
