"""A building's look: colours, textures, door models, furniture palette, light layout.

One `BuildingStyle` per building, drawn from the building's random generator, so buildings differ
the way real ones do while every door of one building shares one of a few door models.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RGB = tuple[float, float, float]

PANEL_STYLES = ("flat", "panels", "glass", "grooves")
# How a paint looks on the walls: plain, or striped wallpaper. MuJoCo maps a 2-d texture on a
# wall box along the wall only, so stripes come out vertical (a grained finish came out as
# streaks radiating in perspective: left out).
WALL_FINISHES = ("paint", "stripes")
HANDLE_STYLES = ("lever", "knob", "bar")

# Palettes of plausible interior colours (0..1 RGB); a style jitters around them.
WALL_COLOURS: list[RGB] = [(0.92, 0.91, 0.88), (0.86, 0.84, 0.78), (0.80, 0.84, 0.86),
                           (0.88, 0.82, 0.74), (0.78, 0.80, 0.74), (0.95, 0.95, 0.95),
                           (0.72, 0.70, 0.68), (0.84, 0.76, 0.72)]
FLOOR_COLOURS: list[RGB] = [(0.55, 0.40, 0.26), (0.62, 0.50, 0.36), (0.45, 0.45, 0.47),
                            (0.30, 0.32, 0.36), (0.70, 0.68, 0.62), (0.50, 0.36, 0.30),
                            (0.24, 0.30, 0.40), (0.78, 0.76, 0.72)]
DOOR_COLOURS: list[RGB] = [(0.55, 0.36, 0.20), (0.70, 0.52, 0.32), (0.92, 0.92, 0.90),
                           (0.35, 0.22, 0.14), (0.50, 0.54, 0.58), (0.20, 0.30, 0.45),
                           (0.62, 0.18, 0.16), (0.80, 0.74, 0.60), (0.25, 0.25, 0.27)]
FRAME_COLOURS: list[RGB] = [(0.95, 0.95, 0.93), (0.40, 0.28, 0.18), (0.60, 0.62, 0.64),
                            (0.20, 0.20, 0.22), (0.75, 0.60, 0.40)]
HANDLE_COLOURS: list[RGB] = [(0.75, 0.75, 0.78), (0.78, 0.64, 0.30), (0.10, 0.10, 0.10)]
FURNITURE_COLOURS: list[RGB] = [(0.60, 0.44, 0.28), (0.85, 0.85, 0.83), (0.30, 0.30, 0.32),
                                (0.45, 0.30, 0.20), (0.55, 0.62, 0.70), (0.72, 0.66, 0.55),
                                (0.35, 0.45, 0.35), (0.65, 0.25, 0.20)]


@dataclass(frozen=True)
class DoorModel:
    """One door design, shared by many doors of a building."""

    panel_style: str          # one of PANEL_STYLES
    panel_rgb: RGB
    frame_rgb: RGB
    handle_style: str         # one of HANDLE_STYLES
    handle_rgb: RGB
    casing_width: float       # m, the frame's visible width around the opening


@dataclass(frozen=True)
class BuildingStyle:
    wall_rgb: RGB
    wall_accents: tuple[RGB, ...]   # other paints some rooms have
    skirting_rgb: RGB
    ceiling_rgb: RGB
    floor_rgb: tuple[RGB, RGB]
    floor_pattern: str        # "checker" (tiles), "flat" (carpet, speckled), "planks"
    floor_tile: float         # m per texture repeat
    door_models: tuple[DoorModel, ...]
    door_model_weights: tuple[float, ...]
    door_widths: tuple[float, ...]    # m, the building's standard door widths (0.7..1.0)
    door_height: float        # m, 2.0..2.2
    wall_thickness: float     # m, interior walls
    ceiling_height: float     # m
    furniture_rgb: tuple[RGB, ...]
    lights_per_room: int      # 1 or 2 ceiling lights per room
    light_rgb: RGB            # warm or cool light colour
    furniture_density: float  # 0..1, how full rooms are
    # The finishes of the building's first paints, in order ([wall_rgb, *wall_accents], then
    # the rooms' own; any paint after these is plain), and the stripe width in m.
    wall_finishes: tuple[str, ...] = ()
    stripe_width: float = 0.15


def _jitter(rng: np.random.Generator, rgb: RGB, amount: float = 0.05) -> RGB:
    out = np.clip(np.asarray(rgb) + rng.uniform(-amount, amount, 3), 0.0, 1.0)
    return tuple(float(round(c, 3)) for c in out)  # type: ignore[return-value]


def _pick(rng: np.random.Generator, palette: list[RGB], amount: float = 0.05) -> RGB:
    return _jitter(rng, palette[int(rng.integers(len(palette)))], amount)


def random_door_model(rng: np.random.Generator) -> DoorModel:
    return DoorModel(
        panel_style=PANEL_STYLES[int(rng.integers(len(PANEL_STYLES)))],
        panel_rgb=_pick(rng, DOOR_COLOURS),
        frame_rgb=_pick(rng, FRAME_COLOURS),
        handle_style=HANDLE_STYLES[int(rng.integers(len(HANDLE_STYLES)))],
        handle_rgb=_pick(rng, HANDLE_COLOURS, 0.03),
        casing_width=float(rng.choice([0.05, 0.07, 0.09])),
    )


def random_style(rng: np.random.Generator) -> BuildingStyle:
    """Draw a building's style; every choice comes from `rng`, so a seed fixes the look.

    The wall finishes come from a generator seeded with `rng`'s state, not from `rng` itself:
    they were added later, and drawing them from `rng` would have moved every floor plan,
    pose and door state drawn after the style (the data sets made before keep their layouts)."""
    finishes_rng = np.random.default_rng([int(rng.bit_generator.state["state"]["state"]) % 2 ** 63, 7])
    n_models = int(rng.integers(1, 4))
    models = tuple(random_door_model(rng) for _ in range(n_models))
    # The first model is the building's main door; the others are rarer.
    weights = np.array([3.0] + [1.0] * (n_models - 1))
    floor = _pick(rng, FLOOR_COLOURS, 0.06)
    floor2 = _jitter(rng, tuple(c * rng.uniform(0.75, 0.95) for c in floor), 0.02)
    widths = sorted({round(float(w), 2) for w in rng.uniform(0.7, 1.0, int(rng.integers(1, 3)))})
    return BuildingStyle(
        wall_rgb=_pick(rng, WALL_COLOURS, 0.04),
        wall_accents=tuple(_pick(rng, WALL_COLOURS, 0.06) for _ in range(int(rng.integers(1, 3)))),
        skirting_rgb=_pick(rng, FRAME_COLOURS, 0.05),
        ceiling_rgb=_jitter(rng, (0.93, 0.93, 0.92), 0.03),
        floor_rgb=(floor, floor2),
        floor_pattern=str(rng.choice(["checker", "flat", "planks"])),
        floor_tile=float(rng.choice([0.3, 0.5, 0.6, 1.0])),
        door_models=models,
        door_model_weights=tuple(float(w) for w in weights / weights.sum()),
        door_widths=tuple(widths),
        door_height=round(float(rng.uniform(2.0, 2.2)), 2),
        wall_thickness=float(rng.choice([0.10, 0.12, 0.15])),
        ceiling_height=round(float(rng.uniform(2.5, 3.0)), 2),
        furniture_rgb=tuple(_pick(rng, FURNITURE_COLOURS) for _ in range(4)),
        lights_per_room=int(rng.integers(1, 3)),
        light_rgb=_jitter(rng, (1.0, 0.95, 0.85) if rng.random() < 0.6 else (0.92, 0.96, 1.0), 0.02),
        furniture_density=float(rng.uniform(0.4, 1.0)),
        **_wall_finishes(finishes_rng),
    )


def _wall_finishes(rng: np.random.Generator) -> dict:
    """About a third of the paints striped, the rest plain."""
    finishes = tuple(str(rng.choice(WALL_FINISHES, p=[0.65, 0.35])) for _ in range(3))
    return {"wall_finishes": finishes, "stripe_width": float(rng.choice([0.05, 0.1, 0.15, 0.25]))}
