"""Choose a candidate general detector, then decide whether it ships: the card's rule, in one place.

    .venv/bin/python docs/experiments/choose_general.py choose SCORES.jsonl... [--exclude MODEL ...]
    .venv/bin/python docs/experiments/choose_general.py ship SCORES.jsonl... --model CKPT [--fresh PREFIX]

Reads the records `score_general.py` writes (one JSON line per model and set).

`choose` (on the selection sets: `real`, the real photos held out from the shipped detector —
`datasets/real/val`, the whole validation set (`val-b` for the day P8-a, trained on val-a, was
shipped) — and the simulated buildings `b08` and `b09`): of the candidates that find real doors better than the shipped
detector — its real AP exceeded in both modes and for both statuses — the one with the highest
mean of the six standard APs (closed and open on real, b08 and b09). Prints its path; exit 1
when none qualifies.

`ship` (on the fresh buildings, sets named `fresh...` or `--fresh PREFIX...`, rendered after the choice): the mean
standard AP per status of the chosen model and of the shipped detector over the fresh sets both
were scored on. The candidate ships when, for each status, it reaches the floor or, where the
shipped detector itself is under the floor, at least the shipped detector's AP. Prints the
verdict; exit 0 when it ships, 1 when it does not.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from models.weights import GENERAL_DETECTOR  # noqa: E402

# The shipped detector, as score_general.py names it when run from the repository's root. (The
# decisions recorded before 2026-12-21 were made against models/weights/general-small.pt and
# its real AP, 0.205 / 0.022 standard, 0.163 / 0.000 paper; the later ones of that day against
# mnv2-oid's P4-r, the file's weights until P6-ol replaced them: 0.373 / 0.219, 0.308 / 0.102;
# then against P6-ol's 0.384 / 0.221, 0.314 / 0.165 on the whole of datasets/real/val; for a day
# against P8-a's on val-b, 0.465 / 0.423, 0.415 / 0.370. Those were scored in padded batches, see
# SHIPPED_REAL.)
SHIPPED = f"models/weights/{GENERAL_DETECTOR}"
STATUSES = ("closed", "open")
SELECTION_SETS = ("real", "b08", "b09")
# The renders-only detector of 2026-12-12 on a fresh building: what a new detector must keep.
FRESH_FLOOR = {"closed": 0.70, "open": 0.66}
# The shipped detector's AP on the real photos held out from it, the whole of datasets/real/val
# (models/weights/README.md), which a candidate must beat there; each photo predicted unpadded, as
# the robot sees it (until 2026-12-22's fix to Detector.predict_batch a photo was padded to its
# batch-mates' size, which moved its scores).
SHIPPED_REAL = {"standard": {"closed": 0.388, "open": 0.245}, "paper": {"closed": 0.326, "open": 0.186}}


def read(paths: list[str]) -> list[dict]:
    return [json.loads(line) for path in paths for line in open(path) if line.strip()]


def beats_shipped_on_real(record: dict) -> bool:
    return all(record[mode][status] > SHIPPED_REAL[mode][status] for mode in SHIPPED_REAL for status in STATUSES)


def choose(records: list[dict], exclude: set[str]) -> tuple[str | None, dict[str, float]]:
    """The chosen model (or None) and every candidate's mean of the six standard APs."""
    aps, real_ok = defaultdict(list), {}
    for r in records:
        if r["model"] in exclude or r["model"] == SHIPPED or r["set"] not in SELECTION_SETS:
            continue
        aps[r["model"]] += [r["standard"][s] for s in STATUSES]
        if r["set"] == "real":
            real_ok[r["model"]] = beats_shipped_on_real(r)
    means = {m: sum(v) / len(v) for m, v in aps.items() if len(v) == 2 * len(SELECTION_SETS)}
    qualified = [m for m in means if real_ok.get(m)]
    return (max(qualified, key=means.get) if qualified else None), means


def fresh_means(records: list[dict], model: str, sets: set[str]) -> dict[str, float]:
    rows = [r for r in records if r["model"] == model and r["set"] in sets]
    return {s: sum(r["standard"][s] for r in rows) / len(rows) for s in STATUSES}


def ship(records: list[dict], model: str, prefix: str = "fresh") -> tuple[bool, dict, dict, list[str]]:
    by_model = defaultdict(set)
    for r in records:
        if r["set"].startswith(prefix):
            by_model[r["model"]].add(r["set"])
    sets = by_model[model] & by_model[SHIPPED]
    if not sets:
        raise SystemExit(f"no set named {prefix}... scored for both {model} and {SHIPPED}: score both "
                         "with score_general.py --set freshNN=DIR ...")
    candidate, shipped = fresh_means(records, model, sets), fresh_means(records, SHIPPED, sets)
    ok = all(candidate[s] >= FRESH_FLOOR[s] or (shipped[s] < FRESH_FLOOR[s] and candidate[s] >= shipped[s])
             for s in STATUSES)
    return ok, candidate, shipped, sorted(sets)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("step", choices=("choose", "ship"))
    parser.add_argument("scores", nargs="+", help="score_general.py records (.jsonl)")
    parser.add_argument("--exclude", nargs="*", default=[], help="models not to choose among")
    parser.add_argument("--model", help="the chosen model (ship)")
    parser.add_argument("--fresh", default="fresh", help="ship: the fresh sets' name prefix (fresh-g: one decision's)")
    args = parser.parse_args(argv)
    records = read(args.scores)
    if args.step == "choose":
        chosen, means = choose(records, set(args.exclude))
        for model, mean in sorted(means.items(), key=lambda kv: -kv[1]):
            print(f"# {model}: mean of six standard APs {mean:.3f}", file=sys.stderr)
        if chosen is None:
            print("# no candidate beats the shipped detector on the real photos", file=sys.stderr)
            return 1
        print(chosen)
        return 0
    if not args.model:
        parser.error("ship needs --model CKPT (what `choose` printed)")
    ok, candidate, shipped, sets = ship(records, args.model, args.fresh)
    pair = lambda ap: " / ".join(f"{ap[s]:.3f}" for s in STATUSES)  # noqa: E731
    print(f"{'ships' if ok else 'does not ship'}: {args.model} {pair(candidate)} against {SHIPPED} "
          f"{pair(shipped)} (standard, closed / open, mean of {', '.join(sets)}; floor "
          f"{pair(FRESH_FLOOR)})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
