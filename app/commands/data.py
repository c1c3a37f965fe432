"""Data commands: `env create|list|set`, `import`, `export`, `prepare-real`.

Handlers open the store at `--data`, call `labeling`, and print through `app.cli.emit`; bad input
raises StoreError / LabelError / UsageError, which the CLI reports in one line (exit 2).
"""
from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

from app.errors import UsageError
from labeling.exporter import WRITERS
from labeling.importer import FORMATS
from storage.records import LABEL_ORDERS
from vocabulary import ACTIVE


def register(subparsers, common: argparse.ArgumentParser) -> None:
    env = subparsers.add_parser("env", parents=[common], help="create, list and set up environments")
    actions = env.add_subparsers(dest="env_command", required=True, parser_class=type(env))
    create = actions.add_parser("create", parents=[common], help="create an environment")
    create.add_argument("name", metavar="NAME", help="e.g. lab-floor-1")
    create.add_argument("--seed", type=int, default=None, help="seed of the quarter split (default random)")
    create.set_defaults(func=env_create)
    listing = actions.add_parser("list", parents=[common], help="list environments with label progress")
    listing.set_defaults(func=env_list)
    setter = actions.add_parser("set", parents=[common], help="change an environment's settings")
    setter.add_argument("name", metavar="NAME")
    setter.add_argument("--order", required=True, choices=LABEL_ORDERS,
                        help="what the labelling UI offers after the test quarter: the protocol's quarters 1, 2, 3 "
                             "(rows QD25, QD50, QD75) or the training captures ranked by what the latest model "
                             "does not know and by coverage of the map (rows QD15, QD25, QD50, QD75 by labelled "
                             "share)")
    setter.set_defaults(func=env_set)

    importer = subparsers.add_parser("import", parents=[common],
                                     help="import images, a COCO/VOC/YOLO export or a ROS bag")
    importer.add_argument("path", metavar="PATH")
    importer.add_argument("--env", required=True, metavar="NAME", help="environment to import into")
    importer.add_argument("--format", default="auto", choices=FORMATS)
    importer.add_argument("--classes", metavar="MAP",
                          help='class names to statuses, e.g. "closed=closed,open=open,semi=closed" '
                               "(targets: closed, open, ignore)")
    importer.add_argument("--on-conflict", choices=["first", "skip", "error"], default="first",
                          help="the same image twice with different boxes (Roboflow's split copies): keep the "
                               "first copy's boxes in split order train, valid, test (default), leave the image "
                               "out, or stop with nothing imported")
    importer.add_argument("--topic", metavar="T", help="ROS bag: the image topic")
    importer.add_argument("--fps", type=float, default=1.0, metavar="F", help="ROS bag: frames per second (1)")
    importer.add_argument("--pose-topic", metavar="T", help="ROS bag: the pose topic (default: found)")
    importer.add_argument("--robot", metavar="NAME", help="robot that took the images")
    importer.set_defaults(func=import_command)

    exporter = subparsers.add_parser("export", parents=[common], help="export an environment's labels")
    exporter.add_argument("--env", required=True, metavar="NAME")
    exporter.add_argument("--format", required=True, choices=list(WRITERS))
    exporter.add_argument("--out", required=True, metavar="DIR", help="a new or empty folder")
    exporter.set_defaults(func=export_command)

    real = subparsers.add_parser("prepare-real", parents=[common],
                                 help="real photo sets (val with statuses, train) from the DoorDetect data set")
    real.add_argument("source", metavar="DOORDETECT", help="the DoorDetect folder (classes.txt, images/, labels/)")
    real.add_argument("--out", required=True, metavar="DIR",
                      help="a new or empty folder for val/ (and its halves val-a/, val-b/), train/ and backgrounds/")
    real.add_argument("--statuses", metavar="CSV", default=None,
                      help="door statuses (columns image,door,status,first,second; default: the ones "
                           "doorqual ships, labelled for DoorDetect)")
    doorways = real.add_mutually_exclusive_group()
    doorways.add_argument("--doorways", metavar="CSV", default=None,
                          help="open doors' doorway frames (columns image,door,x1,y1,x2,y2,same_as; default: "
                               "the ones doorqual ships): an open door is boxed by doorway and leaf, as the "
                               "simulator boxes it")
    doorways.add_argument("--leaf-boxes", action="store_true",
                          help="keep DoorDetect's boxes of open doors' leaves (no doorway file)")
    real.add_argument("--sheet", action="store_true", help="also write val-sheet.png, a sample of labelled crops")
    real.set_defaults(func=prepare_real_command)


def _store(args):
    from storage import Store

    return Store.open(args.data)


def env_create(args) -> None:
    from app.cli import emit

    with _store(args) as store:
        env = store.create_environment(args.name, seed=args.seed)
    emit(args, asdict(env), f"created environment {env.name} (id {env.id}, split seed {env.seed})")


def env_list(args) -> None:
    from app.cli import emit

    rows = []
    with _store(args) as store:
        for env in store.environments():
            counts = store.quarter_counts(env.id)
            rows.append({**asdict(env), "captures": sum(c.total for c in counts.values()),
                         "quarters": {q: {"total": c.total, "labelled": c.labelled, "skipped": c.skipped}
                                      for q, c in counts.items()},
                         "label_hours": round(store.label_hours(env.id), 3)})
    lines = [f"{'name':24} {'captures':>8}  {'order':8}  labelled per quarter (Q1 Q2 Q3 Q4)"]
    for row in rows:
        done = "  ".join(f"{q['labelled']}/{q['total']}" for q in row["quarters"].values())
        lines.append(f"{row['name']:24} {row['captures']:>8}  {row['label_order']:8}  {done}")
    emit(args, {"environments": rows}, "\n".join(lines) if rows else
         "no environments yet; create one with `doorqual env create NAME`")


def env_set(args) -> None:
    from app.cli import emit

    with _store(args) as store:
        env = store.set_label_order(store.environment(args.name).id, args.order)
    what = ("the training captures ranked by what the latest model does not know and by coverage of the map; "
            "report rows QD15, QD25, QD50, QD75 by labelled share" if env.label_order == ACTIVE else
            "quarters 1, 2, 3 in turn; report rows QD25, QD50, QD75")
    emit(args, asdict(env), f"environment {env.name}: after the test quarter the labelling UI offers {what}")


def import_command(args) -> None:
    from app.cli import emit
    from labeling.importer import import_path

    if not args.fps > 0:
        raise UsageError(f"--fps must be a positive number, got {args.fps}")
    with _store(args) as store:
        summary = import_path(store, args.path, args.env, fmt=args.format, classes=args.classes,
                              topic=args.topic, fps=args.fps, pose_topic=args.pose_topic, robot=args.robot,
                              on_conflict=args.on_conflict)
    emit(args, summary.to_dict(), summary.text())


def export_command(args) -> None:
    from app.cli import emit
    from labeling.exporter import export_env

    with _store(args) as store:
        result = export_env(store, args.env, args.format, args.out)
    emit(args, result, f"exported {result['images']} image(s) of {result['environment']} "
         f"({result['labelled']} labelled: {result['boxes']['closed']} closed, {result['boxes']['open']} "
         f"open boxes; {result['unlabelled']} unlabelled) as {result['format']} to {result['out']}")


def prepare_real_command(args) -> None:
    from app.cli import emit
    from labeling.realsets import DOORWAY_FILE, STATUS_FILE, status_sheet, write_real_sets

    doorways = None if args.leaf_boxes else args.doorways or DOORWAY_FILE
    counts = write_real_sets(args.source, args.out, args.statuses or STATUS_FILE, doorways)
    if args.sheet:
        counts["sheet"] = str(status_sheet(Path(args.out) / "val", Path(args.out) / "val-sheet.png"))
    val, train = counts["val"], counts["train"]
    emit(args, counts, f"{args.out}/val: {val['images']} photos, {val['closed']} closed and {val['open']} open doors "
                       f"({counts['val_images_left_out']} photos with a door of unreadable status left out), "
                       f"in halves val-a ({counts['val-a']['images']}) and val-b ({counts['val-b']['images']}) "
                       "for two-fold estimates\n"
                       f"{args.out}/train: {train['images']} photos, {train['doors']} doors "
                       f"({train['closed']} closed, {train['open']} open, {train['unknown']} without a status)")
