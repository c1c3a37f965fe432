"""`sim.simulate`: many buildings, each captured into its own COCO folder, in parallel processes.

Building i of seed S is drawn from `numpy.random.default_rng([S, i])` alone, so a building's
content does not depend on how many others are made, nor on how many processes make them.
"""
from __future__ import annotations

import dataclasses
import json
import multiprocessing
import os
import time
from pathlib import Path

import numpy as np

from sim.building import generate_building
from sim.dataset import CaptureConfig, capture_building
from sim.errors import SimError
from sim.lighting import LIGHTINGS
from sim.preview import write_sheet


def _lightings(lighting: str) -> tuple[str, ...]:
    if lighting == "both":
        return LIGHTINGS
    if lighting in LIGHTINGS:
        return (lighting,)
    raise SimError(f"unknown lighting {lighting!r}: use day, night or both")


def _one(job: tuple) -> dict:
    out_dir, index, seed, config = job
    os.environ.setdefault("LP_NUM_THREADS", "1")   # one core per process for OSMesa
    name = f"building_{index:02d}"
    building = generate_building(np.random.default_rng([seed, index]), name)
    return capture_building(building, Path(out_dir) / name, config, (seed, index))


def simulate(out_dir, *, buildings: int = 10, seed: int = 0, spacing: float = 1.0,
             heights=(0.1, 0.7), lighting: str = "day", preview: bool = False,
             first_building: int = 0, workers: int | None = None,
             config: CaptureConfig | None = None, progress=None) -> list[Path]:
    """Make `buildings` buildings under `out_dir` (building_NN/ each); returns their folders.

    `config` overrides the capture defaults (spacing, heights and lighting still apply);
    `progress(summary)` is called with each building's summary dict as it finishes.
    """
    if buildings < 1:
        raise SimError(f"--buildings must be at least 1, got {buildings}")
    if first_building < 0 or seed < 0:
        raise SimError("seed and first building must be >= 0")
    heights = tuple(float(h) for h in heights)
    if not heights or any(not (0.0 < h < 2.0) for h in heights):
        raise SimError(f"camera heights must lie between 0 and 2 m, got {list(heights)}")
    if not (spacing > 0):
        raise SimError(f"--spacing must be a positive number of metres, got {spacing}")
    config = dataclasses.replace(config or CaptureConfig(), spacing=float(spacing),
                                 heights=heights, lightings=_lightings(lighting))
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SimError(f"--out {out} is a file: give a folder to write the buildings into")
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(str(out), first_building + k, int(seed), config) for k in range(buildings)]
    workers = max(1, min(workers or min(2, os.cpu_count() or 1), buildings))
    started = time.time()
    summaries = []
    if workers == 1:
        for job in jobs:
            summaries.append(_one(job))
            if progress:
                progress(summaries[-1])
    else:
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            for summary in pool.imap(_one, jobs):
                summaries.append(summary)
                if progress:
                    progress(summary)
    folders = [Path(s["folder"]) for s in summaries]
    report = {"seed": seed, "buildings": summaries, "seconds": round(time.time() - started, 1),
              "images": sum(s["images"] for s in summaries),
              "boxes": sum(s["boxes"] for s in summaries), "workers": workers}
    (out / "simulate.json").write_text(json.dumps(report, indent=1))
    if preview:  # beside the building folders, so that importing one finds only captures
        write_sheet(folders, out / "preview.png", count=24, columns=6, seed=seed)
    return folders
