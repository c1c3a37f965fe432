"""What the benchmarks share: the machine they ran on, and camera-like test JPEGs."""
from __future__ import annotations

import io
import os
import platform
import sqlite3

import numpy as np
from PIL import Image


def machine(where: str) -> str:
    """CPU, cores, load average, Python, SQLite and OS, plus `where`: the benchmark's own
    context (where its data lived, library versions, threads). The load average is there
    because other work on a shared host slows absolute times, and ratios much less."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as info:
            cpu = next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return (f"{cpu}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}, Python "
            f"{platform.python_version()}, SQLite {sqlite3.sqlite_version}, {platform.system()} "
            f"{platform.release()}, {where}")


def jpegs(count: int, seed: int) -> list[bytes]:
    """Distinct camera-like 320x240 JPEGs (smooth gradients plus noise, about 10-20 kB)."""
    rng = np.random.default_rng(seed)
    base = np.linspace(0, 255, 320, dtype=np.float32)[None, :, None].repeat(240, 0).repeat(3, 2)
    out = []
    for _ in range(count):
        pixels = np.clip(base + rng.normal(0, 12, base.shape), 0, 255).astype(np.uint8)
        buffer = io.BytesIO()
        Image.fromarray(pixels).save(buffer, "JPEG", quality=85)
        out.append(buffer.getvalue())
    return out
