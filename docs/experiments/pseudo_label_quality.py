"""Experiment: how right a teacher's pseudo-labels are against the simulator's truth.

    .venv/bin/python docs/experiments/pseudo_label_quality.py --work runs/active-order/TAG \\
        --dataset building_08 --seed 0 --order active-cover15-w0.5-nearest [--threads 2]

The teacher is a QD15 model the active-order experiment kept (docs/experiments/active_order.py,
its row `ORDER-QD15.json` in WORK/DATASET/seedS); the captures it pseudo-labels are the other
training captures of that split, as there. At the recipe's min score: the captures used, those whose pseudo-labels are exactly their
true doors ("right"), and per status the pseudo boxes matching a true door of that status at
IoU >= 0.5 (greedy, best first), the pseudo boxes in all and the true doors in the captures used;
then the same with a door of either status matching (what pseudo-labels without statuses,
`pseudo_statuses` False, teach).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "docs/experiments"))

MATCH_IOU = 0.5


def matched(pseudo, truth, same_status: bool = True) -> tuple[dict[int, list[int]], bool]:
    """{status: [matching pseudo boxes, pseudo boxes, true doors]} of one capture, and whether
    its pseudo-labels are exactly its doors; `same_status` False: a box matches a door of
    either status (counted under the box's status), as pseudo-labels without statuses train."""
    from models.metrics import box_iou

    counts = {0: [0, 0, 0], 1: [0, 0, 0]}
    for label in truth.labels.tolist():
        counts[int(label)][2] += 1
    for label in pseudo.labels.tolist():
        counts[int(label)][1] += 1
    if len(pseudo.boxes) and len(truth.boxes):
        overlap = box_iou(pseudo.boxes[:, None], truth.boxes[None], paper=False)
        if same_status:
            overlap = np.where(pseudo.labels[:, None] == truth.labels[None, :], overlap, 0.0)
        used_truth: set[int] = set()
        for i in np.argsort(-overlap.max(axis=1)):
            j = next((j for j in np.argsort(-overlap[i]) if j not in used_truth and overlap[i, j] >= MATCH_IOU), None)
            if j is not None:
                used_truth.add(int(j))
                counts[int(pseudo.labels[i])][0] += 1
    right = all(c[0] == c[1] == c[2] for c in counts.values())
    return counts, right


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", required=True, help="the active-order experiment's tree (runs/active-order/TAG)")
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--order", required=True, help="the kept order whose QD15 model is the teacher")
    parser.add_argument("--min-score", type=float, default=None, help="default the small-qd recipe's")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)

    import torch

    import active_order
    from models import Detector
    from models.pseudo_labels import pseudo_samples
    from models.recipes import SMALL_QUALIFIED

    torch.set_num_threads(args.threads)
    min_score = SMALL_QUALIFIED.pseudo_min_score if args.min_score is None else args.min_score
    folder = active_order.DATASETS.get(args.dataset, Path(args.dataset))
    building = active_order.load_building(Path(folder).name, Path(folder), args.seed, None)
    place = Path(args.work) / building.name / f"seed{args.seed}"
    row = json.loads((place / f"{args.order}-QD15.json").read_text())
    labelled = set(row["selection"])
    rest = [building.samples[i] for i in building.pool if Path(building.samples[i].image).name not in labelled]
    truth = {s.image_id: s for s in rest}
    teacher = Detector.load(place / f"fit-{row['fit']}.pt")
    print(f"{building.name} seed {args.seed}, teacher {args.order} QD15: {len(rest)} other training captures, "
          f"{sum(len(s.labels) for s in rest)} doors; min score {min_score}")
    print(f"{'used':>5} {'right':>5}   closed: matched / boxes / doors   open: matched / boxes / doors")
    for made in [pseudo_samples(teacher, rest, min_score=min_score)]:
        total, right, doors_found = {0: [0, 0, 0], 1: [0, 0, 0]}, 0, 0
        for pseudo in made:
            counts, exact = matched(pseudo, truth[pseudo.image_id])
            right += exact
            for status in total:
                total[status] = [a + b for a, b in zip(total[status], counts[status])]
            doors_found += sum(c[0] for c in matched(pseudo, truth[pseudo.image_id], same_status=False)[0].values())
        boxes = sum(c[1] for c in total.values())
        doors = sum(c[2] for c in total.values())
        precision = sum(c[0] for c in total.values()) / max(1, boxes)
        print(f"{len(made):>5} {right:>5}   {' / '.join(map(str, total[0])):>24}   "
              f"{' / '.join(map(str, total[1])):>20}   precision {precision:.2f}; as doors, status aside: "
              f"precision {doors_found / max(1, boxes):.2f}, {doors_found} of {doors} doors found")
    return 0


if __name__ == "__main__":
    sys.exit(main())
