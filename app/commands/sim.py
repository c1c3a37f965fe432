"""Simulator commands: `simulate` (buildings to COCO folders) and `plan-poses` (poses on a map)."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from app.errors import UsageError


def _heights(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"heights must be metres separated by commas, e.g. 0.1,0.7; got {text!r}")
    if not values:
        raise argparse.ArgumentTypeError("give at least one camera height, e.g. --heights 0.7")
    return values


def register(subparsers, common: argparse.ArgumentParser) -> None:
    sim = subparsers.add_parser("simulate", parents=[common],
                                help="render simulated buildings with doors into COCO folders")
    sim.add_argument("--out", required=True, metavar="DIR", help="folder for building_NN/ folders")
    sim.add_argument("--buildings", type=int, default=10, metavar="N", help="how many (10)")
    sim.add_argument("--seed", type=int, default=0, metavar="S", help="same seed, same data (0)")
    sim.add_argument("--first-building", type=int, default=0, metavar="I",
                     help="index of the first building (to extend a set or hold one out)")
    sim.add_argument("--spacing", type=float, default=1.0, metavar="M",
                     help="metres between capture positions (1.0, the paper's D)")
    sim.add_argument("--heights", type=_heights, default=(0.1, 0.7), metavar="H,H",
                     help="camera heights in metres (0.1,0.7)")
    sim.add_argument("--lighting", choices=["day", "night", "both"], default="day",
                     help="one capture session per lighting (day)")
    sim.add_argument("--preview", action="store_true",
                     help="also write preview.png contact sheets (open green, closed red)")
    sim.add_argument("--workers", type=int, default=None, metavar="P",
                     help="rendering processes (default: 2 or the cores there are)")
    sim.add_argument("--randomise", nargs="?", const="{}", default=None, metavar="JSON",
                     help="domain randomisation: textures, any colours, tinted lights, floating distractors, "
                          "doors open from 20 degrees (for detectors that must work on real cameras); "
                          "JSON changes its fields, e.g. '{\"composite_share\": 0.3, \"distractors\": [0, 0]}' "
                          "(sim/randomise.py)")
    sim.add_argument("--photos", metavar="DIR",
                     help="with --randomise: door-free photos for textures and for pasting doors onto "
                          "(doorqual prepare-real writes backgrounds/)")
    sim.set_defaults(func=simulate_command)

    plan = subparsers.add_parser("plan-poses", parents=[common],
                                 help="navigation graph and capture poses on a map_server map")
    plan.add_argument("map", metavar="MAP.yaml")
    plan.add_argument("--spacing", type=float, default=1.0, metavar="M", help="metres between positions (1.0)")
    plan.add_argument("--clearance", type=float, default=0.3, metavar="M",
                      help="metres from obstacles the graph keeps (0.3)")
    plan.add_argument("--prune", type=float, default=1.0, metavar="M",
                      help="dead-end branches shorter than this are cut (1.0)")
    plan.add_argument("--yaws", type=int, default=8, metavar="K", help="headings per position (8)")
    plan.add_argument("--heights", type=_heights, default=(0.1, 0.7), metavar="H,H",
                      help="camera heights in metres (0.1,0.7)")
    plan.add_argument("--out", required=True, metavar="poses.json",
                      help="poses file; a PNG of the plan is written next to it")
    plan.set_defaults(func=plan_poses_command)


def simulate_command(args) -> None:
    from app.cli import emit
    from sim import simulate

    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be at least 1, got {args.workers}")
    if args.photos and args.randomise is None:
        raise UsageError("--photos are textures for --randomise: add --randomise or drop --photos")
    config = None
    if args.randomise is not None:
        from sim.dataset import CaptureConfig
        from sim.errors import SimError
        from sim.randomise import Randomisation

        try:
            changes = json.loads(args.randomise)
        except ValueError:
            changes = None
        if not isinstance(changes, dict):
            raise UsageError(f"--randomise {args.randomise!r} is not a JSON object; give the fields to change, "
                             "e.g. '{\"composite_share\": 0.3}'")
        try:
            randomisation = Randomisation.from_dict(
                {**changes, "photos": str(Path(args.photos).resolve()) if args.photos else None})
        except SimError as error:
            raise UsageError(f"--randomise: {error}") from None
        randomisation.photo_files()  # a wrong folder fails here, not in a worker
        config = CaptureConfig(randomise=randomisation)

    def progress(summary: dict) -> None:
        if not args.json:
            sys.stderr.write(f"{summary['building']}: {summary['images']} images, {summary['boxes']} "
                             f"boxes ({summary['open']} open, {summary['closed']} closed) in "
                             f"{summary['seconds']} s\n")

    folders = simulate(args.out, buildings=args.buildings, seed=args.seed, spacing=args.spacing,
                       heights=args.heights, lighting=args.lighting, preview=args.preview,
                       first_building=args.first_building, workers=args.workers, config=config,
                       progress=progress)
    report = json.loads((Path(args.out) / "simulate.json").read_text())
    report["folders"] = [str(f) for f in folders]
    emit(args, report, f"{report['images']} images, {report['boxes']} boxes in {len(folders)} "
                       f"buildings under {args.out} ({report['seconds']} s)")


def plan_poses_command(args) -> None:
    from app.cli import emit
    from PIL import Image

    from sim.navgraph import build_navgraph
    from sim.occupancy import OccupancyGrid
    from sim.plan_image import draw_plan
    from sim.poses import poses_at, sample_positions

    out = Path(args.out)
    if out.suffix.lower() != ".json":
        raise UsageError(f"--out {out} should name a .json file, e.g. --out poses.json")
    if not out.parent.is_dir():
        raise UsageError(f"folder {out.parent} does not exist: create it or choose another --out")
    grid = OccupancyGrid.load(args.map)
    nav = build_navgraph(grid, clearance=args.clearance, prune=args.prune)
    positions = sample_positions(nav, args.spacing)
    poses = poses_at(positions, args.yaws, args.heights)
    document = {
        "map": str(Path(args.map)), "spacing": args.spacing, "clearance": args.clearance,
        "yaws": args.yaws, "heights": list(args.heights),
        "positions": [[round(float(x), 4), round(float(y), 4)] for x, y in positions],
        "poses": [{"x": round(p.x, 4), "y": round(p.y, 4), "yaw": round(p.yaw, 6),
                   "height": p.height} for p in poses],
        "graph": nav.to_dict(),
    }
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(document))
    tmp.replace(out)
    picture = out.with_suffix(".png")
    Image.fromarray(draw_plan(grid, nav, positions, args.yaws)).save(picture)
    summary = {"poses": len(poses), "positions": len(positions), "graph_nodes": nav.graph.number_of_nodes(),
               "graph_length_m": round(nav.length, 2), "out": str(out), "picture": str(picture)}
    emit(args, summary, f"{len(positions)} positions, {len(poses)} poses on a {nav.length:.1f} m "
                        f"graph -> {out} (picture {picture})")
