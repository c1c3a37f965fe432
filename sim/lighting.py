"""Day and night lighting of one capture session (the paper's day/night test).

Day: every ceiling light on, bright ambient. Night: dim artificial light, some rooms dark.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.errors import SimError

LIGHTINGS = ("day", "night")


@dataclass(frozen=True)
class Lighting:
    name: str                         # "day" or "night"
    ambient: float                    # headlight ambient and diffuse, 0..1
    headlight: float
    dark_spaces: frozenset[str]       # spaces whose lights are off
    intensity: float                  # scale on every ceiling light's colour


def draw_lighting(name: str, space_names: list[str], rng: np.random.Generator) -> Lighting:
    if name == "day":
        return Lighting("day", float(rng.uniform(0.32, 0.44)), float(rng.uniform(0.25, 0.35)),
                        frozenset(), float(rng.uniform(0.7, 1.0)))
    if name == "night":
        dark = frozenset(s for s in space_names if rng.random() < 0.4)
        return Lighting("night", float(rng.uniform(0.07, 0.12)), float(rng.uniform(0.05, 0.09)),
                        dark, float(rng.uniform(0.45, 0.7)))
    raise SimError(f"unknown lighting {name!r}: use day or night")
