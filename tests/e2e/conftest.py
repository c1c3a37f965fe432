"""Fixtures of the browser tests: a real store with real JPEG captures, the UI serving it."""
import os

import pytest

from bench import browser
from bench._common import DOOR_SCENE_SIZE, door_scene

W, H = DOOR_SCENE_SIZE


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
