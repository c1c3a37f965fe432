"""The map view: the occupancy grid in 3-D, a camera frustum at each capture's pose.

Frustums are coloured by label state; clicking one opens that capture in the labelling tab.
An environment has a map when its occupancy grid (`map.png` + `map.yaml`, as `doorqual
simulate` writes them) is kept under `reports/maps/<environment id>/` of the data directory
(`app.demo` puts the demo building's there) and its captures carry poses.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import numpy as np
import viser
import yaml
from PIL import Image

from app.ui.geometry import ImagePlane, camera_distance
from storage import Store
from storage.records import Environment

MAP_ORIGIN = np.array([100.0, 0.0, 0.0])  # far from the capture plane: the two never overlap
STATE_RGB = {"labelled": (30, 200, 60), "skipped": (150, 150, 150), "unlabelled": (255, 140, 0)}


def map_dir(store: Store, env_id: int) -> Path:
    return store.data_dir / "reports" / "maps" / str(env_id)


def load_map(store: Store, env_id: int) -> tuple[np.ndarray, float, tuple[float, float]] | None:
    """(grid as RGB uint8 [H, W, 3], metres per cell, (origin x, origin y)) or None."""
    folder = map_dir(store, env_id)
    if not (folder / "map.png").exists() or not (folder / "map.yaml").exists():
        return None
    meta = yaml.safe_load((folder / "map.yaml").read_text())
    grid = np.asarray(Image.open(folder / "map.png").convert("RGB"))
    origin = meta.get("origin", [0.0, 0.0, 0.0])
    return grid, float(meta["resolution"]), (float(origin[0]), float(origin[1]))


def frustum_wxyz(yaw: float) -> np.ndarray:
    """Orientation of a camera looking along map yaw `yaw` over the map plane (image y down)."""
    c, s = math.cos(yaw), math.sin(yaw)
    rotation = np.array([[s, 0.0, c], [c, 0.0, -s], [0.0, 1.0, 0.0]])
    return viser.transforms.SO3.from_matrix(rotation).wxyz


class MapView:
    """The map controls of one client: a button to show the map over the canvas and back."""

    def __init__(self, client: viser.ClientHandle, store: Store, canvas,
                 open_capture: Callable[[int], None]) -> None:
        self.client, self.store, self.canvas, self.open_capture = client, store, canvas, open_capture
        self.env: Environment | None = None
        self.shown = False
        self.status = client.gui.add_markdown("_No map for this environment._")
        self.toggle = client.gui.add_button("Show the map", disabled=True)
        self.toggle.on_click(lambda _event: self.hide() if self.shown else self.show())

    def set_environment(self, env: Environment) -> None:
        self.hide()
        self.env = env
        has_map = map_dir(self.store, env.id).joinpath("map.png").exists()
        posed = sum(1 for c in self.store.captures(env.id) if c.pose is not None)
        self.toggle.disabled = not (has_map and posed)
        self.status.content = (f"Map with {posed} capture poses: frustums green = labelled, "
                               "orange = to do; click one to open it." if has_map and posed
                               else "_No map (or no poses) for this environment._")

    def show(self) -> None:
        loaded = load_map(self.store, self.env.id) if self.env else None
        if loaded is None:
            return
        grid, resolution, (ox, oy) = loaded
        h, w = grid.shape[:2]
        scale = 1.0 / max(w, h)  # the map is one world unit across, like the capture
        scene = self.client.scene
        with self.client.atomic():
            scene.add_image("/map/grid", grid, w * scale, h * scale, position=MAP_ORIGIN,
                            cast_shadow=False, receive_shadow=False)
            for cap in self.store.captures(self.env.id):
                if cap.pose is None:
                    continue
                x, y, yaw = cap.pose
                col, row = (x - ox) / resolution, h - (y - oy) / resolution
                position = MAP_ORIGIN + np.array([(col - w / 2) * scale, (row - h / 2) * scale, -0.01])
                frustum = scene.add_camera_frustum(
                    f"/map/capture_{cap.id}", fov=math.radians(60), aspect=cap.width / cap.height,
                    scale=0.012, thickness=1.5, thickness_units="screen", color=STATE_RGB.get(cap.state, (255, 140, 0)),
                    wxyz=frustum_wxyz(yaw), position=position)
                frustum.on_click(self._opener(cap.id))
            # Start looking straight down at the whole map (like the capture); it may orbit now.
            self.canvas.fixed = False
            cam = self.client.camera
            d = camera_distance(ImagePlane.for_image(w, h), cam.fov, cam.aspect)
            cam.up_direction = (0.0, -1.0, 0.0)
            cam.look_at = MAP_ORIGIN
            cam.position = MAP_ORIGIN + np.array([0.0, 0.0, -d])
            cam.look_at = MAP_ORIGIN
        self.shown = True
        self.toggle.label = "Back to labelling"

    def hide(self) -> None:
        if not self.shown:
            return
        self.client.scene.remove_by_name("/map")
        self.shown = False
        self.toggle.label = "Show the map"
        self.canvas.fixed = True
        self.canvas.fit()

    def _opener(self, capture_id: int):
        async def on_click(_event) -> None:
            self.hide()
            self.open_capture(capture_id)
        return on_click
