"""Tightening a rough box onto a door's edges (labeling/tighten.py), on drawn doors with known edges."""
import cv2
import numpy as np
import pytest

from labeling import Box, DoorStatus
from labeling.tighten import MAX_MOVE_PX, tighten_box

W, H = 320, 240
DOOR = Box(100, 40, 160, 200, DoorStatus.CLOSED)  # the frame's outer edges
FRAME_PX = 7  # the frame's width: its inner edges are a second, parallel set of edges


def wall(seed: int = 0) -> np.ndarray:
    """A plastered wall: a soft shading, grain, and JPEG's blocks, with no straight edge."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    shade = 12 * np.sin(xx / 37.0) * np.cos(yy / 29.0)
    base = np.array([196, 184, 166])[None, None, :] + shade[..., None]
    grain = cv2.GaussianBlur(rng.normal(0, 9, (H, W, 3)).astype(np.float32), (0, 0), 0.8)
    img = np.clip(base + grain, 0, 255).astype(np.uint8)
    return cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])[1], cv2.IMREAD_COLOR)


def door_on_wall(door: Box = DOOR, seed: int = 0) -> np.ndarray:
    """`wall` with a brown frame, its outer edges at `door`, and a white panel inside it (so
    the frame-to-panel edge is the stronger one), standing on a dark floor (the panel reaches
    the floor, as a door's does)."""
    img = wall(seed)
    x1, y1, x2, y2 = int(door.x1), int(door.y1), int(door.x2), int(door.y2)
    img[y2:] = (70, 95, 105)
    cv2.rectangle(img, (x1, y1), (x2 - 1, y2 - 1), (60, 90, 130), -1)  # BGR; last pixel inclusive
    cv2.rectangle(img, (x1 + FRAME_PX, y1 + FRAME_PX), (x2 - 1 - FRAME_PX, y2 - 1), (238, 240, 242), -1)
    noisy = np.clip(img.astype(np.int16) + np.random.default_rng(seed + 1).integers(-5, 6, img.shape), 0, 255)
    jpeg = cv2.imencode(".jpg", noisy.astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 85])[1]
    return cv2.cvtColor(cv2.imdecode(jpeg, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def sides(box: Box) -> np.ndarray:
    return np.array([box.x1, box.y1, box.x2, box.y2])


def moved(a: Box, b: Box) -> float:
    return float(np.abs(sides(a) - sides(b)).max())


@pytest.mark.parametrize("seed", range(6))
def test_a_noisy_box_lands_on_the_frames_outer_edges(seed):
    rgb = door_on_wall(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(20):
        # off by up to 6 px each way: inwards that puts the frame's inner edge within reach too
        rough = Box(*(sides(DOOR) + rng.uniform(-6, 6, 4)), DoorStatus.OPEN, "prelabel")
        fitted = tighten_box(rough, rgb)
        assert np.abs(sides(fitted) - sides(DOOR)).max() <= 1.0, (rough, fitted)
        assert moved(rough, fitted) <= MAX_MOVE_PX
        assert fitted.status == DoorStatus.OPEN and fitted.source == "prelabel"


@pytest.mark.parametrize("limit", [2.0, 3.5, 5.0])
def test_no_side_moves_more_than_the_limit(limit):
    rgb = door_on_wall()
    rng = np.random.default_rng(int(limit * 10))
    for _ in range(40):
        rough = Box(*(sides(DOOR) + rng.uniform(-12, 12, 4)), DoorStatus.CLOSED)
        fitted = tighten_box(rough, rgb, max_move=limit)
        assert moved(rough, fitted) <= limit + 1e-9, (rough, fitted)
    far = Box(*(sides(DOOR) + (-limit - 2, -limit - 2, limit + 2, limit + 2)), DoorStatus.CLOSED)
    assert tighten_box(far, rgb, max_move=limit) == far  # the edges are out of reach: it stays


def test_a_box_with_no_edge_nearby_stays():
    rgb = door_on_wall()
    on_the_wall = Box(200.5, 60.25, 290, 180.75, DoorStatus.CLOSED)  # far from the door and the border
    assert tighten_box(on_the_wall, rgb) == on_the_wall
    assert tighten_box(on_the_wall, wall(seed=3)) == on_the_wall


def test_only_the_sides_near_an_edge_move():
    rgb = door_on_wall()
    # right side 4 px off the door's edge; the others out on the bare wall, beyond reach
    rough = Box(DOOR.x1 - 20, DOOR.y1 - 20, DOOR.x2 + 4, DOOR.y2 + 20, DoorStatus.CLOSED)
    assert tighten_box(rough, rgb) == Box(rough.x1, rough.y1, DOOR.x2, rough.y2, DoorStatus.CLOSED)


def test_a_door_cut_by_the_picture_ends_at_the_border():
    cut = Box(0, 0, 70, 180, DoorStatus.CLOSED)
    rgb = door_on_wall(cut)
    rough = Box(5.5, 3.0, 73.0, 176.5, DoorStatus.CLOSED)
    assert tighten_box(rough, rgb) == cut
