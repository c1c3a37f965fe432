"""Occupancy grid of a floor (5 cm cells), in the format of a ROS map server (map.png + map.yaml).

`occupancy_from_scene` takes horizontal cross-sections of the building's geometry up to 1 m
(the paper's code cuts every 0.10 m up to 1 m), with door panels left out: a door is a way
through, whatever state it is in during one capture session.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import mujoco
import numpy as np
import yaml
from PIL import Image

from sim.errors import SimError

OCCUPIED, UNKNOWN, FREE = 0, 205, 254     # map_server's trinary image values
RESOLUTION = 0.05


@dataclass
class OccupancyGrid:
    """`cells` uint8 [H, W] (OCCUPIED / FREE / UNKNOWN), row 0 at the top (largest y).

    `origin` is the world (x, y) of the lower-left corner of the lower-left cell, as in map.yaml.
    """

    cells: np.ndarray
    resolution: float = RESOLUTION
    origin: tuple[float, float] = (0.0, 0.0)

    @property
    def free(self) -> np.ndarray:
        return self.cells == FREE

    @property
    def shape(self) -> tuple[int, int]:
        return self.cells.shape  # type: ignore[return-value]

    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """World points [N, 2] -> (row, col) [N, 2] float cell coordinates (centres at .5)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        col = (xy[:, 0] - self.origin[0]) / self.resolution
        row = self.shape[0] - (xy[:, 1] - self.origin[1]) / self.resolution
        return np.stack([row, col], axis=1)

    def to_world(self, rc: np.ndarray) -> np.ndarray:
        """(row, col) [N, 2] float cell coordinates -> world points [N, 2]."""
        rc = np.atleast_2d(np.asarray(rc, dtype=np.float64))
        x = self.origin[0] + rc[:, 1] * self.resolution
        y = self.origin[1] + (self.shape[0] - rc[:, 0]) * self.resolution
        return np.stack([x, y], axis=1)

    def clearance(self) -> np.ndarray:
        """float32 [H, W]: metres from each free cell to the nearest cell that is not free."""
        free = self.free.astype(np.uint8)
        return cv2.distanceTransform(free, cv2.DIST_L2, 5) * self.resolution

    def save(self, folder: Path, stem: str = "map") -> Path:
        """Write `stem`.png and `stem`.yaml; returns the yaml path."""
        folder = Path(folder)
        Image.fromarray(self.cells).save(folder / f"{stem}.png")
        meta = {"image": f"{stem}.png", "resolution": self.resolution,
                "origin": [round(self.origin[0], 4), round(self.origin[1], 4), 0.0],
                "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196, "mode": "trinary"}
        path = folder / f"{stem}.yaml"
        path.write_text(yaml.safe_dump(meta, sort_keys=False))
        return path

    @classmethod
    def load(cls, yaml_path: str | Path) -> "OccupancyGrid":
        """Read any map_server map (trinary thresholds applied to the image's greys)."""
        yaml_path = Path(yaml_path)
        if not yaml_path.is_file():
            raise SimError(f"map file {yaml_path} does not exist: give the path of a map.yaml")
        try:
            meta = yaml.safe_load(yaml_path.read_text())
            image_path = yaml_path.parent / meta["image"]
            resolution = float(meta["resolution"])
            origin = (float(meta["origin"][0]), float(meta["origin"][1]))
            if meta["origin"][2] not in (0, 0.0):
                raise SimError(f"{yaml_path}: rotated map origins are not supported; set yaw 0")
            negate = int(meta.get("negate", 0))
            occ, free = float(meta.get("occupied_thresh", 0.65)), float(meta.get("free_thresh", 0.196))
        except SimError:
            raise
        except (yaml.YAMLError, KeyError, TypeError, ValueError, IndexError) as error:
            raise SimError(f"{yaml_path} is not a map_server map.yaml ({error}): it needs image, "
                           "resolution and origin") from None
        if not image_path.is_file():
            raise SimError(f"{yaml_path} names image {meta['image']}, which does not exist")
        if not (resolution > 0 and math.isfinite(resolution)):
            raise SimError(f"{yaml_path}: resolution must be a positive number of metres per cell")
        try:
            grey = np.asarray(Image.open(image_path).convert("L"), dtype=np.float64)
        except OSError as error:
            raise SimError(f"cannot read map image {image_path}: {error}") from None
        p = grey / 255.0 if negate else (255.0 - grey) / 255.0
        cells = np.full(grey.shape, UNKNOWN, dtype=np.uint8)
        cells[p > occ] = OCCUPIED
        cells[p < free] = FREE
        return cls(cells, resolution, origin)


def occupancy_from_scene(scene, resolution: float = RESOLUTION, top: float = 1.0) -> OccupancyGrid:
    """Rasterise every geom that reaches the 0..`top` m slab, door panels and fills excepted."""
    model = scene.model
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    x0, y0, x1, y1 = scene.building.bounds
    margin = 0.5
    origin = (x0 - margin, y0 - margin)
    width = int(math.ceil((x1 - x0 + 2 * margin) / resolution))
    height = int(math.ceil((y1 - y0 + 2 * margin) / resolution))
    grid = OccupancyGrid(np.full((height, width), UNKNOWN, dtype=np.uint8), resolution, origin)
    inside = grid.to_cell(np.array([[x0, y1], [x1, y0]]))
    r0, c0 = np.floor(inside[0]).astype(int)
    r1, c1 = np.ceil(inside[1]).astype(int)
    grid.cells[r0:r1, c0:c1] = FREE
    occupied = np.zeros((height, width), dtype=np.uint8)
    box = int(mujoco.mjtGeom.mjGEOM_BOX)
    skip = (scene.geom_fill >= 0) | np.isin(model.geom_bodyid, _door_bodies(scene))
    for g in range(model.ngeom):
        if skip[g] or model.geom_type[g] != box:
            continue
        half = model.geom_size[g]
        centre = data.geom_xpos[g]
        rot = data.geom_xmat[g].reshape(3, 3)
        reach_z = np.abs(rot[2]) @ half
        if centre[2] + reach_z < 0.02 or centre[2] - reach_z > top:
            continue
        corners = np.array([[sx * half[0], sy * half[1], 0.0] for sx, sy in
                            ((-1, -1), (1, -1), (1, 1), (-1, 1))]) @ rot.T + centre
        rc = grid.to_cell(corners[:, :2])
        pts = np.round(rc[:, ::-1] * 8).astype(np.int32)   # (col, row), 3 fractional bits
        cv2.fillConvexPoly(occupied, pts, 1, lineType=cv2.LINE_8, shift=3)
    grid.cells[occupied > 0] = OCCUPIED
    # Clean the free space (the paper: erosion then dilation) so specks do not make graph nodes.
    free = cv2.morphologyEx(grid.free.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    grid.cells[(grid.cells == FREE) & (free == 0)] = OCCUPIED
    return grid


def _door_bodies(scene) -> np.ndarray:
    model = scene.model
    return np.array([model.body(f"door{d.id}").id for d in scene.building.doors], dtype=np.int64)
