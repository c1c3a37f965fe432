"""A building as a MuJoCo model: walls with door frames, hinged door panels, furniture, lights.

`build_scene(building)` writes the MJCF and compiles it. Geom names carry what each piece is
(`door3_panel2`, `door3_frame0`, `door3_fill`, `furn7_body`, ...), so the renderer can turn a
segmentation image into per-door pixels. Every door also gets a *fill*: an invisible box filling
its doorway (geom group 3), drawn only in the segmentation pass that measures how much of the
doorway itself is visible.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np

from sim.building import Building, Door, Furniture, Opening, WallLine
from sim.randomise import Look

FILL_GROUP = 3
PANEL_THICKNESS = 0.04
LINING = 0.02             # m, the frame's lining inside the opening
SKIRTING = 0.08           # m, skirting board height
MAX_ACTIVE_LIGHTS = 8     # OpenGL's fixed pipeline lights at most 8 at a time


def _fmt(values) -> str:
    return " ".join(f"{float(v):.4g}" for v in values)


def _rgba(rgb, alpha: float = 1.0) -> str:
    return _fmt((*rgb, alpha))


def _shade(rgb, factor: float):
    return tuple(min(1.0, max(0.0, c * factor)) for c in rgb)


@dataclass
class LightInfo:
    light_id: int
    pos: tuple[float, float, float]
    space: str


@dataclass
class Scene:
    """A compiled building: the model plus the maps from geoms to doors."""

    building: Building
    model: mujoco.MjModel
    geom_door: np.ndarray     # [ngeom] door id of a panel or frame geom, else -1
    geom_fill: np.ndarray     # [ngeom] door id of a doorway fill geom, else -1
    door_qpos: np.ndarray     # [ndoors] qpos address of each door's hinge
    door_sign: np.ndarray     # [ndoors] +1/-1: qpos = sign * opening angle
    lights: list[LightInfo]
    xml: str


class _Writer:
    """Appends geoms to an MJCF worldbody; one method per building part."""

    def __init__(self, building: Building, look: Look | None = None):
        self.b = building
        self.style = building.style
        self.look = look
        self.root = ET.Element("mujoco", model=building.name)
        ET.SubElement(self.root, "compiler", angle="radian")
        ET.SubElement(self.root, "statistic", extent="1", center="0 0 1")
        visual = ET.SubElement(self.root, "visual")
        ET.SubElement(visual, "global", offwidth="1280", offheight="960")
        # No multisampling: segmentation ids must not be blended at edges.
        ET.SubElement(visual, "quality", shadowsize="1024", offsamples="0")
        ET.SubElement(visual, "map", znear="0.01", zfar="60")
        ET.SubElement(visual, "headlight", ambient="0.25 0.25 0.25", diffuse="0.25 0.25 0.25",
                      specular="0 0 0")
        self.asset = ET.SubElement(self.root, "asset")
        self.world = ET.SubElement(self.root, "worldbody")
        self._materials()

    def paint(self, key: str, rgb) -> dict:
        """A surface's box attributes: its colour, or what the randomised look draws for it."""
        return self.look.surface(self.asset, key, rgb) if self.look else {"rgb": rgb}

    def _materials(self) -> None:
        s = self.style
        a = self.asset
        f1, f2 = s.floor_rgb
        self.floor_material = "floor"
        if self.look:
            drawn = self.paint("floor", f1)
            if "material" in drawn:
                self.floor_material = drawn["material"]
            else:
                f1 = drawn["rgb"]
        builtin = "flat" if s.floor_pattern == "flat" else "checker"
        ET.SubElement(a, "texture", name="floor", type="2d", builtin=builtin, rgb1=_fmt(f1),
                      rgb2=_fmt(f2), width="256", height="256", mark="random", random="0.04",
                      markrgb=_fmt(_shade(f1, 0.8)))
        repeat = (1 / s.floor_tile, 1 / s.floor_tile)
        if s.floor_pattern == "planks":
            repeat = (1 / 1.2, 1 / 0.18)
        ET.SubElement(a, "material", name="floor", texture="floor", texuniform="true",
                      texrepeat=_fmt(repeat), reflectance="0.05")
        # Wall paints, each with its building's finish (sim.style.WALL_FINISHES).
        self.paints = [s.wall_rgb, *s.wall_accents]
        for rgb in self.b.space_rgb.values():
            if rgb not in self.paints:
                self.paints.append(rgb)
        for k, rgb in enumerate(self.paints):
            finish = s.wall_finishes[k] if k < len(s.wall_finishes) else "paint"
            if self.look:
                drawn = self.paint(f"wall{k}", rgb)
                if "material" in drawn:
                    ET.SubElement(a, "material", name=f"wall{k}", texture=drawn["material"],
                                  texuniform="false", texrepeat="1 1", specular="0.15", shininess="0.3")
                    continue
                rgb = drawn["rgb"]
            if finish == "paint":
                ET.SubElement(a, "material", name=f"wall{k}", rgba=_rgba(rgb), specular="0.15",
                              shininess="0.3")
                continue
            # Striped wallpaper: a 2-d checker on a box varies along the wall only.
            ET.SubElement(a, "texture", name=f"wall{k}", type="2d", builtin="checker",
                          rgb1=_fmt(rgb), rgb2=_fmt(_shade(rgb, 0.9)), width="64", height="64")
            repeat = 1 / (2 * s.stripe_width)  # a checker period holds two stripes
            ET.SubElement(a, "material", name=f"wall{k}", texture=f"wall{k}", texuniform="true",
                          texrepeat=_fmt((repeat, repeat)), specular="0.15", shininess="0.3")

    def box(self, parent, name: str, pos, half, *, rgb=None, material=None, group: int = 0,
            euler=None) -> None:
        attrs = dict(name=name, type="box", pos=_fmt(pos), size=_fmt(half), group=str(group),
                     contype="0", conaffinity="0")
        if material:
            attrs["material"] = material
        else:
            attrs["rgba"] = _rgba(rgb)
        if euler is not None:
            attrs["euler"] = _fmt(euler)
        ET.SubElement(parent, "geom", **attrs)

    def wall_box(self, name: str, axis: str, coord: float, a: float, b: float, z0: float,
                 z1: float, thick: float, **kw) -> None:
        mid, half_len = (a + b) / 2, (b - a) / 2
        if axis == "x":
            pos, half = (mid, coord, (z0 + z1) / 2), (half_len, thick / 2, (z1 - z0) / 2)
        else:
            pos, half = (coord, mid, (z0 + z1) / 2), (thick / 2, half_len, (z1 - z0) / 2)
        self.box(self.world, name, pos, half, **kw)

    # -- shell
    def shell(self) -> None:
        x0, y0, x1, y1 = self.b.bounds
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        hx, hy = (x1 - x0) / 2 + 0.5, (y1 - y0) / 2 + 0.5
        ET.SubElement(self.world, "geom", name="floor", type="plane", pos=_fmt((cx, cy, 0)),
                      size=_fmt((hx, hy, 0.1)), material=self.floor_material, contype="0",
                      conaffinity="0")
        h = self.style.ceiling_height
        self.box(self.world, "ceiling", (cx, cy, h + 0.05), (hx, hy, 0.05),
                 **self.paint("ceiling", self.style.ceiling_rgb))

    def walls(self) -> None:
        h = self.style.ceiling_height
        openings = [d.opening for d in self.b.doors] + list(self.b.passages)
        for i, line in enumerate(self.b.walls):
            cuts = sorted((o for o in openings if _on_line(o, line)), key=lambda o: o.lo)
            ext = 0.1  # close the corners where lines meet
            start = line.lo - ext
            pieces = []
            for o in cuts:
                pieces.append((start, o.lo))
                if o.height < h - 1e-6:
                    self.painted(f"wall{i}_lintel{len(pieces)}", line, o.lo, o.hi, o.height, h)
                start = o.hi
            pieces.append((start, line.hi + ext))
            for k, (a, b) in enumerate(pieces):
                if b - a < 1e-3:
                    continue
                self.painted(f"wall{i}_{k}", line, a, b, 0.0, h)
                self.wall_box(f"wall{i}_skirt{k}", line.axis, line.coord, a, b, 0.0, SKIRTING,
                              line.thickness + 0.02, **self.paint("skirting", self.style.skirting_rgb))

    def painted(self, name: str, line: WallLine, a: float, b: float, z0: float, z1: float) -> None:
        """A wall piece as two half-thickness boxes, each in the paint of the space it faces;
        split where the spaces along either face change."""
        cuts = sorted({a, b, *(v for s in self.b.spaces for v in ((s.x0, s.x1) if line.axis == "x"
                                                               else (s.y0, s.y1)) if a < v < b)})
        half = line.thickness / 2
        for k, (lo, hi) in enumerate(zip(cuts, cuts[1:])):
            mid = (lo + hi) / 2
            for side, tag in ((-1, "m"), (1, "p")):
                x, y = (mid, line.coord + side * (half + 0.05)) if line.axis == "x" else (
                    line.coord + side * (half + 0.05), mid)
                space = self.b.space_at(x, y)
                rgb = self.b.space_rgb.get(space.name, self.style.wall_rgb) if space else self.style.wall_rgb
                self.wall_box(f"{name}_{k}{tag}", line.axis, line.coord + side * half / 2, lo, hi,
                              z0, z1, half, material=f"wall{self.paints.index(rgb)}")

    # -- doors
    def door(self, door: Door) -> tuple[str, int]:
        """Frame, fill and the hinged panel body; returns (joint name, qpos sign)."""
        o = door.opening
        model = self.style.door_models[door.model]
        t = _thickness_at(self.b, o)
        h, cw = o.height, model.casing_width
        name = f"door{door.id}"
        frame = self.paint(f"frame{door.model}", model.frame_rgb)
        # Casing on both faces (one box through the wall, a little proud of each face).
        ct = t + 0.03
        self.wall_box(f"{name}_frame0", o.axis, o.coord, o.lo - cw, o.lo, 0.0, h + cw, ct, **frame)
        self.wall_box(f"{name}_frame1", o.axis, o.coord, o.hi, o.hi + cw, 0.0, h + cw, ct, **frame)
        self.wall_box(f"{name}_frame2", o.axis, o.coord, o.lo - cw, o.hi + cw, h, h + cw, ct, **frame)
        # Lining inside the opening.
        self.wall_box(f"{name}_frame3", o.axis, o.coord, o.lo, o.lo + LINING, 0.0, h, t, **frame)
        self.wall_box(f"{name}_frame4", o.axis, o.coord, o.hi - LINING, o.hi, 0.0, h, t, **frame)
        self.wall_box(f"{name}_frame5", o.axis, o.coord, o.lo, o.hi, h - LINING, h, t, **frame)
        self.wall_box(f"{name}_fill", o.axis, o.coord, o.lo, o.hi, 0.0, h, t, rgb=(1, 0, 1),
                      group=FILL_GROUP)

        # The panel body sits on the hinge line, on the face it swings toward.
        yaw = 0.0 if o.axis == "x" else math.pi / 2
        s_local = door.swing if o.axis == "x" else -door.swing   # local +y is world -x on "y" walls
        d = 1 if door.hinge == "lo" else -1
        hinge_along = o.lo + LINING if d == 1 else o.hi - LINING
        hx, hy = o.along(hinge_along, door.swing * t / 2)
        body = ET.SubElement(self.world, "body", name=name, pos=_fmt((hx, hy, 0.0)),
                             euler=_fmt((0, 0, yaw)))
        ET.SubElement(body, "joint", name=f"{name}_hinge", type="hinge", axis="0 0 1",
                      damping="1")
        pw = o.width - 2 * LINING - 0.006
        ph = h - LINING - 0.012
        self._panel(body, name, model, pw, ph, d, s_local, self.paint(f"panel{door.model}", model.panel_rgb))
        return f"{name}_hinge", s_local * d

    def _panel(self, body, name: str, model, pw: float, ph: float, d: int, s: int, leaf: dict) -> None:
        pt = PANEL_THICKNESS
        cx, cy, cz = d * (0.003 + pw / 2), -s * pt / 2, 0.01 + ph / 2
        rgb = leaf.get("rgb", model.panel_rgb)
        parts = [((cx, cy, cz), (pw / 2, pt / 2, ph / 2), leaf)]
        dark = _shade(rgb, 0.78)
        faces = (cy - pt / 2 - 0.003, cy + pt / 2 + 0.003)
        if model.panel_style == "panels":
            for zc, hz in ((0.01 + ph * 0.28, ph * 0.18), (0.01 + ph * 0.70, ph * 0.22)):
                for fy in faces:
                    parts.append(((cx, fy, zc), (pw * 0.36, 0.004, hz), dark))
        elif model.panel_style == "glass":
            glass = (0.32, 0.38, 0.42)
            for fy in faces:
                parts.append(((cx, fy, 0.01 + ph * 0.68), (pw * 0.28, 0.004, ph * 0.2), glass))
        elif model.panel_style == "grooves":
            for k in range(4):
                for fy in faces:
                    parts.append(((cx, fy, 0.01 + ph * (0.2 + 0.2 * k)), (pw * 0.42, 0.003, 0.008), dark))
        # Handle on both faces, near the free edge at about 1 m.
        ux = d * (0.003 + pw - 0.08)
        for side in (-1, 1):
            fy = cy + side * (pt / 2 + 0.03)
            if model.handle_style == "lever":
                parts.append(((ux - d * 0.05, fy, 1.0), (0.07, 0.012, 0.012), model.handle_rgb))
                parts.append(((ux, cy + side * (pt / 2 + 0.012), 1.0), (0.025, 0.012, 0.04), model.handle_rgb))
            elif model.handle_style == "knob":
                parts.append(((ux, fy, 1.0), (0.03, 0.02, 0.03), model.handle_rgb))
            else:
                parts.append(((ux, fy, 1.05), (0.012, 0.012, 0.2), model.handle_rgb))
        for k, (pos, half, colour) in enumerate(parts):
            self.box(body, f"{name}_panel{k}", pos, half, **(colour if isinstance(colour, dict) else {"rgb": colour}))

    # -- furniture
    def furniture(self, i: int, f: Furniture) -> None:
        name = f"furn{i}"
        # Local frame: x along the width, +y out of the front, z up.
        body = ET.SubElement(self.world, "body", name=name, pos=_fmt((f.x, f.y, 0.0)),
                             euler=_fmt((0, 0, f.yaw - math.pi / 2)))
        w, dp, h, rgb = f.width, f.depth, f.height, f.rgb
        if self.look:
            rgb = self.paint(f"furn{i}", rgb).get("rgb", rgb)   # furniture: colours only
        dark, light = _shade(rgb, 0.7), _shade(rgb, 1.15)
        metal = (0.7, 0.7, 0.72)
        parts: list[tuple] = []
        if f.kind in ("wardrobe", "cabinet"):
            parts.append(((0, 0, h / 2), (w / 2, dp / 2 - 0.01, h / 2), rgb))
            n = 2 if w < 1.3 else 3
            dw = w / n
            for k in range(n):
                x = -w / 2 + dw * (k + 0.5)
                parts.append(((x, dp / 2 - 0.005, h / 2 + 0.02), (dw / 2 - 0.01, 0.006, h / 2 - 0.06), light))
                hx = x + (dw / 2 - 0.06) * (1 if k % 2 == 0 else -1)
                parts.append(((hx, dp / 2 + 0.02, h * 0.5), (0.01, 0.015, min(0.12, h * 0.1)), metal))
        elif f.kind == "wall_panel":
            parts.append(((0, 0, 0.05 + h / 2), (w / 2, dp / 2, h / 2), rgb))
        elif f.kind == "shelf":
            parts.append(((0, -dp / 2 + 0.01, h / 2), (w / 2, 0.01, h / 2), dark))
            for sx in (-w / 2 + 0.01, w / 2 - 0.01):
                parts.append(((sx, 0, h / 2), (0.01, dp / 2, h / 2), rgb))
            levels = max(2, int(h / 0.4))
            for k in range(levels + 1):
                z = 0.02 + k * (h - 0.04) / levels
                parts.append(((0, 0, z), (w / 2, dp / 2, 0.012), rgb))
                if k < levels:
                    rng = np.random.default_rng(i * 31 + k)
                    x = -w / 2 + 0.03
                    while x < w / 2 - 0.08:
                        bw = float(rng.uniform(0.03, 0.08))
                        bh = float(rng.uniform(0.18, 0.3))
                        col = tuple(float(c) for c in rng.uniform(0.15, 0.85, 3))
                        parts.append(((x + bw / 2, 0, z + 0.012 + bh / 2), (bw / 2 - 0.003, dp / 2 - 0.04, bh / 2), col))
                        x += bw
        elif f.kind == "sofa":
            parts.append(((0, 0, 0.22), (w / 2, dp / 2, 0.2), rgb))
            parts.append(((0, -dp / 2 + 0.1, h / 2 + 0.1), (w / 2, 0.1, h / 2 - 0.1), dark))
            for sx in (-w / 2 + 0.08, w / 2 - 0.08):
                parts.append(((sx, 0, 0.32), (0.08, dp / 2, 0.3), dark))
        elif f.kind == "plant":
            parts.append(((0, 0, 0.18), (w / 3, w / 3, 0.18), (0.55, 0.3, 0.2)))
            parts.append(((0, 0, 0.36 + (h - 0.36) / 2), (w / 2, w / 2, (h - 0.36) / 2), (0.2, 0.42, 0.18)))
        elif f.kind == "picture":   # centred at 1.45 m, above the map's 1 m cross-sections
            parts.append(((0, 0, 1.45), (w / 2, dp / 2, h / 2), dark))
            rng = np.random.default_rng(i * 17)
            art = tuple(float(c) for c in rng.uniform(0.1, 0.9, 3))
            parts.append(((0, dp / 2 + 0.002, 1.45), (w / 2 - 0.04, 0.002, h / 2 - 0.04), art))
        elif f.kind == "crate":
            parts.append(((0, 0, h / 2), (w / 2, dp / 2, h / 2), (0.66, 0.52, 0.34)))
        elif f.kind == "table":
            parts.append(((0, 0, h - 0.02), (w / 2, dp / 2, 0.02), rgb))
            for sx in (-1, 1):
                for sy in (-1, 1):
                    parts.append(((sx * (w / 2 - 0.05), sy * (dp / 2 - 0.05), (h - 0.04) / 2), (0.025, 0.025, (h - 0.04) / 2), dark))
        for k, (pos, half, colour) in enumerate(parts):
            self.box(body, f"{name}_{k}", pos, half, rgb=colour)

    # -- lights
    def lights(self) -> list[tuple[str, tuple, str]]:
        out = []
        h = self.style.ceiling_height
        for s in self.b.spaces:
            long_x = s.width >= s.depth
            length = s.width if long_x else s.depth
            count = max(1, int(length / 4.0)) if s.kind == "corridor" else self.style.lights_per_room
            for k in range(count):
                t = (k + 0.5) / count
                x = s.x0 + t * s.width if long_x else (s.x0 + s.x1) / 2
                y = (s.y0 + s.y1) / 2 if long_x else s.y0 + t * s.depth
                name = f"light_{s.name}_{k}"
                colour = self.look.light_colour(self.style.light_rgb) if self.look else self.style.light_rgb
                ET.SubElement(self.world, "light", name=name, type="point",
                              pos=_fmt((x, y, h - 0.05)), dir="0 0 -1",
                              diffuse=_fmt(colour),
                              specular="0.1 0.1 0.1", attenuation="1 0.06 0.06",
                              castshadow="false")
                self.box(self.world, f"lamp_{s.name}_{k}", (x, y, h - 0.01), (0.25, 0.25, 0.01),
                         rgb=(1.0, 1.0, 0.97))
                out.append((name, (x, y, h - 0.05), s.name))
        ET.SubElement(self.world, "camera", name="robot", pos="0 0 0.7", fovy="46")
        return out

    def distractors(self) -> None:
        """The look's floating shapes, space by space (not door parts: they never get a box)."""
        k = 0
        for space in self.b.spaces:
            for shape in self.look.distractors((space.x0, space.y0, space.x1, space.y1), self.style.ceiling_height):
                ET.SubElement(self.world, "geom", name=f"distractor{k}", type=shape["type"], pos=_fmt(shape["pos"]),
                              size=_fmt(shape["size"]), euler=_fmt(shape["euler"]), rgba=_rgba(shape["rgb"]),
                              contype="0", conaffinity="0")
                k += 1


def _on_line(o: Opening, line: WallLine) -> bool:
    return (o.axis == line.axis and abs(o.coord - line.coord) < 1e-6
            and o.lo >= line.lo - 1e-6 and o.hi <= line.hi + 1e-6)


def _thickness_at(b: Building, o: Opening) -> float:
    return next((w.thickness for w in b.walls if _on_line(o, w)), b.style.wall_thickness)


def build_scene(building: Building, look: Look | None = None) -> Scene:
    """Compile `building` into a MuJoCo model with its door and light maps; `look`, when given,
    randomises every surface, the lights and adds distractors (sim/randomise.py)."""
    w = _Writer(building, look)
    w.shell()
    w.walls()
    joints = [w.door(d) for d in building.doors]
    for i, f in enumerate(building.furniture):
        w.furniture(i, f)
    lights = w.lights()
    if look:
        w.distractors()
    xml = ET.tostring(w.root, encoding="unicode")
    model = mujoco.MjModel.from_xml_string(xml, look.assets if look else {})

    geom_door = np.full(model.ngeom, -1, dtype=np.int32)
    geom_fill = np.full(model.ngeom, -1, dtype=np.int32)
    for g in range(model.ngeom):
        gname = model.geom(g).name
        if gname.startswith("door"):
            door_id = int(gname[4:].split("_", 1)[0])
            (geom_fill if gname.endswith("_fill") else geom_door)[g] = door_id
    qpos = np.array([model.jnt_qposadr[model.joint(j).id] for j, _ in joints], dtype=np.int64)
    sign = np.array([s for _, s in joints], dtype=np.float64)
    infos = [LightInfo(model.light(n).id, p, space) for n, p, space in lights]
    return Scene(building, model, geom_door, geom_fill, qpos, sign, infos, xml)
