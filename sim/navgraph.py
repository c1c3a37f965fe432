"""Navigation graph of a map: the Voronoi diagram of the obstacle boundary, kept where it stays in
free space with clearance, dead-end side branches pruned (the paper's Section III).

scipy computes the Voronoi diagram, OpenCV the clearance (distance transform), networkx holds the
graph; only the pruning rule is ours.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import networkx as nx
import numpy as np
from scipy.spatial import Voronoi

from sim.errors import SimError
from sim.occupancy import OccupancyGrid


@dataclass
class NavGraph:
    """Nodes carry `xy` (world m); edges carry `length` (m). `clearance` is the minimum kept."""

    graph: nx.Graph
    clearance: float

    def points(self, step: float = 0.2) -> np.ndarray:
        """Points [N, 2] every `step` m along every edge, nodes included, in a stable order."""
        out = [self.graph.nodes[n]["xy"] for n in sorted(self.graph.nodes)]
        for a, b in sorted(self.graph.edges):
            pa, pb = np.asarray(self.graph.nodes[a]["xy"]), np.asarray(self.graph.nodes[b]["xy"])
            n = int(np.floor(np.linalg.norm(pb - pa) / step))
            for k in range(1, n + 1):
                out.append(pa + (pb - pa) * (k * step / np.linalg.norm(pb - pa)))
        return np.asarray(out, dtype=np.float64).reshape(-1, 2)

    @property
    def length(self) -> float:
        return float(sum(d["length"] for _, _, d in self.graph.edges(data=True)))

    def to_dict(self) -> dict:
        g = self.graph
        return {
            "clearance": self.clearance,
            "nodes": [{"id": int(n), "x": round(float(g.nodes[n]["xy"][0]), 4),
                       "y": round(float(g.nodes[n]["xy"][1]), 4)} for n in sorted(g.nodes)],
            "edges": [{"a": int(a), "b": int(b), "length": round(float(d["length"]), 4)}
                      for a, b, d in sorted(g.edges(data=True))],
        }

    def save(self, path: Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict()))


def build_navgraph(grid: OccupancyGrid, clearance: float = 0.3, prune: float = 1.0) -> NavGraph:
    """Voronoi graph of `grid`'s free space; edges with at least `clearance` m to any obstacle;
    dead-end branches shorter than `prune` m removed."""
    if clearance < 0 or prune < 0:
        raise SimError("clearance and prune lengths must be >= 0 metres")
    free = grid.free
    if not free.any():
        raise SimError("the map has no free cells: check its thresholds (free_thresh) and negate")
    dist = grid.clearance()
    # Boundary points: the centres of non-free cells that touch free ones.
    blocked = (~free).astype(np.uint8)
    touching = cv2.dilate(free.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    rows, cols = np.nonzero((blocked > 0) & touching)
    # Points at cell centres (row + .5, col + .5); one map edge of unknown cells closes the frame.
    points = np.stack([rows + 0.5, cols + 0.5], axis=1)
    if len(points) < 4:
        raise SimError("the map's free space has no obstacles around it to build a graph from")
    vor = Voronoi(points)
    height, width = free.shape
    need = clearance + 1e-6

    def clear(rc: np.ndarray) -> np.ndarray:
        r, c = np.floor(rc[:, 0]).astype(int), np.floor(rc[:, 1]).astype(int)
        inside = (r >= 0) & (r < height) & (c >= 0) & (c < width)
        ok = np.zeros(len(rc), dtype=bool)
        ok[inside] = dist[r[inside], c[inside]] >= need
        return ok

    vertices = vor.vertices
    vertex_ok = clear(vertices)
    graph = nx.Graph()
    for a, b in vor.ridge_vertices:
        if a < 0 or b < 0 or not (vertex_ok[a] and vertex_ok[b]):
            continue
        pa, pb = vertices[a], vertices[b]
        n = max(2, int(np.ceil(np.linalg.norm(pb - pa) * 2)))
        samples = pa + (pb - pa) * np.linspace(0, 1, n)[:, None]
        if clear(samples).all():
            length = float(np.linalg.norm(pb - pa)) * grid.resolution
            graph.add_edge(int(a), int(b), length=length)
    for n in graph.nodes:
        graph.nodes[n]["xy"] = tuple(float(v) for v in grid.to_world(vertices[n][None])[0])
    for component in list(nx.connected_components(graph)):
        if graph.subgraph(component).size(weight="length") < 1.0:
            graph.remove_nodes_from(component)
    _prune(graph, prune)
    graph = nx.convert_node_labels_to_integers(graph, ordering="sorted")
    return NavGraph(graph, clearance)


def _prune(graph: nx.Graph, prune: float) -> None:
    """Remove dead-end branches (leaf to the nearest junction) shorter than `prune` metres."""
    for _ in range(4):
        removed = False
        for leaf in [n for n in graph.nodes if graph.degree(n) == 1]:
            if leaf not in graph or graph.degree(leaf) != 1:
                continue
            branch, length, prev, node = [leaf], 0.0, None, leaf
            while True:
                nxt = [m for m in graph.neighbors(node) if m != prev]
                if len(nxt) != 1:
                    break
                length += graph.edges[node, nxt[0]]["length"]
                prev, node = node, nxt[0]
                if graph.degree(node) != 2:
                    break
                branch.append(node)
            if graph.degree(node) >= 3 and length < prune:
                graph.remove_nodes_from(branch)
                removed = True
        if not removed:
            break
