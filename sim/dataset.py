"""Capture one building into a COCO folder: map, navigation graph, poses, renders, boxes.

    building_NN/
      images/*.jpg         the robot's views (sensor model applied)
      annotations.json     COCO; categories closed = 0, open = 1; each image's pose, camera
                           height, lighting, session and door states in its record
      map.png, map.yaml    occupancy grid (map_server format), navgraph.json, building.json
"""
from __future__ import annotations

import dataclasses
import json
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from labeling import DoorStatus
from sim.building import Building
from sim.camera import PinholeCamera, Pose
from sim.errors import SimError
from sim.lighting import draw_lighting
from sim.navgraph import build_navgraph
from sim.occupancy import occupancy_from_scene
from sim.poses import DEFAULT_HEIGHTS, poses_at, sample_positions
from sim.randomise import Look, Randomisation, composite
from sim.render import DoorView, SceneRenderer
from sim.scene import LINING, build_scene
from sim.sensor import SensorModel

IMAGE_NAME = re.compile(r"(day|night)\d+_\d{5}\.jpg")
CATEGORIES = [{"id": int(DoorStatus.CLOSED), "name": "closed", "supercategory": "door"},
              {"id": int(DoorStatus.OPEN), "name": "open", "supercategory": "door"}]


@dataclass(frozen=True)
class CaptureConfig:
    """How a building is captured; plain data (JSON-able through `dataclasses.asdict`)."""

    spacing: float = 1.0                 # m between positions (the paper's D)
    heights: tuple[float, ...] = DEFAULT_HEIGHTS
    yaws: int = 8
    lightings: tuple[str, ...] = ("day",)   # one capture session per entry
    camera: PinholeCamera = field(default_factory=PinholeCamera)
    sensor: SensorModel = field(default_factory=SensorModel)
    min_area: float = 0.03               # a box must cover this share of the image ...
    min_distance: float = 0.3            # ... and its doorway be at least this far (m);
    min_edge_width: int = 24             # px: a box cut by the left/right border and narrower
                                         # than this shows too little of its door to label
    clearance: float = 0.3               # m from obstacles for graph edges and poses
    prune: float = 1.0                   # m, dead-end branches shorter than this are cut
    min_forward: float = 0.9             # m of free view straight ahead (no face-in-the-wall)
    min_forward_empty: float = 2.0       # m of free view for a view without doors (no blank walls)
    panel_clearance: float = 0.35        # m from any door panel in its session's state
    keep_empty: float = 0.5              # share of views without a door that are kept
    open_share: float = 0.5              # share of doors open in a session
    open_angles: tuple[float, float] = (60.0, 110.0)
    pitch_jitter: float = 3.0            # degrees, the robot's camera is never quite level
    # Fixed opening angles (degrees, 0 closed) per session and door, instead of drawn ones:
    # to replay a building's known states.
    door_angles: tuple[tuple[float, ...], ...] | None = None
    # Domain randomisation (sim/randomise.py); None renders the building's own plausible look.
    randomise: Randomisation | None = None


def door_states(building: Building, config: CaptureConfig, rng: np.random.Generator) -> np.ndarray:
    """One session's opening angle per door, degrees (0 closed, else within open_angles)."""
    n = len(building.doors)
    is_open = rng.random(n) < config.open_share
    angles = rng.uniform(*(config.randomise.open_angles if config.randomise else config.open_angles), n)
    return np.where(is_open, np.round(angles, 1), 0.0)


def door_status(angle_deg: float) -> DoorStatus:
    """A door's label from its state: any opening angle is open (sessions use 0 or 60..110)."""
    return DoorStatus.OPEN if angle_deg > 0 else DoorStatus.CLOSED


def panel_segments(building: Building, angles_deg: np.ndarray) -> np.ndarray:
    """[ndoors, 2, 2] floor-plan segment (hinge, free edge) of each door panel in its state."""
    out = np.zeros((len(building.doors), 2, 2))
    for door, angle in zip(building.doors, angles_deg):
        o = door.opening
        t = next((w.thickness for w in building.walls if w.axis == o.axis
                  and abs(w.coord - o.coord) < 1e-6 and w.lo <= o.lo and o.hi <= w.hi),
                 building.style.wall_thickness)
        d = 1 if door.hinge == "lo" else -1
        hinge = np.array(o.along(o.lo + LINING if d == 1 else o.hi - LINING, door.swing * t / 2))
        width = o.width - 2 * LINING
        along = np.array([1.0, 0.0]) if o.axis == "x" else np.array([0.0, 1.0])
        normal = np.array([0.0, 1.0]) if o.axis == "x" else np.array([1.0, 0.0])
        a = math.radians(angle)
        direction = d * along * math.cos(a) + door.swing * normal * math.sin(a)
        out[door.id] = (hinge, hinge + width * direction)
    return out


def _segment_distance(p: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Distance from point p [2] to each segment [N, 2, 2]."""
    a, b = seg[:, 0], seg[:, 1]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
    return np.hypot(*(a + ab * t[:, None] - p).T)


def doorway_corners(building: Building) -> np.ndarray:
    """[ndoors, 4, 3] outer corners of each door frame (casing included), in the wall's plane."""
    out = np.zeros((len(building.doors), 4, 3))
    for door in building.doors:
        o = door.opening
        cw = building.style.door_models[door.model].casing_width
        for k, (t, z) in enumerate(((o.lo - cw, 0.0), (o.hi + cw, 0.0), (o.hi + cw, o.height + cw),
                                    (o.lo - cw, o.height + cw))):
            out[door.id, k] = (*o.along(t), z)
    return out


def _maybe_visible(corners: np.ndarray, panels: np.ndarray, pose: Pose, camera: PinholeCamera,
                   min_px: float) -> bool:
    """Cheap test before rendering: could any door reach `min_px` box area from `pose`?

    Conservative: the box of a door's frame corners and panel edges, unoccluded, bounds the box
    the renderer can measure, so a False here is never a door the renderer would have kept.
    """
    for k in range(len(corners)):
        top = corners[k, 2, 2]
        pts = np.concatenate([corners[k], np.c_[panels[k], np.zeros(2)],
                              np.c_[panels[k], np.full(2, top)]])
        uv, depth = camera.project(pts, pose)
        if (depth <= 0.05).any():
            if (depth > 0.05).any():
                return True       # straddles the camera plane: too close to judge cheaply
            continue
        x1, y1 = np.clip(uv.min(axis=0), 0, (camera.width, camera.height))
        x2, y2 = np.clip(uv.max(axis=0), 0, (camera.width, camera.height))
        if (x2 - x1) * (y2 - y1) >= 0.8 * min_px:   # margin: casing faces stand off the plane
            return True
    return False


def _opening_distance(building: Building, door_id: int, x: float, y: float) -> float:
    o = building.doors[door_id].opening
    seg = np.array([[o.along(o.lo), o.along(o.hi)]])
    return float(_segment_distance(np.array([x, y]), seg)[0])


def capture_building(building: Building, folder: Path, config: CaptureConfig,
                     seed: tuple[int, ...]) -> dict:
    """Render `building` into `folder` (see the module docstring); returns a summary dict."""
    started, cpu_started = time.time(), time.process_time()
    if config.door_angles is not None and (
            len(config.door_angles) != len(config.lightings)
            or any(len(a) != len(building.doors) for a in config.door_angles)):
        raise SimError(f"door_angles needs one angle per door ({len(building.doors)}) for each "
                       f"session ({len(config.lightings)})")
    folder = Path(folder)
    (folder / "images").mkdir(parents=True, exist_ok=True)
    # A re-run into the same folder replaces an earlier capture: drop its images (only files
    # named as this writer names them), so none lingers unlisted beside the new annotations.
    (folder / "annotations.json").unlink(missing_ok=True)
    for old in (folder / "images").glob("*.jpg"):
        if IMAGE_NAME.fullmatch(old.name):
            old.unlink()
    look = Look(config.randomise, np.random.default_rng([*seed, 99])) if config.randomise else None
    scene = build_scene(building, look)
    grid = occupancy_from_scene(scene)
    grid.save(folder)
    nav = build_navgraph(grid, clearance=config.clearance, prune=config.prune)
    nav.save(folder / "navgraph.json")
    positions = sample_positions(nav, config.spacing)
    poses = poses_at(positions, config.yaws, config.heights)
    (folder / "building.json").write_text(json.dumps(describe(building), indent=1))

    camera = config.camera
    min_px = config.min_area * camera.width * camera.height
    corners = doorway_corners(building)
    images, annotations = [], []
    renderer = SceneRenderer(scene, camera)
    try:
        for session, lighting_name in enumerate(config.lightings):
            rng = np.random.default_rng([*seed, session])
            angles = door_states(building, config, rng)
            if config.door_angles is not None:
                angles = np.asarray(config.door_angles[session], dtype=np.float64)
            lighting = draw_lighting(lighting_name, [s.name for s in building.spaces], rng)
            renderer.set_doors(angles)
            renderer.set_lighting(lighting)
            panels = panel_segments(building, angles)
            states = {str(d.id): float(a) for d, a in zip(building.doors, angles)}
            for index, base in enumerate(poses):
                img_rng = np.random.default_rng([*seed, session, index])
                keep_if_empty = img_rng.random() < config.keep_empty
                pitch = math.radians(img_rng.uniform(-config.pitch_jitter, config.pitch_jitter))
                pose = dataclasses.replace(base, pitch=pitch)
                if len(panels) and _segment_distance(np.array([pose.x, pose.y]), panels).min() < config.panel_clearance:
                    continue
                maybe = _maybe_visible(corners, panels, pose, camera, min_px)
                if not (maybe or keep_if_empty):
                    continue
                ahead = renderer.forward_clearance(pose)
                if ahead < config.min_forward:
                    continue
                views, door_ids = renderer.door_pixels(pose) if maybe else ([], None)
                kept = labelled_views(building, views, pose, config)
                if not kept and (not keep_if_empty or ahead < config.min_forward_empty):
                    continue
                rgb = renderer.image(pose)   # drawn only for views that are kept
                if look and look.photos and kept and img_rng.random() < config.randomise.composite_share:
                    doors = np.isin(door_ids, [v.door_id for v in kept])
                    rgb = composite(rgb, doors, look.photos[int(img_rng.integers(len(look.photos)))], img_rng)
                image_id = len(images)
                file_name = f"{lighting_name}{session}_{index:05d}.jpg"
                (folder / "images" / file_name).write_bytes(
                    config.sensor.apply(rgb, img_rng, night=lighting_name == "night"))
                images.append({
                    "id": image_id, "file_name": file_name, "width": camera.width,
                    "height": camera.height, "pose": [round(pose.x, 4), round(pose.y, 4),
                                                      round(pose.yaw, 6)],
                    "camera_height": pose.height, "pitch": round(pose.pitch, 6),
                    "lighting": lighting_name, "session": session, "robot": "sim",
                    "building": building.name, "door_states": states,
                })
                for v in kept:
                    x1, y1, x2, y2 = v.box
                    annotations.append({
                        "id": len(annotations), "image_id": image_id,
                        "category_id": int(door_status(angles[v.door_id])),
                        "bbox": [x1, y1, x2 - x1, y2 - y1], "area": (x2 - x1) * (y2 - y1),
                        "iscrowd": 0, "door_id": v.door_id, "visible_pixels": v.pixels,
                        "distance": round(_opening_distance(building, v.door_id, pose.x, pose.y), 3),
                    })
    finally:
        renderer.close()
    coco = {
        "info": {"description": f"doorqual simulated building {building.name}",
                 "layout": building.layout, "seed": list(seed),
                 "config": _jsonable(dataclasses.asdict(config))},
        "images": images, "annotations": annotations, "categories": CATEGORIES,
    }
    tmp = folder / "annotations.json.tmp"
    tmp.write_text(json.dumps(coco))
    tmp.replace(folder / "annotations.json")   # readers never see a half-written file
    counts = np.bincount([len([a for a in annotations if a["image_id"] == i["id"]]) for i in images]
                         or [0], minlength=4)
    return {"building": building.name, "folder": str(folder), "layout": building.layout,
            "images": len(images), "boxes": len(annotations),
            "open": sum(a["category_id"] == 1 for a in annotations),
            "closed": sum(a["category_id"] == 0 for a in annotations),
            "images_by_door_count": [int(c) for c in counts[:3]] + [int(counts[3:].sum())],
            "positions": int(len(positions)), "poses": len(poses),
            "seconds": round(time.time() - started, 1),
            "cpu_seconds": round(time.process_time() - cpu_started, 1)}


def labelled_views(building: Building, views: list[DoorView], pose: Pose,
                   config: CaptureConfig) -> list[DoorView]:
    """The views an annotator would box: at least `min_area` of the image, not too near, not a
    sliver at the image's side."""
    width = config.camera.width
    min_px = config.min_area * width * config.camera.height

    def sliver(v: DoorView) -> bool:
        x1, _, x2, _ = v.box
        return (x1 == 0 or x2 == width) and x2 - x1 < config.min_edge_width

    return [v for v in views if _box_area(v) >= min_px and not sliver(v)
            and _opening_distance(building, v.door_id, pose.x, pose.y) >= config.min_distance]


def _box_area(v: DoorView) -> int:
    x1, y1, x2, y2 = v.box
    return (x2 - x1) * (y2 - y1)


def _jsonable(value):
    return json.loads(json.dumps(value, default=str))


def describe(building: Building) -> dict:
    """The building as plain data (building.json): for inspection and for reproducing a capture."""
    return _jsonable({
        "name": building.name, "layout": building.layout,
        "style": dataclasses.asdict(building.style),
        "spaces": [dataclasses.asdict(s) for s in building.spaces],
        "doors": [dataclasses.asdict(d) for d in building.doors],
        "passages": [dataclasses.asdict(p) for p in building.passages],
        "furniture": [dataclasses.asdict(f) for f in building.furniture],
    })
