"""Navigation graph and pose sampling on known maps (a corridor, an L) and on a generated building."""
import math

import networkx as nx
import numpy as np
import pytest

from sim.errors import SimError
from sim.navgraph import build_navgraph
from sim.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyGrid
from sim.poses import poses_at, sample_positions

RES = 0.05


def grid_from_rects(width_m, height_m, free_rects):
    """A map of `width_m` x `height_m` with walls everywhere but the given free rectangles (m)."""
    h, w = int(round(height_m / RES)), int(round(width_m / RES))
    cells = np.full((h, w), OCCUPIED, dtype=np.uint8)
    grid = OccupancyGrid(cells, RES, (0.0, 0.0))
    for x0, y0, x1, y1 in free_rects:
        r0, c0 = grid.to_cell([[x0, y1]])[0]
        r1, c1 = grid.to_cell([[x1, y0]])[0]
        cells[int(round(r0)):int(round(r1)), int(round(c0)):int(round(c1))] = FREE
    return grid


def graph_points(nav):
    return np.array([nav.graph.nodes[n]["xy"] for n in nav.graph.nodes])


def test_straight_corridor_gives_its_medial_line():
    # 10 m x 2 m corridor from (1, 1) to (11, 3): the medial line is y = 2.
    grid = grid_from_rects(12, 4, [(1, 1, 11, 3)])
    nav = build_navgraph(grid, clearance=0.3, prune=1.0)
    pts = graph_points(nav)
    assert nx.is_connected(nav.graph)
    middle = pts[(pts[:, 0] > 2.2) & (pts[:, 0] < 9.8)]
    assert len(middle) > 0 and np.abs(middle[:, 1] - 2.0).max() <= RES + 1e-6
    # The line covers the corridor up to where its end walls start to matter (half a width).
    assert pts[:, 0].min() < 2.3 and pts[:, 0].max() > 9.7
    # No side branches toward the walls survive pruning: every node stays near the middle line,
    # except the short end forks toward the corners, which stay within 1 m of the ends.
    off = pts[np.abs(pts[:, 1] - 2.0) > RES + 1e-6]
    assert ((off[:, 0] < 2.2) | (off[:, 0] > 9.8)).all()


def test_l_shaped_corridor_bends_once():
    # A horizontal leg (1..11, 1..3) and a vertical leg (9..11, 1..11): medial lines y = 2 and x = 10.
    grid = grid_from_rects(12, 12, [(1, 1, 11, 3), (9, 1, 11, 11)])
    nav = build_navgraph(grid, clearance=0.3, prune=1.0)
    assert nx.is_connected(nav.graph)
    pts = graph_points(nav)
    horizontal = pts[(pts[:, 0] > 2.2) & (pts[:, 0] < 8.0)]
    vertical = pts[(pts[:, 1] > 4.0) & (pts[:, 1] < 9.8)]
    assert np.abs(horizontal[:, 1] - 2.0).max() <= RES + 1e-6
    assert np.abs(vertical[:, 0] - 10.0).max() <= RES + 1e-6
    assert horizontal[:, 0].min() < 2.3 and vertical[:, 1].max() > 9.7
    # One path joins the two legs' far ends, through the corner region.
    a = min(nav.graph.nodes, key=lambda n: nav.graph.nodes[n]["xy"][0])
    b = max(nav.graph.nodes, key=lambda n: nav.graph.nodes[n]["xy"][1])
    path = np.array([nav.graph.nodes[n]["xy"] for n in nx.shortest_path(nav.graph, a, b)])
    assert ((path[:, 0] > 8.9) & (path[:, 1] < 3.1)).any()
    length = sum(math.dist(p, q) for p, q in zip(path, path[1:]))
    assert 14.0 < length < 18.5


def test_dead_end_side_branch_is_pruned():
    # A corridor with a 0.6 m deep, 1 m wide niche: its branch reaches y = 3.3, about 1.3 m long.
    grid = grid_from_rects(12, 4.5, [(1, 1, 11, 3), (5.5, 3, 6.5, 3.6)])
    pruned = build_navgraph(grid, clearance=0.3, prune=1.5)
    kept = build_navgraph(grid, clearance=0.3, prune=0.0)
    assert graph_points(kept)[:, 1].max() > 2.3          # without pruning the branch is there
    assert graph_points(pruned)[:, 1].max() < 2.2                # pruned back to the junction


def test_poses_are_free_clear_and_spaced():
    grid = grid_from_rects(12, 12, [(1, 1, 11, 3), (9, 1, 11, 11), (3, 5, 8, 9), (7, 6, 9.5, 7)])
    nav = build_navgraph(grid, clearance=0.3)
    spacing = 1.0
    positions = sample_positions(nav, spacing)
    assert len(positions) >= 15
    rc = np.floor(grid.to_cell(positions)).astype(int)
    assert grid.free[rc[:, 0], rc[:, 1]].all()
    assert (grid.clearance()[rc[:, 0], rc[:, 1]] >= 0.3 - RES).all()
    d = np.hypot(*(positions[:, None, :] - positions[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    assert d.min() >= spacing - 1e-9
    poses = poses_at(positions, 8, (0.1, 0.7))
    assert len(poses) == 16 * len(positions)
    yaws = sorted({round(math.degrees(p.yaw)) for p in poses})
    assert yaws == [0, 45, 90, 135, 180, 225, 270, 315]
    assert sorted({p.height for p in poses}) == [0.1, 0.7]


def test_wider_spacing_gives_fewer_positions():
    grid = grid_from_rects(12, 4, [(1, 1, 11, 3)])
    nav = build_navgraph(grid)
    assert len(sample_positions(nav, 2.0)) < len(sample_positions(nav, 1.0))


def test_map_round_trip_and_foreign_map(tmp_path):
    grid = grid_from_rects(6, 4, [(1, 1, 5, 3)])
    grid.cells[0, :] = UNKNOWN
    grid.origin = (-2.5, 3.0)
    path = grid.save(tmp_path)
    again = OccupancyGrid.load(path)
    assert np.array_equal(again.cells, grid.cells) and again.origin == (-2.5, 3.0)
    # A map written by another tool: negated greys, its own thresholds.
    from PIL import Image
    Image.fromarray(np.where(grid.free, 0, 255).astype(np.uint8)).save(tmp_path / "other.pgm")
    (tmp_path / "other.yaml").write_text("image: other.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
                                         "negate: 1\noccupied_thresh: 0.65\nfree_thresh: 0.2\n")
    other = OccupancyGrid.load(tmp_path / "other.yaml")
    assert np.array_equal(other.free, grid.free)


def test_bad_maps_are_one_line_errors(tmp_path):
    with pytest.raises(SimError, match="does not exist"):
        OccupancyGrid.load(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("resolution: 0.05\n")
    with pytest.raises(SimError, match="image, resolution and origin"):
        OccupancyGrid.load(tmp_path / "bad.yaml")
    with pytest.raises(SimError, match="no free cells"):
        build_navgraph(OccupancyGrid(np.zeros((20, 20), np.uint8)))
