"""Rendering ground truth on hand-built buildings: exact boxes, occlusion, status, non-doors."""
import json
import math
import os

os.environ.setdefault("MUJOCO_GL", "osmesa")

import numpy as np
import pytest

from sim.building import Building, Door, Furniture, Opening, Space, wall_lines
from sim.camera import PinholeCamera, Pose
from sim.dataset import CaptureConfig, capture_building, doorway_corners, labelled_views
from sim.render import SceneRenderer
from sim.scene import build_scene
from sim.style import random_style

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def row_of_rooms(n_rooms, *, doors=(), passages=(), furniture=(), length=6.0, depth=4.0):
    """Rooms of `length` x `depth` m side by side along x; openings on the walls x = k * length.

    `doors`: (wall index k >= 1, lo, hi, swing); `passages`: (k, lo, hi).
    """
    style = random_style(np.random.default_rng(7))
    spaces = [Space(f"room{i}", "room", i * length, 0.0, (i + 1) * length, depth) for i in range(n_rooms)]
    made_doors = [Door(i, Opening("y", k * length, lo, hi, style.door_height, (f"room{k-1}", f"room{k}")),
                       "lo", swing, 0) for i, (k, lo, hi, swing) in enumerate(doors)]
    made_passages = [Opening("y", k * length, lo, hi, style.ceiling_height, (f"room{k-1}", f"room{k}"))
                     for k, lo, hi in passages]
    return Building("test", "row", style, spaces, wall_lines(spaces, style.wall_thickness),
                    made_doors, made_passages, list(furniture))


@pytest.fixture(scope="module")
def camera():
    return PinholeCamera()


def render(building, pose, angles, camera):
    renderer = SceneRenderer(build_scene(building), camera)
    try:
        renderer.set_doors(np.asarray(angles, dtype=float))
        rgb, views = renderer.render(pose)
        return rgb, labelled_views(building, views, pose, CaptureConfig(camera=camera))
    finally:
        renderer.close()


def test_door_straight_ahead_gets_the_box_the_camera_model_predicts(camera):
    b = row_of_rooms(2, doors=[(1, 1.5, 2.4, 1)])
    pose = Pose(1.5, 1.95, 0.0, 0.7)               # 4.5 m from the wall, facing +x
    rgb, views = render(b, pose, [0.0], camera)
    assert len(views) == 1
    # The frame's outer corners on the face toward the camera (the casing stands proud).
    t = b.style.wall_thickness
    corners = doorway_corners(b)[0].copy()
    corners[:, 0] = 6.0 - (t + 0.03) / 2
    uv, depth = camera.project(corners, pose)
    assert (depth > 0).all()
    x1, y1 = np.clip(uv.min(axis=0), 0, None)
    x2, y2 = np.minimum(uv.max(axis=0), (camera.width, camera.height))
    assert np.allclose(views[0].box, (x1, y1, x2, y2), atol=2.0), (views[0].box, (x1, y1, x2, y2))
    assert rgb.shape == (240, 320, 3) and rgb.std() > 5      # a real picture, not a blank frame


def test_door_behind_a_wall_gets_no_box(camera):
    # The door is in the wall between rooms 1 and 2; the camera in room 0 faces the solid wall.
    b = row_of_rooms(3, doors=[(2, 1.5, 2.4, 1)])
    pose = Pose(3.0, 1.95, 0.0, 0.7)
    uv, depth = camera.project(doorway_corners(b)[0], pose)
    assert (depth > 0).all() and (uv[:, 0] > 0).all() and (uv[:, 0] < camera.width).all()  # in view...
    _, views = render(b, pose, [0.0], camera)
    assert views == []                                                  # ...but hidden


def test_open_and_closed_doors_get_their_status(camera, tmp_path):
    # Two doors side by side in one wall, the first open, the second closed, captured end to end.
    b = row_of_rooms(2, doors=[(1, 0.6, 1.5, 1), (1, 2.5, 3.4, 1)], depth=4.0)
    config = CaptureConfig(camera=camera, spacing=1.5, heights=(0.7,), yaws=8, keep_empty=0.0,
                           door_angles=((95.0, 0.0),))
    summary = capture_building(b, tmp_path, config, (0,))
    coco = json.loads((tmp_path / "annotations.json").read_text())
    status = {a["door_id"]: set() for a in coco["annotations"]}
    for a in coco["annotations"]:
        status[a["door_id"]].add(a["category_id"])
    assert status == {0: {1}, 1: {0}}
    assert summary["open"] > 0 and summary["closed"] > 0
    # In one view of both: facing +x, smaller y lies to the camera's right.
    pose = Pose(1.0, 2.0, 0.0, 0.7)
    _, views = render(b, pose, [95.0, 0.0], camera)
    by_door = {v.door_id: v for v in views}
    assert by_door[0].box[0] > by_door[1].box[0]
    # The open door shows the room beyond: its box is the doorway, not just a panel's edge.
    assert by_door[0].box[2] - by_door[0].box[0] > 40


def test_opening_a_door_changes_its_pixels_not_its_doorway(camera):
    b = row_of_rooms(2, doors=[(1, 1.5, 2.4, -1)])
    pose = Pose(2.0, 1.95, 0.0, 0.7)
    rgb_closed, closed = render(b, pose, [0.0], camera)
    rgb_open, opened = render(b, pose, [100.0], camera)
    assert len(closed) == 1 and len(opened) == 1
    # Swung toward the camera the panel sticks out of the doorway: the box grows, never shrinks.
    c, o = closed[0].box, opened[0].box
    assert o[0] <= c[0] + 1 and o[2] >= c[2] - 1 and (o[2] - o[0]) > (c[2] - c[0])
    assert np.abs(rgb_closed.astype(int) - rgb_open.astype(int)).mean() > 1.0


def test_passage_and_wardrobe_get_no_box(camera):
    style_rgb = (0.5, 0.35, 0.2)
    wardrobe = Furniture("wardrobe", 3.0, 3.65, -math.pi / 2, 1.4, 0.6, 2.0, style_rgb, True)
    panel = Furniture("wall_panel", 4.5, 3.9, -math.pi / 2, 0.9, 0.03, 2.05, style_rgb, True)
    b = row_of_rooms(2, passages=[(1, 0.8, 2.4)], furniture=[wardrobe, panel])
    scene = build_scene(b)
    renderer = SceneRenderer(scene, camera)
    try:
        pose = Pose(1.2, 1.0, math.radians(30), 0.7)
        rgb, views = renderer.render(pose)
        # Both distractors and the passage are really in the picture.
        renderer.renderer.enable_segmentation_rendering()
        renderer.renderer.update_scene(renderer.data, camera=renderer.cam_id)
        seg = renderer.renderer.render()[..., 0]
        renderer.renderer.disable_segmentation_rendering()
        names = np.array([scene.model.geom(g).name for g in range(scene.model.ngeom)])
        seen = names[np.unique(seg[seg >= 0])]
        assert any(n.startswith("furn0_") for n in seen) and any(n.startswith("furn1_") for n in seen)
        beyond = [n for n in seen if n.startswith("wall") and "lintel" not in n]
        assert beyond  # walls of the next room, seen through the passage
    finally:
        renderer.close()
    assert views == []


def test_near_doors_and_slivers_are_left_out(camera):
    b = row_of_rooms(2, doors=[(1, 1.5, 2.4, 1)])
    # Standing in front of the door at 0.25 m: nearer than 0.3 m, no box.
    _, near = render(b, Pose(5.9 - 0.15, 1.95, 0.0, 0.7), [0.0], camera)
    assert near == []
    # A door 11.5 m away, seen through a wide passage, covers under 3 % of the image: no box;
    # the same door from 4 m does get one.
    far = row_of_rooms(3, doors=[(2, 1.5, 2.4, 1)], passages=[(1, 0.6, 3.4)])
    renderer = SceneRenderer(build_scene(far), camera)
    try:
        renderer.set_doors(np.zeros(1))
        for x, expect in ((0.5, 0), (8.0, 1)):
            pose = Pose(x, 1.95, 0.0, 0.7)
            _, views = renderer.render(pose)
            assert len(views) == 1   # visible either way ...
            kept = labelled_views(far, views, pose, CaptureConfig(camera=camera))
            assert len(kept) == expect  # ... boxed only when big enough
    finally:
        renderer.close()


def test_cheap_visibility_check_never_drops_a_door_the_renderer_keeps(camera):
    # The capture loop skips rendering views the projection check calls empty; on real poses of a
    # generated building, every view with a kept box must pass that check.
    from sim.building import generate_building
    from sim.dataset import _maybe_visible, door_states, panel_segments
    from sim.navgraph import build_navgraph
    from sim.occupancy import occupancy_from_scene
    from sim.poses import poses_at, sample_positions

    b = generate_building(np.random.default_rng([3, 1]), "b")
    scene = build_scene(b)
    positions = sample_positions(build_navgraph(occupancy_from_scene(scene)), 2.5)
    poses = poses_at(positions, 4, (0.7,))
    config = CaptureConfig(camera=camera)
    angles = door_states(b, config, np.random.default_rng(0))
    corners, panels = doorway_corners(b), panel_segments(b, angles)
    min_px = config.min_area * camera.width * camera.height
    renderer = SceneRenderer(scene, camera)
    boxed = 0
    try:
        renderer.set_doors(angles)
        for pose in poses[:48]:
            _, views = renderer.render(pose)
            if labelled_views(b, views, pose, config):
                boxed += 1
                assert _maybe_visible(corners, panels, pose, camera, min_px), pose
    finally:
        renderer.close()
    assert boxed >= 5


def test_closed_door_seen_through_an_open_one_gets_its_own_box(camera):
    # Nested doors: an open door at x = 3 and, behind it in line, a closed one at x = 6.
    b = row_of_rooms(3, doors=[(1, 1.5, 2.4, 1), (2, 1.5, 2.4, 1)], length=3.0)
    pose = Pose(0.8, 1.95, 0.0, 0.7)
    _, views = render(b, pose, [90.0, 0.0], camera)
    by_door = {v.door_id: v for v in views}
    assert set(by_door) == {0, 1}
    near, far = by_door[0].box, by_door[1].box
    assert near[0] <= far[0] and far[2] <= near[2] and near[1] <= far[1] and far[3] <= near[3]
    # The far box is the camera model's box of the far frame (its near face), to within 2 px.
    corners = doorway_corners(b)[1].copy()
    corners[:, 0] = 6.0 - (b.style.wall_thickness + 0.03) / 2
    uv, _ = camera.project(corners, pose)
    assert np.allclose(far, (*uv.min(axis=0), *uv.max(axis=0)), atol=2.0), (far, uv)
    # With the near door closed, the far one is hidden.
    _, hidden = render(b, pose, [0.0, 0.0], camera)
    assert {v.door_id for v in hidden} == {0}


def test_sliver_at_the_image_side_is_left_out(camera):
    from sim.render import DoorView

    b = row_of_rooms(2, doors=[(1, 1.5, 2.4, 1)])
    pose = Pose(3.0, 1.95, 0.0, 0.7)
    config = CaptureConfig(camera=camera)
    side = DoorView(0, (0, 0, 20, 240), 4800)         # 6 % of the image, but 20 px at the border
    inner = DoorView(0, (100, 0, 120, 240), 4800)     # the same size inside the image: kept
    wide = DoorView(0, (0, 0, 30, 240), 7200)
    assert [v.box for v in labelled_views(b, [side, inner, wide], pose, config)] == [inner.box, wide.box]


def test_night_is_dimmer_than_day_and_leaves_some_rooms_dark(camera):
    from sim.lighting import draw_lighting

    b = row_of_rooms(2, doors=[(1, 1.5, 2.4, 1)])
    names = [s.name for s in b.spaces]
    renderer = SceneRenderer(build_scene(b), camera)
    try:
        pose = Pose(2.0, 1.95, 0.0, 0.7)
        renderer.set_lighting(draw_lighting("day", names, np.random.default_rng(0)))
        day = renderer.image(pose).mean()
        renderer.set_lighting(draw_lighting("night", names, np.random.default_rng(0)))
        night = renderer.image(pose).mean()
    finally:
        renderer.close()
    assert night < 0.6 * day
    darks = [draw_lighting("night", [f"r{i}" for i in range(20)], np.random.default_rng(s)).dark_spaces
             for s in range(3)]
    assert all(0 < len(d) < 20 for d in darks)
    assert draw_lighting("day", names, np.random.default_rng(0)).dark_spaces == frozenset()


def test_striped_wallpaper_shows_stripes_where_paint_is_plain(camera):
    import dataclasses

    plain = row_of_rooms(1)
    plain = dataclasses.replace(plain, style=dataclasses.replace(plain.style, wall_finishes=("paint",) * 3))
    striped = dataclasses.replace(plain, style=dataclasses.replace(
        plain.style, wall_finishes=("stripes",) * 3, stripe_width=0.25))
    pose = Pose(1.5, 2.0, 0.0, 1.2)  # facing the end wall x = 6, 4.5 m away, eyes at 1.2 m

    def banding(building) -> float:
        rgb, _ = render(building, pose, [], camera)
        patch = rgb[90:150, 100:220].astype(float).mean(axis=2)  # wall only: above the skirting
        return max(patch.mean(axis=0).std(), patch.mean(axis=1).std())

    assert banding(striped) > 3 * banding(plain) and banding(striped) > 2.0
