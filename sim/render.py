"""Render a building from a pose: the RGB image and every door's visible pixels.

Up to three passes share one MuJoCo renderer: RGB; segmentation with the doorway fills shown
(the visible part of each doorway itself, which for an open door is the room beyond, plus every
panel and frame in front of them); and, only when an open doorway is in view, segmentation of
the scene as drawn (door panels and frames exactly as visible, also those seen through another
doorway). A door's visible extent is the union of its pixels in the two segmentation passes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.camera import PinholeCamera, Pose
from sim.lighting import Lighting
from sim.scene import FILL_GROUP, MAX_ACTIVE_LIGHTS, Scene

GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)


@dataclass(frozen=True)
class DoorView:
    """One door's visible extent in an image: box (x1, y1, x2, y2 px) and pixel count."""

    door_id: int
    box: tuple[int, int, int, int]
    pixels: int


class SceneRenderer:
    """Off-screen renderer of one scene; call `close()` when done (OSMesa needs it)."""

    def __init__(self, scene: Scene, camera: PinholeCamera = PinholeCamera()):
        self.scene, self.camera = scene, camera
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        self.cam_id = self.model.camera("robot").id
        self.model.cam_fovy[self.cam_id] = camera.fovy
        self.renderer = mujoco.Renderer(self.model, camera.height, camera.width)
        self.opt_scene = mujoco.MjvOption()
        self.opt_scene.geomgroup[FILL_GROUP] = 0
        self.opt_fill = mujoco.MjvOption()
        self.opt_fill.geomgroup[FILL_GROUP] = 1
        # Rays see what the camera sees: the doorway fills are not there.
        self.ray_groups = np.ones(6, dtype=np.uint8)
        self.ray_groups[FILL_GROUP] = 0
        self.base_diffuse = self.model.light_diffuse.copy()
        self.light_pos = np.array([li.pos for li in scene.lights]).reshape(-1, 3)
        self.lit = np.ones(len(scene.lights), dtype=bool)
        self.open = np.zeros(len(scene.building.doors), dtype=bool)
        # Door id of every panel, frame and fill geom (-1 for the rest).
        self.geom_any = np.maximum(scene.geom_door, scene.geom_fill)
        self.set_lighting(None)

    def set_doors(self, angles_deg: np.ndarray) -> None:
        """Each door's opening angle in degrees (0 = closed), [ndoors]."""
        angles = np.radians(np.asarray(angles_deg, dtype=np.float64))
        self.open = angles > 0
        self.data.qpos[self.scene.door_qpos] = self.scene.door_sign * angles
        mujoco.mj_kinematics(self.model, self.data)

    def set_lighting(self, lighting: Lighting | None) -> None:
        m = self.model
        if lighting is None:
            ambient, head, intensity, dark = 0.25, 0.25, 0.8, frozenset()
        else:
            ambient, head, intensity, dark = (lighting.ambient, lighting.headlight,
                                              lighting.intensity, lighting.dark_spaces)
        m.vis.headlight.ambient[:] = ambient
        m.vis.headlight.diffuse[:] = head
        m.light_diffuse[:] = self.base_diffuse * intensity
        self.lit = np.array([li.space not in dark for li in self.scene.lights], dtype=bool)

    def _place_camera(self, pose: Pose) -> None:
        m = self.model
        m.cam_pos[self.cam_id] = (pose.x, pose.y, pose.height)
        m.cam_quat[self.cam_id] = self.camera.quaternion(pose)
        # Only 8 lights are drawn at once: keep the lit ones nearest the camera.
        if len(self.light_pos):
            dist = np.hypot(self.light_pos[:, 0] - pose.x, self.light_pos[:, 1] - pose.y)
            dist[~self.lit] = np.inf
            order = np.argsort(dist, kind="stable")[:MAX_ACTIVE_LIGHTS]
            active = np.zeros(len(dist), dtype=np.uint8)
            active[order[np.isfinite(dist[order])]] = 1
            m.light_active[[li.light_id for li in self.scene.lights]] = active
        mujoco.mj_kinematics(m, self.data)
        mujoco.mj_camlight(m, self.data)

    def render(self, pose: Pose) -> tuple[np.ndarray, list[DoorView]]:
        """RGB [H, W, 3] uint8 and the doors visible from `pose` (any size; filter afterwards)."""
        return self.image(pose), self.door_views(pose)

    def image(self, pose: Pose) -> np.ndarray:
        """The RGB view [H, W, 3] uint8 from `pose`."""
        self._place_camera(pose)
        r = self.renderer
        r.update_scene(self.data, camera=self.cam_id, scene_option=self.opt_scene)
        return r.render().copy()

    def door_views(self, pose: Pose) -> list[DoorView]:
        """Every door visible from `pose`: one segmentation pass, two when an open doorway shows."""
        return self.door_pixels(pose)[0]

    def door_pixels(self, pose: Pose) -> tuple[list[DoorView], np.ndarray]:
        """`door_views` and the door id of every pixel [H, W] (-1 where no door): its panel,
        frame or doorway, what a composite pastes."""
        self._place_camera(pose)
        r = self.renderer
        r.enable_segmentation_rendering()
        try:
            r.update_scene(self.data, camera=self.cam_id, scene_option=self.opt_fill)
            seg = r.render()
            through = self._lookup(seg, self.geom_any)
            fills = self._lookup(seg, self.scene.geom_fill)
            # An open doorway's fill hides what lies beyond it, other doors' frames and panels
            # too: look again without fills. Behind a closed door's fill is its own panel.
            if self.open[np.unique(fills[fills >= 0])].any():
                r.update_scene(self.data, camera=self.cam_id, scene_option=self.opt_scene)
                seen = self._lookup(r.render(), self.scene.geom_door)
            else:
                seen = through
        finally:
            r.disable_segmentation_rendering()
        return self._door_views(seen, through), np.where(seen >= 0, seen, through)

    @staticmethod
    def _lookup(seg: np.ndarray, table: np.ndarray) -> np.ndarray:
        """Per-pixel door id [H, W] (-1 where no door) from a segmentation image [H, W, 2]."""
        ids, types = seg[..., 0], seg[..., 1]
        valid = (types == GEOM) & (ids >= 0) & (ids < len(table))
        out = np.full(ids.shape, -1, dtype=np.int32)
        out[valid] = table[ids[valid]]
        return out

    @staticmethod
    def _door_views(seen: np.ndarray, through: np.ndarray) -> list[DoorView]:
        views = []
        present = np.bincount(seen.ravel() + 1)[1:].nonzero()[0]
        if seen is not through:
            present = np.union1d(present, np.bincount(through.ravel() + 1)[1:].nonzero()[0])
        for door_id in present:
            mask = (seen == door_id) | (through == door_id)
            rows = np.flatnonzero(mask.any(axis=1))
            cols = np.flatnonzero(mask.any(axis=0))
            views.append(DoorView(int(door_id), (int(cols[0]), int(rows[0]), int(cols[-1]) + 1,
                                                 int(rows[-1]) + 1), int(mask.sum())))
        return views

    def forward_clearance(self, pose: Pose) -> float:
        """Distance (m) to the first surface straight ahead of the camera (inf when none)."""
        rot = self.camera.rotation(pose)
        start = np.array([pose.x, pose.y, pose.height])
        hit = np.array([-1], dtype=np.int32)
        best = math.inf
        for tilt in (-0.35, 0.0, 0.35):  # centre and both sides of the view
            direction = -rot[:, 2] + tilt * rot[:, 0]
            direction /= np.linalg.norm(direction)
            d = mujoco.mj_ray(self.model, self.data, start, direction, self.ray_groups, 1, -1, hit)
            if d >= 0:
                best = min(best, d)
        return best

    def close(self) -> None:
        self.renderer.close()
