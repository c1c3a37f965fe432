"""`app.demo.ensure_demo`: the held-out demo building, simulated with MuJoCo and imported once."""
import os

import pytest

from storage import Store

pytestmark = pytest.mark.slow


def test_demo_is_simulated_imported_with_poses_and_map_once(tmp_path):
    os.environ.setdefault("MUJOCO_GL", "osmesa")
    from app.demo import DEMO_ENV, ensure_demo
    from app.ui.mapview import load_map

    store = Store.open(tmp_path / "data")
    env = ensure_demo(store, spacing=4.0, heights=(0.7,))
    captures = store.captures(env.id)
    assert env.name == DEMO_ENV and len(captures) >= 4
    assert all(c.state == "unlabelled" and c.pose is not None for c in captures)
    assert all(store.boxes(c.id) == [] for c in captures)  # the technician labels them
    counts = store.quarter_counts(env.id)
    assert max(c.total for c in counts.values()) - min(c.total for c in counts.values()) <= 1
    grid, resolution, _origin = load_map(store, env.id)
    assert grid.ndim == 3 and resolution > 0
    again = ensure_demo(store, spacing=4.0, heights=(0.7,))
    assert again.id == env.id and len(store.captures(env.id)) == len(captures)
