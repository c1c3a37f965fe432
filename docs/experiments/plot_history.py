"""Learning curves of a training run, for the model card: loss and held-out AP per epoch.

    .venv/bin/python docs/experiments/plot_history.py RUN.work/history.jsonl [MORE.jsonl ...] OUT.png
        [--title T]

Reads the `history.jsonl` that `models.train.train` appends to at each epoch's end (training
loss, and with --val the held-out loss and AP@0.5 per status in both modes, for each --val
folder) and writes one PNG: losses on the left, then one AP panel per held-out folder. It also
prints the epoch table of each held-out folder in the card's Markdown layout. Several histories
are a chain of runs, each started from the one before's weights (`train-general --init`): their
epochs and minutes continue from the one before.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def read(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def chained(histories: list[list[dict]]) -> list[dict]:
    """Runs one after another as one history: epochs numbered on, seconds counted on."""
    out, epochs, seconds = [], 0, 0.0
    for history in histories:
        for r, spent in zip(history, minutes(history)):
            out.append({**r, "epoch": epochs + r["epoch"], "seconds": seconds + 60 * spent})
        if history:
            epochs, seconds = out[-1]["epoch"], out[-1]["seconds"]
    return out


def minutes(history: list[dict]) -> list[float]:
    """Training minutes up to each epoch's end. A resumed run's clock restarts at 0, so each
    restart adds the minutes before it."""
    out, offset, previous = [], 0.0, 0.0
    for r in history:
        if r["seconds"] < previous:
            offset += previous
        previous = r["seconds"]
        out.append((offset + r["seconds"]) / 60)
    return out


def held_out_sets(history: list[dict]) -> list[str | None]:
    """The held-out folders of a run, in --val order; [None] for a run with one (only "val")."""
    names = [name for r in history for name in (r.get("val_sets") or {})]
    return list(dict.fromkeys(names)) or [None]


def held_out(r: dict, name: str | None) -> dict:
    if name is None:
        return r.get("val") or {}
    return (r.get("val_sets") or {}).get(name) or {}


def markdown(history: list[dict], name: str | None = None) -> str:
    rows = ["| epoch | training loss | held-out loss | AP@0.5 standard closed / open | paper closed / open | minutes |",
            "|---|---|---|---|---|---|"]
    for r, spent in zip(history, minutes(history)):
        v = held_out(r, name)
        std, paper = v.get("ap50") or {}, v.get("ap50_paper") or {}
        rows.append(f"| {r['epoch']} | {r['loss']:.2f} | {v.get('loss', float('nan')):.2f} | "
                    f"{std.get('closed', 0):.3f} / {std.get('open', 0):.3f} | "
                    f"{paper.get('closed', 0):.3f} / {paper.get('open', 0):.3f} | {spent:.1f} |")
    return "\n".join(rows)


def plot(history: list[dict], out: Path, title: str) -> None:
    epochs = [r["epoch"] for r in history]
    sets = held_out_sets(history)
    figure, (losses, *panels) = plt.subplots(1, 1 + len(sets), figsize=(5.5 * (1 + len(sets)), 4))
    lines = losses.plot(epochs, [r["loss"] for r in history], "o-", label="training (all groups and layers)")
    twin = None
    for name, colour in zip(sets, ("tab:orange", "tab:purple", "tab:brown", "tab:gray")):
        points = [(r["epoch"], held_out(r, name)["loss"]) for r in history if held_out(r, name)]
        if points:  # another scale: the inference queries' last layer only
            twin = twin or losses.twinx()
            label = f"held-out {Path(name).name if name else ''} (inference queries)"
            lines += twin.plot(*zip(*points), "s-", color=colour, label=label)
    if twin:
        twin.set_ylabel("held-out loss")
    losses.set(xlabel="epoch", ylabel="training loss", title="loss")
    losses.legend(lines, [line.get_label() for line in lines], loc="upper right")
    for name, ap in zip(sets, panels):
        for key, style, mode in (("ap50", "-", "standard"), ("ap50_paper", "--", "paper (ρc 0.75)")):
            for status, colour in (("closed", "tab:red"), ("open", "tab:green")):
                points = [(r["epoch"], held_out(r, name)[key][status]) for r in history
                          if held_out(r, name).get(key, {}).get(status) is not None]
                if points:
                    ap.plot(*zip(*points), style, color=colour, marker="o", label=f"{status}, {mode}")
        ap.set(xlabel="epoch", ylabel="AP@0.5", ylim=(0, 1), title=f"held-out AP@0.5 {name or ''}")
        ap.grid(alpha=0.3)
        ap.legend(loc="upper left", fontsize=8)
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(out, dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("history", type=Path, nargs="+", help="one run's history, or a chain of runs'")
    parser.add_argument("out", type=Path)
    parser.add_argument("--title", default="general detector (small), from scratch")
    args = parser.parse_args()
    history = chained([read(path) for path in args.history])
    plot(history, args.out, args.title)
    for name in held_out_sets(history):
        print(f"\n{name or 'held-out'}:\n{markdown(history, name)}")


if __name__ == "__main__":
    main()
