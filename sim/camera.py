"""The robot camera: a pose on the floor plan and the pinhole model MuJoCo renders with.

Pixel coordinates are continuous with (0, 0) at the top-left corner of the top-left pixel, so a
mask's box is (min col, min row, max col + 1, max row + 1) in the same units as `project`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose:
    """Camera position (m), heading `yaw` (rad, 0 = +x, counter-clockwise), `pitch` (rad, up > 0)."""

    x: float
    y: float
    yaw: float
    height: float
    pitch: float = 0.0


@dataclass(frozen=True)
class PinholeCamera:
    width: int = 320
    height: int = 240
    fovy: float = 46.0      # degrees; with 4:3 pixels the horizontal field is about 59 degrees

    @property
    def focal(self) -> float:
        """Focal length in pixels (square pixels, as MuJoCo renders)."""
        return (self.height / 2) / math.tan(math.radians(self.fovy) / 2)

    @staticmethod
    def rotation(pose: Pose) -> np.ndarray:
        """[3, 3] world-from-camera rotation; columns: right, up, backward (MuJoCo's camera axes)."""
        cy, sy = math.cos(pose.yaw), math.sin(pose.yaw)
        cp, sp = math.cos(pose.pitch), math.sin(pose.pitch)
        forward = np.array([cy * cp, sy * cp, sp])
        right = np.array([sy, -cy, 0.0])
        up = np.cross(right, forward)
        return np.stack([right, up, -forward], axis=1)

    def quaternion(self, pose: Pose) -> np.ndarray:
        """[4] w, x, y, z of `rotation(pose)`, for MuJoCo's cam_quat."""
        import mujoco

        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.rotation(pose).reshape(-1))
        return quat

    def project(self, points: np.ndarray, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """World points [N, 3] -> pixel coordinates [N, 2] (u right, v down) and depth [N] (m).

        Points behind the camera get depth <= 0; their pixel coordinates are meaningless.
        """
        rel = np.asarray(points, dtype=np.float64) - np.array([pose.x, pose.y, pose.height])
        cam = rel @ self.rotation(pose)          # right, up, backward
        depth = -cam[:, 2]
        safe = np.where(np.abs(depth) < 1e-9, 1e-9, depth)
        u = self.width / 2 + self.focal * cam[:, 0] / safe
        v = self.height / 2 - self.focal * cam[:, 1] / safe
        return np.stack([u, v], axis=1), depth
