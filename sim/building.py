"""Procedural floor plans: spaces, walls, doorways, passages and furniture (no rendering here).

A building is a set of axis-aligned rectangular spaces (corridors and rooms) tiling a rectangle.
Walls run along the spaces' edges; openings cut them: doors (a frame and a hinged panel) and open
passages (no door). Furniture stands against the walls, away from every opening; wardrobes,
cabinets and door-sized wall panels are the distractors a detector must not call doors.
Coordinates are metres on the floor plane, snapped to the 5 cm grid of the occupancy map.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.style import BuildingStyle, random_style

GRID = 0.05                 # m, plan coordinates are multiples of this
MIN_ROOM = 2.4              # m, the narrowest room side
MAX_ROOM = 5.2              # m, rooms wider than this are split
EXTERIOR_WALL = 0.2         # m
LAYOUTS = ("office", "t_floor", "apartment")


def snap(value: float) -> float:
    return round(round(value / GRID) * GRID, 3)


@dataclass(frozen=True)
class Space:
    """A corridor or a room: an axis-aligned rectangle (x0 < x1, y0 < y1), metres."""

    name: str
    kind: str               # "corridor" or "room"
    x0: float
    y0: float
    x1: float
    y1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def depth(self) -> float:
        return self.y1 - self.y0

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1


@dataclass(frozen=True)
class Opening:
    """A gap in a wall. `axis` "x": the wall runs along x at y = coord; "y": along y at x = coord.

    The gap spans [lo, hi] along the wall and rises from the floor to `height`.
    """

    axis: str
    coord: float
    lo: float
    hi: float
    height: float
    spaces: tuple[str, str]

    @property
    def width(self) -> float:
        return self.hi - self.lo

    @property
    def centre(self) -> tuple[float, float]:
        mid = (self.lo + self.hi) / 2
        return (mid, self.coord) if self.axis == "x" else (self.coord, mid)

    def along(self, t: float, offset: float = 0.0) -> tuple[float, float]:
        """The floor point `t` metres along the wall line, `offset` metres along its normal."""
        return (t, self.coord + offset) if self.axis == "x" else (self.coord + offset, t)


@dataclass(frozen=True)
class Door:
    """A hinged door in an opening. `swing` +1 opens toward +y (axis x) or +x (axis y)."""

    id: int
    opening: Opening
    hinge: str              # "lo" or "hi": which end of the opening carries the hinge
    swing: int              # +1 or -1
    model: int              # index into the building style's door models


@dataclass(frozen=True)
class Furniture:
    """A piece of furniture; its front faces direction `yaw` (radians), its back the wall."""

    kind: str               # wardrobe, cabinet, wall_panel, table, shelf, sofa, plant, crate, picture
    x: float
    y: float
    yaw: float
    width: float
    depth: float
    height: float
    rgb: tuple[float, float, float]
    distractor: bool        # looks like a door but is not one

    def footprint(self) -> tuple[float, float, float, float]:
        """Axis-aligned x0, y0, x1, y1 (furniture stands square to the walls)."""
        along_x = abs(math.cos(self.yaw)) < 0.5
        hw, hd = (self.width / 2, self.depth / 2) if along_x else (self.depth / 2, self.width / 2)
        return (self.x - hw, self.y - hd, self.x + hw, self.y + hd)


@dataclass(frozen=True)
class WallLine:
    """A maximal straight run of wall (before openings cut it)."""

    axis: str
    coord: float
    lo: float
    hi: float
    thickness: float


@dataclass
class Building:
    name: str
    layout: str
    style: BuildingStyle
    spaces: list[Space]
    walls: list[WallLine]
    doors: list[Door]
    passages: list[Opening]
    furniture: list[Furniture] = field(default_factory=list)
    # Paint of each space's walls (spaces not listed use the style's main wall colour).
    space_rgb: dict[str, tuple[float, float, float]] = field(default_factory=dict)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return (min(s.x0 for s in self.spaces), min(s.y0 for s in self.spaces),
                max(s.x1 for s in self.spaces), max(s.y1 for s in self.spaces))

    def space(self, name: str) -> Space:
        return next(s for s in self.spaces if s.name == name)

    def space_at(self, x: float, y: float) -> Space | None:
        return next((s for s in self.spaces if s.contains(x, y)), None)


# ---------------------------------------------------------------- layouts (lists of spaces)

def _split(rng: np.random.Generator, rect: tuple[float, float, float, float],
           max_side: float = MAX_ROOM) -> list[tuple[float, float, float, float]]:
    """Binary space partition of `rect` into rooms between MIN_ROOM and `max_side` a side."""
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    too_big = max(w, h) > max_side or (w * h > 20.0 and rng.random() < 0.5)
    if not too_big or max(w, h) < 2 * MIN_ROOM:
        return [rect]
    if w >= h:
        cut = snap(rng.uniform(x0 + MIN_ROOM, x1 - MIN_ROOM))
        halves = [(x0, y0, cut, y1), (cut, y0, x1, y1)]
    else:
        cut = snap(rng.uniform(y0 + MIN_ROOM, y1 - MIN_ROOM))
        halves = [(x0, y0, x1, cut), (x0, cut, x1, y1)]
    return [leaf for half in halves for leaf in _split(rng, half, max_side)]


def _office(rng: np.random.Generator) -> tuple[list[tuple], list[tuple]]:
    """A straight corridor with rooms on both sides; deep sides get rooms behind rooms."""
    width = snap(rng.uniform(17.0, 24.0))
    corridor = snap(rng.uniform(1.6, 2.4))
    below = snap(rng.uniform(MIN_ROOM + 0.6, 5.5))
    above = snap(rng.uniform(MIN_ROOM + 0.6, 5.5))
    corridors = [(0.0, below, width, below + corridor)]
    blocks = [(0.0, 0.0, width, below), (0.0, below + corridor, width, below + corridor + above)]
    return corridors, blocks


def _t_floor(rng: np.random.Generator) -> tuple[list[tuple], list[tuple]]:
    """A multi-room floor: a long corridor and a branch at right angles (a T or an L)."""
    width = snap(rng.uniform(15.0, 20.0))
    corridor = snap(rng.uniform(1.6, 2.2))
    below = snap(rng.uniform(MIN_ROOM + 0.6, 4.5))
    above = snap(rng.uniform(7.0, 10.0))
    branch_x = snap(rng.choice([0.0, rng.uniform(MIN_ROOM + 1.0, width - MIN_ROOM - 3.0)]))
    top = below + corridor
    corridors = [(0.0, below, width, top), (branch_x, top, branch_x + corridor, top + above)]
    blocks = [(0.0, 0.0, width, below), (branch_x + corridor, top, width, top + above)]
    if branch_x > 0:
        blocks.append((0.0, top, branch_x, top + above))
    return corridors, blocks


def _apartment(rng: np.random.Generator) -> tuple[list[tuple], list[tuple]]:
    """A hallway from the entrance into a block of rooms that open off each other."""
    width = snap(rng.uniform(13.0, 17.0))
    depth = snap(rng.uniform(10.0, 12.5))
    hall = snap(rng.uniform(1.3, 1.7))
    hall_x = snap(rng.uniform(MIN_ROOM + 0.5, width - MIN_ROOM - hall - 0.5))
    hall_len = snap(rng.uniform(0.45, 0.7) * depth)
    corridors = [(hall_x, 0.0, hall_x + hall, hall_len)]
    blocks = [(0.0, 0.0, hall_x, hall_len), (hall_x + hall, 0.0, width, hall_len),
              (0.0, hall_len, width, depth)]
    return corridors, blocks


LAYOUT_FUNCTIONS = {"office": _office, "t_floor": _t_floor, "apartment": _apartment}


# ---------------------------------------------------------------- walls and openings

def _shared_edge(a: Space, b: Space) -> tuple[str, float, float, float] | None:
    """(axis, coord, lo, hi) of the wall a and b share, or None when they do not touch."""
    for ax0, ax1, bx0, bx1, lo_a, hi_a, lo_b, hi_b, axis in (
        (a.x0, a.x1, b.x0, b.x1, a.y0, a.y1, b.y0, b.y1, "y"),
        (a.y0, a.y1, b.y0, b.y1, a.x0, a.x1, b.x0, b.x1, "x"),
    ):
        for coord in (ax1,) if abs(ax1 - bx0) < 1e-6 else (ax0,) if abs(ax0 - bx1) < 1e-6 else ():
            lo, hi = max(lo_a, lo_b), min(hi_a, hi_b)
            if hi - lo > 1e-6:
                return axis, round(coord, 3), round(lo, 3), round(hi, 3)
    return None


def _subtract(intervals: list[tuple[float, float]], cut: tuple[float, float]) -> list[tuple]:
    out = []
    for lo, hi in intervals:
        if cut[1] <= lo or cut[0] >= hi:
            out.append((lo, hi))
            continue
        if cut[0] > lo:
            out.append((lo, cut[0]))
        if cut[1] < hi:
            out.append((cut[1], hi))
    return out


def wall_lines(spaces: list[Space], thickness: float) -> list[WallLine]:
    """Every space edge as wall, merged into maximal runs; corridors joining corridors stay open."""
    edges: dict[tuple[str, float], list[tuple[float, float]]] = {}
    for s in spaces:
        for axis, coord, lo, hi in (("x", s.y0, s.x0, s.x1), ("x", s.y1, s.x0, s.x1),
                                    ("y", s.x0, s.y0, s.y1), ("y", s.x1, s.y0, s.y1)):
            edges.setdefault((axis, round(coord, 3)), []).append((round(lo, 3), round(hi, 3)))
    x0, y0 = min(s.x0 for s in spaces), min(s.y0 for s in spaces)
    x1, y1 = max(s.x1 for s in spaces), max(s.y1 for s in spaces)
    corridors = [s for s in spaces if s.kind == "corridor"]
    open_cuts = [e for i, a in enumerate(corridors) for b in corridors[i + 1:]
                 if (e := _shared_edge(a, b))]
    lines = []
    for (axis, coord), spans in sorted(edges.items()):
        merged: list[tuple[float, float]] = []
        for lo, hi in sorted(spans):
            if merged and lo <= merged[-1][1] + 1e-6:
                merged[-1] = (merged[-1][0], max(merged[-1][1], hi))
            else:
                merged.append((lo, hi))
        for cut_axis, cut_coord, lo, hi in open_cuts:
            if cut_axis == axis and abs(cut_coord - coord) < 1e-6:
                merged = _subtract(merged, (lo, hi))
        exterior = (axis == "x" and coord in (y0, y1)) or (axis == "y" and coord in (x0, x1))
        for lo, hi in merged:
            lines.append(WallLine(axis, coord, lo, hi, EXTERIOR_WALL if exterior else thickness))
    return lines


def _place(rng: np.random.Generator, edge: tuple[str, float, float, float], width: float,
           margin: float, taken: list[Opening]) -> tuple[float, float] | None:
    """A free [lo, hi] of `width` on `edge`, `margin` from its ends and from other openings."""
    axis, coord, lo, hi = edge
    first, last = lo + margin, hi - margin - width
    if last < first:
        return None
    for _ in range(12):
        start = snap(rng.uniform(first, last)) if last > first else snap(first)
        span = (start, round(start + width, 3))
        if span[0] < first - 1e-6 or span[1] > hi - margin + 1e-6:
            continue
        clash = any(o.axis == axis and abs(o.coord - coord) < 1e-6
                    and span[0] < o.hi + 0.5 and span[1] > o.lo - 0.5 for o in taken)
        if not clash:
            return span
    return None


# ---------------------------------------------------------------- furniture

FURNITURE_KINDS = {
    # kind: (width range, depth range, height range, distractor, weight in rooms)
    "wardrobe": ((0.9, 1.8), (0.5, 0.6), (1.9, 2.2), True, 1.0),
    "cabinet": ((0.8, 1.6), (0.4, 0.5), (0.8, 1.0), True, 1.0),
    "wall_panel": ((0.75, 1.0), (0.03, 0.04), (1.95, 2.15), True, 0.7),
    "shelf": ((0.8, 1.6), (0.3, 0.4), (1.2, 2.0), False, 0.8),
    "sofa": ((1.4, 2.0), (0.8, 0.9), (0.75, 0.85), False, 0.5),
    "plant": ((0.4, 0.5), (0.4, 0.5), (0.8, 1.4), False, 0.5),
    "crate": ((0.4, 0.8), (0.4, 0.6), (0.4, 0.8), False, 0.4),
    "picture": ((0.4, 1.0), (0.03, 0.03), (0.3, 0.8), False, 0.8),      # hung at eye level
    "table": ((1.0, 1.6), (0.7, 0.9), (0.72, 0.76), False, 0.0),   # placed in room centres
}


def _overlaps(a: tuple, b: tuple, gap: float = 0.0) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def _furnish(rng: np.random.Generator, space: Space, style: BuildingStyle,
             keepouts: list[tuple], placed: list[Furniture]) -> None:
    """Stand furniture against the space's walls, clear of openings and of each other."""
    t = style.wall_thickness / 2
    ix0, iy0, ix1, iy1 = space.x0 + t, space.y0 + t, space.x1 - t, space.y1 - t
    if space.kind == "corridor":
        kinds, count = ["wall_panel", "plant", "cabinet", "crate", "picture"], int(rng.integers(1, 5))
        weights = np.array([2.0, 1.0, 1.0, 0.5, 1.5])
    else:
        kinds = [k for k, v in FURNITURE_KINDS.items() if v[4] > 0]
        weights = np.array([FURNITURE_KINDS[k][4] for k in kinds])
        count = int(round(style.furniture_density * rng.uniform(1.5, 4.0)))
    narrow = min(ix1 - ix0, iy1 - iy0)
    for _ in range(count):
        kind = kinds[int(rng.choice(len(kinds), p=weights / weights.sum()))]
        (wl, wh), (dl, dh), (hl, hh), distractor, _ = FURNITURE_KINDS[kind]
        width, depth, height = (round(float(rng.uniform(*r)), 2) for r in ((wl, wh), (dl, dh), (hl, hh)))
        if space.kind == "corridor" and depth > 0.1 and narrow - depth < 1.4:
            continue  # keep corridors passable
        for _attempt in range(15):
            side = int(rng.integers(4))   # 0: against y0 wall, 1: x1, 2: y1, 3: x0
            yaw = (math.pi / 2, math.pi, -math.pi / 2, 0.0)[side]
            if side in (0, 2):
                if ix1 - ix0 < width:
                    break
                x = float(rng.uniform(ix0 + width / 2, ix1 - width / 2))
                y = iy0 + depth / 2 if side == 0 else iy1 - depth / 2
            else:
                if iy1 - iy0 < width:
                    break
                y = float(rng.uniform(iy0 + width / 2, iy1 - width / 2))
                x = ix1 - depth / 2 if side == 1 else ix0 + depth / 2
            rgb = style.furniture_rgb[int(rng.integers(len(style.furniture_rgb)))]
            if distractor and rng.random() < 0.5:
                rgb = style.door_models[0].panel_rgb   # distractors that share the doors' colour
            item = Furniture(kind, round(x, 3), round(y, 3), yaw, width, depth, height, rgb, distractor)
            box = item.footprint()
            if any(_overlaps(box, k) for k in keepouts) or any(
                    _overlaps(box, p.footprint(), 0.15) for p in placed):
                continue
            placed.append(item)
            break
    if space.kind == "room" and narrow > 3.4 and rng.random() < style.furniture_density:
        w, d = round(float(rng.uniform(1.0, 1.6)), 2), round(float(rng.uniform(0.7, 0.9)), 2)
        cx, cy = (ix0 + ix1) / 2 + rng.uniform(-0.3, 0.3), (iy0 + iy1) / 2 + rng.uniform(-0.3, 0.3)
        table = Furniture("table", round(cx, 3), round(cy, 3), 0.0, w, d, 0.74,
                          style.furniture_rgb[0], False)
        if not any(_overlaps(table.footprint(), k) for k in keepouts) and not any(
                _overlaps(table.footprint(), p.footprint(), 0.8) for p in placed):
            placed.append(table)


def opening_keepout(o: Opening, depth: float = 1.2) -> tuple[float, float, float, float]:
    """The floor in front of and behind an opening that furniture must leave free."""
    pad = 0.45 * o.width + 0.1
    if o.axis == "x":
        return (o.lo - pad, o.coord - depth, o.hi + pad, o.coord + depth)
    return (o.coord - depth, o.lo - pad, o.coord + depth, o.hi + pad)


# ---------------------------------------------------------------- the generator

def generate_building(rng: np.random.Generator, name: str, layout: str | None = None) -> Building:
    """A random building: layout, rooms, doors, passages, furniture and style, all from `rng`."""
    style = random_style(rng)
    layout = layout or LAYOUTS[int(rng.integers(len(LAYOUTS)))]
    corridors, blocks = LAYOUT_FUNCTIONS[layout](rng)
    spaces = [Space(f"corridor{i}", "corridor", *map(snap, c)) for i, c in enumerate(corridors)]
    rooms = [leaf for block in blocks for leaf in _split(rng, block)]
    spaces += [Space(f"room{i}", "room", *map(snap, r)) for i, r in enumerate(rooms)]
    walls = wall_lines(spaces, style.wall_thickness)

    doors: list[Door] = []
    passages: list[Opening] = []
    taken: list[Opening] = []
    height = style.door_height

    def connect(a: Space, b: Space, passage: bool) -> bool:
        edge = _shared_edge(a, b)
        if edge is None:
            return False
        if passage:
            width = snap(rng.uniform(1.1, 2.0))
            top = style.ceiling_height if rng.random() < 0.4 else snap(rng.uniform(2.25, 2.45))
        else:
            width, top = snap(float(rng.choice(style.door_widths))), height
        span = _place(rng, edge, width, 0.3 + style.wall_thickness / 2 + 0.1, taken)
        if span is None:
            return False
        opening = Opening(edge[0], edge[1], span[0], span[1], top, (a.name, b.name))
        taken.append(opening)
        if passage:
            passages.append(opening)
        else:
            # Doors swing into the room, not into the corridor (between rooms: either way).
            towards_b = b.kind == "room" if a.kind == "corridor" else rng.random() < 0.5
            into = b if towards_b else a
            normal_positive = (into.y0 >= edge[1] - 1e-6) if edge[0] == "x" else (into.x0 >= edge[1] - 1e-6)
            model = int(rng.choice(len(style.door_models), p=style.door_model_weights))
            doors.append(Door(len(doors), opening, "lo" if rng.random() < 0.5 else "hi",
                              1 if normal_positive else -1, model))
        return True

    # Rooms that touch a corridor open onto it; the rest open off a connected neighbour.
    connected = {s.name for s in spaces if s.kind == "corridor"}
    room_list = [s for s in spaces if s.kind == "room"]
    for room in room_list:
        for corridor in (s for s in spaces if s.kind == "corridor"):
            if room.name not in connected and _shared_edge(room, corridor) and rng.random() < 0.92:
                if connect(corridor, room, passage=rng.random() < 0.08):
                    connected.add(room.name)
    for _ in range(len(room_list)):
        for room in rng.permutation(len(room_list)):
            r = room_list[int(room)]
            if r.name in connected:
                continue
            for other in rng.permutation(len(spaces)):
                o = spaces[int(other)]
                if o.name in connected and connect(o, r, passage=rng.random() < 0.1):
                    connected.add(r.name)
                    break
    # Extra doors between neighbouring rooms: connecting offices, nested rooms.
    for i, a in enumerate(room_list):
        for b in room_list[i + 1:]:
            if _shared_edge(a, b) and rng.random() < 0.25:
                connect(a, b, passage=False)
    if not passages:  # every building shows the detector at least one door-less passage
        pairs = [(a, b) for a in spaces for b in spaces if a.name < b.name and _shared_edge(a, b)]
        for k in rng.permutation(len(pairs)):
            if connect(*pairs[int(k)], passage=True):
                break

    paints = (style.wall_rgb, *style.wall_accents)
    space_rgb = {s.name: paints[0] if s.kind == "corridor" or rng.random() < 0.55
                 else paints[int(rng.integers(len(paints)))] for s in spaces}
    keepouts = [opening_keepout(o) for o in taken]
    furniture: list[Furniture] = []
    for space in spaces:
        _furnish(rng, space, style, keepouts, furniture)
    return Building(name, layout, style, spaces, walls, doors, passages, furniture, space_rgb)
