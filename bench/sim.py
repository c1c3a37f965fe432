"""Benchmark: the simulator's images per second, against plain MuJoCo rendering of the same views.

Run: .venv/bin/python -m bench.sim [--buildings 2] [--workers 2]

What is measured, honestly:
- ours: `sim.simulate` end to end on `--buildings` buildings (floor plan, map, graph, poses,
  one or two segmentation passes per view, RGB for the views kept, views segmented and then
  dropped, sensor model, JPEG, COCO), wall-clock, with `--workers` processes; images per second
  of what it keeps;
- the peer: one `mujoco.Renderer` drawing only RGB images of the first building's scene from
  the very poses ours kept, in one process: the floor under any MuJoCo-based dataset builder;
- the ratio ours (per process) / peer, and the projected time for the default set
  (10 buildings, about 5,500 images) at the measured parallel rate, and from the CPU time each
  building took (what two cores of its own would need, whatever else runs on the machine).
Other processes on the machine slow both alike; the load average is printed with the machine.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("LP_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from bench._common import machine  # noqa: E402
from sim import simulate  # noqa: E402
from sim.building import generate_building  # noqa: E402
from sim.camera import PinholeCamera, Pose  # noqa: E402
from sim.scene import build_scene  # noqa: E402

DEFAULT_SET_IMAGES = 5500


def peer_rgb_rate(seed: int, folder: Path) -> tuple[float, int]:
    """Plain RGB renders per second of building 0's scene from the poses ours kept."""
    building = generate_building(np.random.default_rng([seed, 0]), "building_00")
    scene = build_scene(building)
    images = json.loads((folder / "annotations.json").read_text())["images"]
    camera = PinholeCamera()
    model = scene.model
    data = mujoco.MjData(model)
    cam = model.camera("robot").id
    renderer = mujoco.Renderer(model, camera.height, camera.width)
    try:
        started = time.perf_counter()
        for image in images:
            x, y, yaw = image["pose"]
            pose = Pose(x, y, yaw, image["camera_height"], image["pitch"])
            model.cam_pos[cam] = (pose.x, pose.y, pose.height)
            model.cam_quat[cam] = camera.quaternion(pose)
            mujoco.mj_kinematics(model, data)
            renderer.update_scene(data, camera=cam)
            renderer.render()
        seconds = time.perf_counter() - started
    finally:
        renderer.close()
    return len(images) / seconds, len(images)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--buildings", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=11)
    args = parser.parse_args()
    gl = os.environ["MUJOCO_GL"]
    print(f"machine: {machine(f'MuJoCo {mujoco.__version__}, MUJOCO_GL={gl}')}")
    with tempfile.TemporaryDirectory(prefix="bench-sim-") as tmp:
        started = time.perf_counter()
        folders = simulate(Path(tmp) / "out", buildings=args.buildings, seed=args.seed,
                           workers=args.workers)
        wall = time.perf_counter() - started
        report = json.loads((Path(tmp) / "out" / "simulate.json").read_text())
        images = report["images"]
        per_process = [b["images"] / b["seconds"] for b in report["buildings"]]
        peer, peer_images = peer_rgb_rate(args.seed, folders[0])
    ours = images / wall
    ours_single = float(np.mean(per_process))
    print(f"ours: {images} images ({report['boxes']} boxes) from {args.buildings} buildings in "
          f"{wall:.1f} s with {args.workers} processes = {ours:.2f} images/s "
          f"({ours_single:.2f} images/s per process)")
    print(f"peer (plain MuJoCo RGB render, same poses, 1 process): {peer:.2f} images/s over "
          f"{peer_images} images")
    print(f"ratio ours per process / peer: {ours_single / peer:.3f}  "
          f"(the peer draws 1 RGB pass per kept image; ours 1 RGB + 1-2 segmentation passes, "
          f"plus segmentation of views it then drops)")
    cpu_per_image = sum(b["cpu_seconds"] for b in report["buildings"]) / images
    print(f"CPU time per kept image: {cpu_per_image * 1000:.0f} ms (all stages, this process's "
          f"threads); on {args.workers} cores of its own the default set would take "
          f"{DEFAULT_SET_IMAGES * cpu_per_image / args.workers / 60:.1f} min")
    projected = DEFAULT_SET_IMAGES / ours
    print(f"projected default set ({DEFAULT_SET_IMAGES} images, {args.workers} processes): "
          f"{projected / 60:.1f} min (target < 10 min: {'met' if projected < 600 else 'NOT met'} "
          f"at this load)")


if __name__ == "__main__":
    main()
