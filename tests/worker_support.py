"""Real labelled environments for the worker tests: drawn room images with doors whose boxes are
known exactly, stored and labelled through the storage API as a technician would."""
from __future__ import annotations

import io
import threading

import numpy as np
from PIL import Image, ImageDraw

from storage import Box, DoorStatus


def door_scene(seed: int, width: int = 160, height: int = 120) -> tuple[bytes, list[Box]]:
    """A PNG of a wall with 0-2 doors (closed: a panel in a frame; open: a dark opening with the
    panel swung aside) and the doors' boxes."""
    rng = np.random.default_rng(seed)
    wall = tuple(int(c) for c in rng.integers(150, 230, 3))
    image = Image.new("RGB", (width, height), wall)
    draw = ImageDraw.Draw(image)
    floor = int(height * rng.uniform(0.75, 0.85))
    draw.rectangle([0, floor, width, height], fill=tuple(int(c) for c in rng.integers(60, 120, 3)))
    boxes, x = [], int(rng.integers(4, 20))
    for _ in range(int(rng.integers(0, 3))):
        w, h = int(rng.integers(28, 44)), int(rng.integers(60, floor - 8))
        if x + w + 4 > width:
            break
        y1 = floor - h
        status = DoorStatus(int(rng.integers(0, 2)))
        draw.rectangle([x, y1, x + w, floor], fill=(90, 60, 30))  # frame
        if status == DoorStatus.CLOSED:
            draw.rectangle([x + 3, y1 + 3, x + w - 3, floor], fill=tuple(int(c) for c in rng.integers(100, 200, 3)))
            draw.ellipse([x + w - 9, y1 + h // 2, x + w - 6, y1 + h // 2 + 3], fill=(20, 20, 20))
        else:
            draw.rectangle([x + 3, y1 + 3, x + w - 3, floor], fill=(25, 25, 30))
            draw.polygon([(x + 3, y1 + 3), (x + 10, y1 + 8), (x + 10, floor - 2), (x + 3, floor)],
                         fill=tuple(int(c) for c in rng.integers(100, 200, 3)))
        boxes.append(Box(x, y1, x + w, floor, status))
        x += w + int(rng.integers(10, 30))
    noise = rng.integers(-6, 7, size=(height, width, 3))
    pixels = np.clip(np.asarray(image, dtype=np.int16) + noise, 0, 255).astype(np.uint8)
    out = io.BytesIO()
    Image.fromarray(pixels).save(out, "PNG")
    return out.getvalue(), boxes


def add_scenes(store, env_id: int, count: int, *, seed: int = 0) -> dict[int, list[Box]]:
    """Store `count` drawn captures; returns {capture id: its true boxes}."""
    truth = {}
    for i in range(count):
        data, boxes = door_scene(seed * 100_000 + i)
        capture = store.add_capture(env_id, data, robot="test-robot", lighting="day")
        truth[capture.id] = boxes
    return truth


def label_quarter(store, env_id: int, quarter: int, truth: dict[int, list[Box]], *,
                  author: str = "ana", seconds: float = 24.0) -> int:
    """Save the true boxes of every capture of the quarter (and the time spent); returns how many."""
    captures = store.captures(env_id, quarter=quarter)
    for capture in captures:
        store.save_boxes(capture.id, truth[capture.id], author=author, base_version=capture.version)
        store.record_label_time(capture.id, seconds, author)
    return len(captures)


TINY_INPUT = {"input_short": 96, "input_max": 128}


def tiny_general(store) -> None:
    """A `small` general detector at a tiny input size, as the data directory's own GD (random
    weights: the tests check the protocol's mechanics, not the detector's quality)."""
    from app.worker.settings import LOCAL_GENERAL
    from models import Detector
    from models.config import get_config

    Detector.build(get_config("small").with_(**TINY_INPUT)).save(store.data_dir / LOCAL_GENERAL)


def tiny_settings(store, *, epochs: int = 1, batch_size: int = 2, recipe: dict | None = None, **changes) -> None:
    """Worker settings for tests: a 1-2 epoch recipe at the tiny input (with `recipe`'s other
    fields), no debounce, fast polls; no pre-labels and no assist models unless asked."""
    from app.worker.settings import WorkerSettings

    recipe = {"epochs": epochs, "batch_size": batch_size, "scales": [96], "max_size": 128, **(recipe or {})}
    WorkerSettings(**{"qualified_recipe": recipe, "debounce_s": 0.0, "poll_s": 0.1, "heartbeat_s": 0.3,
                      "prelabel": False, "assist": False, **changes}).save(store)


class WorkerThread(threading.Thread):
    """`run_worker(data_dir, threads=1, **options)` in a thread, stopped by its `stop` event; the
    error it raised, if any. `with WorkerThread(store) as worker:` starts it and stops it after."""

    def __init__(self, store, **options):
        super().__init__(daemon=True)
        self.data_dir, self.options, self.error = store.data_dir, options, None
        self.stop = threading.Event()

    def run(self) -> None:
        from app.worker.run import run_worker

        try:
            run_worker(self.data_dir, threads=1, stop_event=self.stop, **self.options)
        except BaseException as error:  # handed to the test, which fails with it
            self.error = error

    def finish(self, timeout: float = 120.0) -> None:
        self.join(timeout)
        assert not self.is_alive(), "the worker did not finish"
        assert self.error is None, self.error

    def __enter__(self) -> "WorkerThread":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.join(120)
