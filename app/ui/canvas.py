"""The 2-D canvas inside viser's 3-D scene, for one client: the image, the boxes, a fixed camera.

The capture is a textured plane (see `geometry.ImagePlane`); the camera looks straight at it
from -Z and is put back whenever it drifts (viser has no way to lock orbit, pan or zoom), so a
resize, a wheel turn or a stray key never leaves the image tilted or moved.
"""
from __future__ import annotations

import numpy as np
import viser

from labeling import Box, DoorStatus
from app.ui import geometry
from app.ui.geometry import ImagePlane

# The paper's colours: open green, closed red; suggestions dashed in the same colours.
STATUS_RGB = {DoorStatus.CLOSED: (230, 40, 40), DoorStatus.OPEN: (30, 200, 60)}
CORNER_RGB = (255, 255, 255)
LINE_PX = 4.0
BOX_Z = -0.002  # boxes float just in front of the picture (the camera is at -Z)
HIT_SCREEN_PX = 8.0  # how close (in screen pixels) a click must be to an outline to pick it


class Canvas:
    """Draws one session's image and boxes into `client.scene` and keeps the camera on it."""

    def __init__(self, client: viser.ClientHandle) -> None:
        self.client = client
        self.plane: ImagePlane | None = None
        self.image: viser.ImageHandle | None = None
        self.fixed = True  # False while the map view lets the camera roam
        self._image_size: tuple[int, int] | None = None
        self._drawn: dict[str, bytes] = {}  # what each overlay node shows: skip resending it
        self._overlays: dict[str, viser.LineSegmentsHandle] = {}
        client.camera.on_update(self._keep_fitted)

    # ---------------------------------------------------------------- camera
    def camera_pose(self) -> tuple[np.ndarray, np.ndarray]:
        d = geometry.camera_distance(self.plane, self.client.camera.fov, self.client.camera.aspect)
        return np.array([0.0, 0.0, -d]), np.zeros(3)

    def fit(self) -> None:
        if self.plane is None:
            return
        cam = self.client.camera
        position, look_at = self.camera_pose()
        with self.client.atomic():
            cam.up_direction = (0.0, -1.0, 0.0)
            cam.look_at = look_at
            cam.position = position
            cam.look_at = look_at

    def _keep_fitted(self, camera: viser.CameraHandle) -> None:
        if not self.fixed or self.plane is None:
            return
        position, look_at = self.camera_pose()
        drift = (np.linalg.norm(np.asarray(camera.position) - position)
                 + np.linalg.norm(np.asarray(camera.look_at) - look_at)
                 + np.linalg.norm(np.asarray(camera.up_direction) - (0.0, -1.0, 0.0)))
        if drift > 1e-4:
            self.fit()

    def tolerance(self) -> float:
        """HIT_SCREEN_PX screen pixels, in pixels of the image (for hit tests)."""
        cam = self.client.camera
        d = float(np.linalg.norm(np.asarray(cam.position) - np.asarray(cam.look_at))) or 1.0
        visible_h = 2.0 * d * np.tan(cam.fov / 2.0)
        screen_h = max(cam.image_height, 1)
        return HIT_SCREEN_PX * visible_h / screen_h * self.plane.px_per_world()

    # ---------------------------------------------------------------- drawing
    def show_image(self, rgb: np.ndarray) -> viser.ImageHandle:
        """Put `rgb` (HxWx3 uint8) on the canvas; returns the clickable image node."""
        h, w = rgb.shape[:2]
        if self.image is not None and self._image_size == (w, h):
            self.image.image = rgb
            return self.image
        self.plane = ImagePlane.for_image(w, h)
        self._image_size = (w, h)
        self.image = self.client.scene.add_image(
            "/capture", rgb, self.plane.render_width, self.plane.render_height,
            format="jpeg", jpeg_quality=90, cast_shadow=False, receive_shadow=False)
        self.fit()
        return self.image

    def draw(self, boxes: list[Box], *, selected: int | None, suggestions: list[Box],
             first_corner: tuple[float, float] | None, preview: Box | None, hidden: bool) -> None:
        """Redraw every overlay in one go (one node per kind keeps the browser fast)."""
        plane = self.plane
        if plane is None:
            return
        solid, solid_rgb, dashed, dashed_rgb, marks, chosen = [], [], [], [], [], []
        if not hidden:
            for i, box in enumerate(boxes):
                rgb = STATUS_RGB[box.status]
                for seg in geometry.outline_segments(box, plane, BOX_Z):
                    if i == selected:
                        chosen.append(seg)
                    else:
                        solid.append(seg)
                        solid_rgb.append((rgb, rgb))
            for box in suggestions:
                dash = max(plane.width, plane.height) / 100.0
                for seg in geometry.outline_segments(box, plane, BOX_Z, dash_px=dash):
                    dashed.append(seg)
                    dashed_rgb.append((STATUS_RGB[box.status],) * 2)
            if selected is not None and selected < len(boxes):
                for u, v in geometry.corners(boxes[selected]):
                    marks.extend(_cross(plane, u, v))
            if preview is not None:
                for seg in geometry.outline_segments(preview, plane, BOX_Z, dash_px=plane.width / 200.0):
                    marks.append(seg)
        if first_corner is not None:
            marks.extend(_cross(plane, *first_corner))
        marks_rgb = [(CORNER_RGB, CORNER_RGB)] * len(marks)
        chosen_rgb = [(STATUS_RGB[boxes[selected].status],) * 2] * len(chosen) if chosen else []
        with self.client.atomic():
            self._segments("/boxes", solid, solid_rgb, LINE_PX)
            self._segments("/selected", chosen, chosen_rgb, 2 * LINE_PX)
            self._segments("/suggestions", dashed, dashed_rgb, LINE_PX)
            self._segments("/marks", marks, marks_rgb, 2.0)

    def _segments(self, name: str, segments, colours, width: float) -> None:
        """Show `segments` in the overlay node `name`: its arrays are updated in place (making a
        new node costs the browser far more), an empty overlay is hidden."""
        points = np.asarray(segments, dtype=np.float32).reshape(-1, 2, 3)
        rgb = np.asarray(colours, dtype=np.uint8).reshape(-1, 2, 3)
        key = points.tobytes() + rgb.tobytes()
        if self._drawn.get(name) == key:  # unchanged: every message costs the browser a frame
            return
        self._drawn[name] = key
        node = self._overlays.get(name)
        if not len(points):
            if node is not None:
                node.visible = False
            return
        if node is None:
            self._overlays[name] = self.client.scene.add_line_segments(
                name, points, rgb, thickness=width, thickness_units="screen")
            return
        node.points = points
        node.colors = rgb
        node.visible = True


def _cross(plane: ImagePlane, u: float, v: float, half_px: float | None = None):
    """Two short segments marking pixel (u, v) (a corner handle or the first click of a box)."""
    half = half_px if half_px is not None else max(plane.width, plane.height) / 80.0
    return [(plane.pixel_to_world(u - half, v, BOX_Z), plane.pixel_to_world(u + half, v, BOX_Z)),
            (plane.pixel_to_world(u, v - half, BOX_Z), plane.pixel_to_world(u, v + half, BOX_Z))]
