"""Fixtures of the browser tests: a real store with real JPEG captures, the UI serving it."""
import os

import cv2
import numpy as np
import pytest

from tests.e2e import browser

W, H = 640, 480


def door_scene(i: int) -> bytes:
    """A corridor-like JPEG with one or two dark door panels (different for every i)."""
    rng = np.random.default_rng(i)
    img = np.zeros((H, W, 3), np.uint8)
    img[:] = (170 + 3 * (i % 10), 175, 185)
    img[int(H * 0.8):] = (120, 110, 100)
    x = 60 + 37 * (i % 9)
    cv2.rectangle(img, (x, 90), (x + 120, 400), (70, 50, 40), -1)
    if i % 2:
        cv2.rectangle(img, (x + 220, 110), (x + 300, 390), (40, 60, 90), -1)
    img = np.clip(img.astype(np.int16) + rng.integers(-6, 7, img.shape), 0, 255).astype(np.uint8)
    return cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()


@pytest.fixture(scope="session", autouse=True)
def _needs_browser():
    if not browser.available():
        pytest.skip("needs Debian chromium and Python playwright (make test installs both)")
    os.environ.setdefault("MUJOCO_GL", "osmesa")


@pytest.fixture
def labelled_store(tmp_path):
    from storage import Store

    store = Store.open(tmp_path / "data")
    env = store.create_environment("corridor", seed=7)
    for i in range(8):
        store.add_capture(env.id, door_scene(i), robot="giraff", pose=(0.5 * i, 1.0, 0.2 * i))
    return store


@pytest.fixture
def ui(labelled_store):
    import torch

    from app.ui import start_ui

    torch.set_num_threads(1)
    # Stored pre-labels only: these tests draw their boxes, and the shipped detector's live
    # suggestions would take the clicks (test_ui_technician.py labels with those).
    running = start_ui(labelled_store.data_dir, on_the_fly=False)
    yield running
    running.stop()
