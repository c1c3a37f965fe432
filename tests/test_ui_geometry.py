"""The canvas geometry: rays to pixels, hit tests, moving and resizing (app/ui/geometry.py)."""
import math

import numpy as np
import pytest

from app.ui import geometry
from app.ui.geometry import ImagePlane
from labeling import Box, DoorStatus

PLANE = ImagePlane.for_image(640, 480)


def camera_ray(pixel, distance=2.0):
    """A ray from a camera in front of the plane (z < 0) through `pixel`."""
    target = np.array(PLANE.pixel_to_world(*pixel))
    origin = np.array([0.1, -0.05, -distance])
    direction = target - origin
    return origin, direction / np.linalg.norm(direction)


@pytest.mark.parametrize("pixel", [(0, 0), (640, 480), (123.25, 401.5), (320, 240)])
def test_ray_through_a_pixel_comes_back_as_that_pixel(pixel):
    origin, direction = camera_ray(pixel)
    u, v = PLANE.ray_to_pixel(origin, direction)
    assert u == pytest.approx(pixel[0], abs=1e-6) and v == pytest.approx(pixel[1], abs=1e-6)


def test_ray_parallel_to_or_away_from_the_plane_hits_nothing():
    assert PLANE.ray_to_pixel((0, 0, -1), (1, 0, 0)) is None
    assert PLANE.ray_to_pixel((0, 0, -1), (0, 0, -1)) is None


def test_plane_keeps_the_image_aspect_and_maps_corners():
    assert PLANE.render_width == 1.0 and PLANE.render_height == pytest.approx(0.75)
    assert PLANE.world_to_pixel(-0.5, -0.375) == pytest.approx((0, 0))
    assert PLANE.world_to_pixel(0.5, 0.375) == pytest.approx((640, 480))


@pytest.mark.parametrize("aspect", [0.5, 4 / 3, 2.5])
def test_camera_distance_shows_the_whole_image_and_fills_one_side(aspect):
    fov = math.radians(50)
    d = geometry.camera_distance(PLANE, fov, aspect, margin=1.0)
    visible_h = 2 * d * math.tan(fov / 2)
    visible_w = visible_h * aspect
    assert visible_h >= PLANE.render_height - 1e-9 and visible_w >= PLANE.render_width - 1e-9
    assert min(visible_h - PLANE.render_height, visible_w - PLANE.render_width) == pytest.approx(0, abs=1e-9)
    assert d > 0


def test_two_corners_in_any_order_make_one_box_clamped_to_the_image():
    box = geometry.box_from_corners((600, 20), (700, -5), DoorStatus.OPEN, PLANE)
    assert (box.x1, box.y1, box.x2, box.y2) == (600, 0, 640, 20) and box.status == DoorStatus.OPEN
    assert geometry.box_from_corners((10, 10), (11, 200), DoorStatus.OPEN, PLANE) is None


def test_click_on_an_outline_selects_the_smallest_box_and_the_inside_stays_free():
    big = Box(100, 100, 400, 400, DoorStatus.CLOSED)
    small = Box(100, 100, 200, 200, DoorStatus.OPEN)
    boxes = [big, small]
    assert geometry.box_at(boxes, 101, 150, tolerance=3) == 1   # on both left edges: the smaller
    assert geometry.box_at(boxes, 399, 300, tolerance=3) == 0
    assert geometry.box_at(boxes, 300, 300, tolerance=3) is None  # inside: free to draw
    assert geometry.box_at(boxes, 500, 300, tolerance=3) is None


def test_handle_at_finds_the_nearest_corner_within_tolerance():
    box = Box(100, 100, 200, 300, DoorStatus.CLOSED)
    assert geometry.handle_at(box, 198, 302, 5) == "bottom_right"
    assert geometry.handle_at(box, 103, 98, 5) == "top_left"
    assert geometry.handle_at(box, 150, 200, 5) is None


def test_a_click_inside_nested_suggestions_takes_the_smallest():
    wide = Box(0, 0, 200, 200, DoorStatus.CLOSED)  # the model boxed two doors as one, first
    door = Box(20, 20, 80, 180, DoorStatus.OPEN)
    assert geometry.box_containing([wide, door], 50, 100) == 1
    assert geometry.box_containing([wide, door], 150, 100) == 0
    assert geometry.box_containing([wide, door], 250, 100) is None


def test_nearest_handle_picks_the_closest_corner_of_all_boxes():
    a, b = Box(0, 0, 100, 100, DoorStatus.CLOSED), Box(103, 0, 200, 100, DoorStatus.OPEN)
    assert geometry.nearest_handle([a, b], 102, 99, 5) == (1, "bottom_left")
    assert geometry.nearest_handle([a, b], 101, 99, 5) == (0, "bottom_right")
    assert geometry.nearest_handle([a, b], 50, 50, 5) is None


def test_move_keeps_the_size_and_stops_at_the_border():
    box = Box(100, 100, 200, 300, DoorStatus.OPEN, source="prelabel")
    moved = geometry.move_box(box, 30, -20, PLANE)
    assert (moved.x1, moved.y1, moved.x2, moved.y2) == (130, 80, 230, 280)
    assert moved.source == "prelabel"
    stuck = geometry.move_box(box, 1000, 1000, PLANE)
    assert (stuck.x2, stuck.y2) == (640, 480) and stuck.width == 100 and stuck.height == 200


def test_resize_moves_one_corner_and_flips_when_crossed():
    box = Box(100, 100, 200, 300, DoorStatus.OPEN)
    r = geometry.resize_box(box, "bottom_right", 250, 350, PLANE)
    assert (r.x1, r.y1, r.x2, r.y2) == (100, 100, 250, 350)
    flipped = geometry.resize_box(box, "top_left", 260, 400, PLANE)
    assert (flipped.x1, flipped.y1, flipped.x2, flipped.y2) == (200, 300, 260, 400)
    thin = geometry.resize_box(box, "top_right", 100.5, 50, PLANE)
    assert thin.width == geometry.MIN_SIDE_PX
    with pytest.raises(ValueError, match="unknown corner"):
        geometry.resize_box(box, "middle", 0, 0, PLANE)


def test_dashed_outline_has_gaps_and_solid_outline_has_four_sides():
    box = Box(0, 0, 100, 100, DoorStatus.OPEN)
    assert len(geometry.outline_segments(box, PLANE, z=-0.001)) == 4
    dashed = geometry.outline_segments(box, PLANE, z=-0.001, dash_px=10)
    assert len(dashed) == 4 * 5
    covered = sum(np.linalg.norm(np.subtract(q, p)) for p, q in dashed)
    assert covered == pytest.approx(0.5 * 4 * 100 / PLANE.px_per_world())
