"""What the benchmarks share: the machine they ran on, and camera-like test JPEGs."""
from __future__ import annotations

import io
import os
import platform
import sqlite3

import cv2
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


def jpegs(count: int, seed: int, size: tuple[int, int] = (320, 240)) -> list[bytes]:
    """Distinct camera-like JPEGs of `size` (width, height; smooth gradients plus noise, about
    10-20 kB at 320x240)."""
    rng = np.random.default_rng(seed)
    width, height = size
    base = np.linspace(0, 255, width, dtype=np.float32)[None, :, None].repeat(height, 0).repeat(3, 2)
    out = []
    for _ in range(count):
        pixels = np.clip(base + rng.normal(0, 12, base.shape), 0, 255).astype(np.uint8)
        buffer = io.BytesIO()
        Image.fromarray(pixels).save(buffer, "JPEG", quality=85)
        out.append(buffer.getvalue())
    return out


DOOR_SCENE_SIZE = W, H = 640, 480   # what the UI tests and bench.ui label


def door_panels(i: int) -> list[tuple[int, int, int, int]]:
    """The door panels door_scene(i) paints, (x1, y1, x2, y2) in pixels: one, or two for odd i."""
    x = 60 + 37 * (i % 9)
    return [(x, 90, x + 120, 400)] + ([(x + 220, 110, x + 300, 390)] if i % 2 else [])


def door_scene(i: int) -> bytes:
    """A corridor-like JPEG with one or two dark door panels (different for every i)."""
    rng = np.random.default_rng(i)
    img = np.zeros((H, W, 3), np.uint8)
    img[:] = (170 + 3 * (i % 10), 175, 185)
    img[int(H * 0.8):] = (120, 110, 100)
    for (x1, y1, x2, y2), colour in zip(door_panels(i), ((70, 50, 40), (40, 60, 90))):
        cv2.rectangle(img, (x1, y1), (x2, y2), colour, -1)
    img = np.clip(img.astype(np.int16) + rng.integers(-6, 7, img.shape), 0, 255).astype(np.uint8)
    return cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
