"""Plain geometry of the labelling canvas: rays to pixels, hit tests, moving and resizing boxes.

The capture is shown as a textured plane in the viser scene (`scene.add_image`): centred at the
origin, in the plane z = 0, local +X = image right, +Y = image down, facing -Z. `ImagePlane`
maps between that plane's world coordinates and pixels of the original image. Nothing here
knows about viser or the browser, so it is all unit-tested directly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from labeling import Box

# Corners of a box, in the order `corners()` returns them; also the names `handle_at` returns.
CORNERS = ("top_left", "top_right", "bottom_right", "bottom_left")
MIN_SIDE_PX = 2.0  # a box thinner than this is a mis-click, not a door


@dataclass(frozen=True)
class ImagePlane:
    """An image of `width` x `height` pixels drawn `render_width` x `render_height` world units."""

    width: int
    height: int
    render_width: float
    render_height: float

    @classmethod
    def for_image(cls, width: int, height: int) -> "ImagePlane":
        """The plane we render: the longer side is 1 world unit (keeps the camera maths scale-free)."""
        longer = float(max(width, height))
        return cls(width, height, width / longer, height / longer)

    def world_to_pixel(self, x: float, y: float) -> tuple[float, float]:
        """World (x, y) on the plane -> pixel (u, v) of the original image (may lie outside it)."""
        u = (x / self.render_width + 0.5) * self.width
        v = (y / self.render_height + 0.5) * self.height
        return u, v

    def pixel_to_world(self, u: float, v: float, z: float = 0.0) -> tuple[float, float, float]:
        """Pixel (u, v) -> world (x, y, z) on (or just in front of) the plane."""
        return ((u / self.width - 0.5) * self.render_width,
                (v / self.height - 0.5) * self.render_height, z)

    def ray_to_pixel(self, origin: Sequence[float], direction: Sequence[float]) -> tuple[float, float] | None:
        """Where a click ray meets the image plane, in pixels; None if it runs parallel or away."""
        oz, dz = float(origin[2]), float(direction[2])
        if abs(dz) < 1e-12:
            return None
        t = -oz / dz
        if t < 0:
            return None
        return self.world_to_pixel(float(origin[0]) + t * float(direction[0]),
                                   float(origin[1]) + t * float(direction[1]))

    def contains(self, u: float, v: float) -> bool:
        return 0.0 <= u <= self.width and 0.0 <= v <= self.height

    def clamp(self, u: float, v: float) -> tuple[float, float]:
        return min(max(u, 0.0), float(self.width)), min(max(v, 0.0), float(self.height))

    def px_per_world(self) -> float:
        return self.width / self.render_width


def camera_distance(plane: ImagePlane, fov: float, aspect: float, margin: float = 1.02) -> float:
    """Distance from the plane at which a camera of vertical `fov` (radians) and `aspect`
    (width / height) shows the whole image as large as possible (letterboxed, never cropped)."""
    half = math.tan(fov / 2.0)
    need_h = plane.render_height / 2.0 / half
    need_w = plane.render_width / 2.0 / (half * max(aspect, 1e-6))
    return max(need_h, need_w) * margin


def box_from_corners(a: tuple[float, float], b: tuple[float, float], status, plane: ImagePlane,
                     source: str = "human") -> Box | None:
    """The box spanned by two clicked corners (any order), clamped to the image; None if too thin."""
    (u1, v1), (u2, v2) = plane.clamp(*a), plane.clamp(*b)
    x1, x2 = sorted((u1, u2))
    y1, y2 = sorted((v1, v2))
    if x2 - x1 < MIN_SIDE_PX or y2 - y1 < MIN_SIDE_PX:
        return None
    return Box(x1, y1, x2, y2, status, source=source)


def corners(box: Box) -> list[tuple[float, float]]:
    """[top_left, top_right, bottom_right, bottom_left] in pixels."""
    return [(box.x1, box.y1), (box.x2, box.y1), (box.x2, box.y2), (box.x1, box.y2)]


def handle_at(box: Box, u: float, v: float, tolerance: float) -> str | None:
    """The corner of `box` within `tolerance` pixels of (u, v), nearest first; None if none is."""
    found = nearest_handle([box], u, v, tolerance)
    return None if found is None else found[1]


def on_edge(box: Box, u: float, v: float, tolerance: float) -> bool:
    """Whether (u, v) is within `tolerance` pixels of the outline of `box`."""
    inside_x = box.x1 - tolerance <= u <= box.x2 + tolerance
    inside_y = box.y1 - tolerance <= v <= box.y2 + tolerance
    near_v = min(abs(u - box.x1), abs(u - box.x2)) <= tolerance and inside_y
    near_h = min(abs(v - box.y1), abs(v - box.y2)) <= tolerance and inside_x
    return near_v or near_h


def box_containing(boxes: Sequence[Box], u: float, v: float) -> int | None:
    """Index of the smallest box with (u, v) inside it (edges included), or None: which
    suggestion a click accepts. The smallest, so a door the model also boxed too large (or
    with its neighbour) can still be taken with one click inside it."""
    inside = [i for i, b in enumerate(boxes) if b.x1 <= u <= b.x2 and b.y1 <= v <= b.y2]
    return min(inside, key=lambda i: boxes[i].width * boxes[i].height, default=None)


def nearest_handle(boxes: Sequence[Box], u: float, v: float, tolerance: float) -> tuple[int, str] | None:
    """(index, corner) of the box corner nearest to (u, v) within `tolerance`, or None."""
    found = [(math.hypot(cu - u, cv - v), i, name) for i, b in enumerate(boxes)
             for name, (cu, cv) in zip(CORNERS, corners(b))]
    d, i, name = min(found, default=(math.inf, None, None))
    return (i, name) if d <= tolerance else None


def box_at(boxes: Sequence[Box], u: float, v: float, tolerance: float) -> int | None:
    """Index of the box a click at (u, v) selects, or None.

    A click near an outline picks that box (the smallest when several are near), so a new box
    can be drawn *inside* an existing one without grabbing it (as in the tools technicians know): the
    interior is free for drawing.
    """
    near = [i for i, b in enumerate(boxes) if on_edge(b, u, v, tolerance)]
    if not near:
        return None
    return min(near, key=lambda i: boxes[i].width * boxes[i].height)


def move_box(box: Box, du: float, dv: float, plane: ImagePlane) -> Box:
    """`box` shifted by (du, dv) pixels, stopped at the image border (its size never changes)."""
    du = min(max(du, -box.x1), plane.width - box.x2)
    dv = min(max(dv, -box.y1), plane.height - box.y2)
    return Box(box.x1 + du, box.y1 + dv, box.x2 + du, box.y2 + dv, box.status, source=box.source)


def resize_box(box: Box, corner: str, u: float, v: float, plane: ImagePlane) -> Box:
    """`box` with `corner` dragged to (u, v); the opposite corner stays. Crossing over flips the
    box (x1 < x2 and y1 < y2 always hold); it never gets thinner than MIN_SIDE_PX."""
    if corner not in CORNERS:
        raise ValueError(f"unknown corner {corner!r}; expected one of {', '.join(CORNERS)}")
    u, v = plane.clamp(u, v)
    opposite = corners(box)[(CORNERS.index(corner) + 2) % 4]
    x1, x2 = sorted((u, opposite[0]))
    y1, y2 = sorted((v, opposite[1]))
    if x2 - x1 < MIN_SIDE_PX:
        x1, x2 = (x1, x1 + MIN_SIDE_PX) if x1 + MIN_SIDE_PX <= plane.width else (x2 - MIN_SIDE_PX, x2)
    if y2 - y1 < MIN_SIDE_PX:
        y1, y2 = (y1, y1 + MIN_SIDE_PX) if y1 + MIN_SIDE_PX <= plane.height else (y2 - MIN_SIDE_PX, y2)
    return Box(x1, y1, x2, y2, box.status, source=box.source)


def nudge_box(box: Box, du: float, dv: float, plane: ImagePlane) -> Box:
    """Keyboard move: the same as a drag by (du, dv)."""
    return move_box(box, du, dv, plane)


def outline_segments(box: Box, plane: ImagePlane, z: float, dash_px: float | None = None):
    """Line segments [(p, q), ...] in world coordinates tracing `box`; dashed when `dash_px`."""
    segments = []
    pts = corners(box) + [corners(box)[0]]
    for (u1, v1), (u2, v2) in zip(pts[:-1], pts[1:]):
        if dash_px is None:
            segments.append((plane.pixel_to_world(u1, v1, z), plane.pixel_to_world(u2, v2, z)))
            continue
        length = math.hypot(u2 - u1, v2 - v1)
        steps = max(1, int(length // (2 * dash_px)))
        for k in range(steps):
            s0 = (2 * k) / (2 * steps)
            s1 = (2 * k + 1) / (2 * steps)
            segments.append((plane.pixel_to_world(u1 + (u2 - u1) * s0, v1 + (v2 - v1) * s0, z),
                             plane.pixel_to_world(u1 + (u2 - u1) * s1, v1 + (v2 - v1) * s1, z)))
    return segments
