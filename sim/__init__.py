"""Simulated buildings: procedural floor plans with doors, MuJoCo renders with exact door boxes.

`simulate(out_dir, ...)` writes one COCO folder per building (see `sim.dataset`);
`OccupancyGrid`, `build_navgraph` and `sample_positions` plan capture poses on any map.
"""
import os

# Off-screen rendering without a display; set MUJOCO_GL=egl on a machine with a GPU.
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from sim.errors import SimError  # noqa: E402
from sim.simulate import simulate  # noqa: E402

__all__ = ["SimError", "simulate"]
