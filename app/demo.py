"""The demo building of `doorqual serve --demo`: simulated, imported once, ready to label.

The building comes from `sim.simulate` with a building index the general detector's training
never uses (`DEMO_BUILDING`; `train-general` data starts at building 0 and stays far below
it), so the demo shows a real qualification: the detector has never seen these rooms. Its
captures go in unlabelled, through `labeling.importer.import_path` (the technician labels
them); the occupancy grid is kept for the map view.
"""
from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
from pathlib import Path

from labeling.importer import import_path
from labeling.quarters import ingest_order
from storage import Store
from storage.records import Environment

DEMO_ENV = "demo-building"
DEMO_BUILDING = 100  # held out: the general detector trains on buildings 0.. (far fewer than 100)
DEMO_SEED = 100


def ensure_demo(store: Store, *, spacing: float = 1.0, heights=(0.1, 0.7),
                sim_dir: str | Path | None = None) -> Environment:
    """The demo environment, simulating and importing it the first time only. The simulator's
    output (with its ground truth) is kept in `sim_dir` when given, else thrown away."""
    existing = {e.name: e for e in store.environments()}
    if DEMO_ENV in existing and store.captures(existing[DEMO_ENV].id):
        return existing[DEMO_ENV]
    from sim import simulate  # MuJoCo is only needed the first time

    env = existing.get(DEMO_ENV) or store.create_environment(DEMO_ENV, seed=DEMO_SEED)
    with tempfile.TemporaryDirectory(prefix="doorqual-demo-") as tmp:
        (folder,) = simulate(Path(sim_dir or Path(tmp) / "sim"), buildings=1, seed=DEMO_SEED, spacing=spacing,
                             heights=tuple(heights), first_building=DEMO_BUILDING)
        _add_posed(store, env, folder)
        import_path(store, folder / "images", DEMO_ENV, fmt="images", robot="sim")
        _keep_map(store, env, folder)
    return store.environment(DEMO_ENV)


def _add_posed(store: Store, env: Environment, folder: Path) -> None:
    """Captures whose pose the simulator recorded go in with it (the map view needs poses),
    in the importer's order so the quarters are exactly those of a plain import."""
    annotations = folder / "annotations.json"
    if not annotations.exists():
        return
    images = [i for i in json.loads(annotations.read_text()).get("images", []) if i.get("pose")]
    if not images:
        return
    blobs = [(folder / "images" / Path(i["file_name"]).name).read_bytes() for i in images]
    shas = [hashlib.sha256(b).hexdigest() for b in blobs]
    for index in ingest_order(env.seed, shas):
        info = images[index]
        pose = info["pose"]
        pose = (pose["x"], pose["y"], pose["yaw"]) if isinstance(pose, dict) else tuple(pose[:3])
        store.add_capture(env.id, blobs[index], robot="sim", pose=pose,
                          camera_height=info.get("camera_height"),
                          lighting=info.get("lighting", "unknown"))


def _keep_map(store: Store, env: Environment, folder: Path) -> None:
    from app.ui.mapview import map_dir

    if not (folder / "map.png").exists() or not (folder / "map.yaml").exists():
        return
    target = map_dir(store, env.id)
    target.mkdir(parents=True, exist_ok=True)
    for name in ("map.png", "map.yaml"):
        shutil.copyfile(folder / name, target / name)
