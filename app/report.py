"""The qualification report of one environment, from the rows the worker stored.

    document = build_report(store, env, mode="paper")   # what `doorqual report --json` prints
    paths = write_report(store, env, document)           # reports/<env>/report.json + 2 PNGs

The table is the paper's layout (models.table.table): GD, QD25, QD50, QD75 (QD100 when
deployed, flagged as having no honest test set), AP per status with the increment over the row
above, TP% / FP% / BFD% at rho_c, and the hours of labelling each row's training data cost. An
environment labelled in the active order has its rows by labelled share instead, GD, QD15,
QD25, QD50, QD75 (QD100), each of the four naming its order ("QD15 (active)"); only models of
the environment's current order fill them.
Each row uses the newest fresh evaluation of that row's model on the test quarter (a stale one
only when there is no fresh one, and then it says so). When the test quarter holds day and night
captures, each row is also scored on each lighting apart ("by_tag"). Then what each technician
did: captures labelled, active hours, captures per hour and how many of their captures someone
else changed afterwards. Plots: AP against the % of the building's data used (with the GD
baseline), and TP/FP/BFD against rho_c for the latest QD (the paper's Fig. 8).
"""
from __future__ import annotations

import json
import re
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from app.errors import UsageError
from labeling.importer import AUTHOR as IMPORT_AUTHOR
from models import metrics
from models.rows import fraction, ordered_row, row_label, table_rows_of
from models.table import format_by_tag, format_table, table
from models.self_training import SELF_TRAINING_COUNTS
from storage.quarters import QUARTERS, TEST_QUARTER
from storage.queue import JobQueue
from storage.records import TechnicianWork
from storage.results import EvaluationRecord, ModelRecord, Results
from vocabulary import PROTOCOL, RHO_C, TABLE_ROWS, TEST_SPLIT

FRACTION_OF = {row: fraction(row) for row in TABLE_ROWS}  # % of the building's data each row trains on


def qualification_table(store, env_id: int, *, mode: str = "paper", picked=None) -> dict[str, Any]:
    """The environment's qualification table as every view shows it (`doorqual report`, the
    API, the Dashboard, the plots): models.table.table(...) of `latest_rows`, plus, per row,
    its model, whether it is stale and when it was evaluated ("by_tag" {lighting: scores} when
    its evaluation was split by lighting), and the self-training counts of a self-trained row.

    A row's label hours: GD 0 (it trains on no label of the building); a qualified row what
    its training recorded, else the hours its quarters took so far."""
    if mode not in metrics.MODES:
        raise UsageError(f"unknown evaluation mode {mode!r}; use paper or standard")
    order = store.environment(env_id).label_order
    picked = latest_rows(store, env_id) if picked is None else picked
    evaluations = {name: document for name, (_, document, _) in picked.items()}
    hours = {q: store.label_hours(env_id, [q]) for q in QUARTERS}
    sizes = {name: document.get("train_images") for name, (_, document, _) in picked.items()
             if document.get("train_images") is not None}
    document = table(evaluations, mode=mode, label_hours=hours, train_images=sizes, order=order)
    for row in document["rows"]:
        model, evaluation, stale = picked[row["name"]]
        row.update({"model_id": model.id, "stale": stale, "evaluated": evaluation["evaluated"]})
        if row["name"] != "GD":
            row["label_hours"] = model.label_hours if model.label_hours is not None else row["label_hours"]
        row.update({key: evaluation[key] for key in SELF_TRAINING_COUNTS if key in evaluation})
    document["quarter_hours"] = hours
    return document


def build_report(store, environment, *, mode: str = "paper") -> dict[str, Any]:
    """The report document: `qualification_table`; the environment's labelling progress;
    "sweep" (TP/FP/BFD against rho_c of the latest QD); "technicians" (technician_rows)."""
    picked = latest_rows(store, environment.id)
    report = qualification_table(store, environment.id, mode=mode, picked=picked)
    hours = report.pop("quarter_hours")
    report["environment"] = environment.name
    report["quarters"] = {q: {"total": c.total, "labelled": c.labelled, "skipped": c.skipped,
                              "complete": c.complete}
                          for q, c in store.quarter_counts(environment.id).items()}
    report["test_label_hours"] = hours[TEST_QUARTER]
    report["sweep"] = _latest_qd_sweep(picked)
    report["technicians"] = technician_rows(store, environment.id)
    return report


def technicians(store, env_id: int) -> list[TechnicianWork]:
    """Store.technician_work of the environment without the importer: imported labels are
    nobody's labelling work."""
    return [work for work in store.technician_work(env_id) if work.author != IMPORT_AUTHOR]


def technician_rows(store, env_id: int) -> list[dict[str, Any]]:
    """[{"technician", "captures_labelled", "active_hours", "captures_per_hour" (None without
    recorded time), "changed_by_others" (captures), "changed_share" (0..1, None when they
    labelled none)}], one per technician, by name."""
    return [{"technician": work.author, "captures_labelled": work.captures_labelled,
             "active_hours": work.active_hours, "captures_per_hour": work.captures_per_hour,
             "changed_by_others": work.changed_by_others, "changed_share": work.changed_share}
            for work in technicians(store, env_id)]


def latest_rows(store, env_id: int) -> dict[str, tuple[ModelRecord, dict[str, Any], bool]]:
    """{row name: (model, evaluate_detector-shaped document, stale)} for the rows of the
    environment's label order that have an evaluation on its test quarter (a row the order
    picks captures for only from a model trained in that order)."""
    results = Results(store)
    order = store.environment(env_id).label_order
    names = table_rows_of(order)
    groups: dict[tuple, dict[str, EvaluationRecord]] = {}
    for evaluation in results.evaluations(environment_id=env_id, split=TEST_SPLIT):
        key = (evaluation.model_id, evaluation.job_id, evaluation.fingerprint)
        groups.setdefault(key, {})[evaluation.mode] = evaluation
    best: dict[str, tuple[tuple, ModelRecord, dict[str, Any], bool]] = {}
    for (model_id, _, _), modes in groups.items():
        if set(modes) != set(metrics.MODES):
            continue
        model = results.model(model_id)
        if model.kind == "qualified" and model.environment_id != env_id:
            continue
        paper, standard = modes["paper"], modes["standard"]
        stale = paper.stale or standard.stale or model.stale
        rank = (not stale, paper.id)  # fresh beats stale, then newest
        name = model.row_name
        # The order that picked the row's captures must be the environment's (GD and QD100: none).
        if name not in names or picked_by(name, order) != picked_by(name, model.label_order):
            continue
        if name not in best or rank > best[name][0]:
            best[name] = (rank, model, _document(results, paper, standard), stale)
    return {name: best[name][1:] for name in names if name in best}


def picked_by(name: str, order: str) -> str:
    """The order that picks row `name`'s training captures when `order` is in force: `order`
    for the rows it picks, else the protocol's (whose quarters or whole building they are)."""
    return order if ordered_row(name, order) else PROTOCOL


def _document(results: Results, paper: EvaluationRecord, standard: EvaluationRecord) -> dict[str, Any]:
    """Two stored mode rows back into models.evaluation.evaluate_detector's shape."""
    scores = paper.result or {}
    document = {
        "iou": scores.get("iou"), "rho_c": scores.get("rho_c"), "images": scores.get("images"),
        "negative_images": scores.get("negative_images"), "paper": paper.result,
        "standard": standard.result,
        "robot": {k: scores.get(k) for k in ("gt", "tp", "fp", "bfd", "duplicates", "detections",
                                              "tp_pct", "fp_pct", "bfd_pct")},
        "sweep": paper.sweep or [], "evaluated": paper.created,
    }
    job = JobQueue(results.store).find(paper.job_id) if paper.job_id is not None else None
    if job is not None and job.result:
        document["train_images"] = job.result.get("train_images")
        document.update({key: job.result[key] for key in SELF_TRAINING_COUNTS if key in job.result})
    return document


def _latest_qd_sweep(picked: dict[str, tuple]) -> dict[str, Any] | None:
    for name in ("QD75", "QD50", "QD25"):
        if name in picked:
            return {"name": name, "rows": picked[name][1]["sweep"]}
    return None


# --- text and files -----------------------------------------------------------------------------

def format_report(report: dict[str, Any]) -> str:
    """The paper's layout (models.table.format_table) with labelling progress and staleness,
    the rows by lighting when the test quarter was split, and the technicians' figures."""
    quarters = report["quarters"]
    progress = ", ".join(f"q{q} {c['labelled'] + c['skipped']}/{c['total']}" for q, c in quarters.items())
    lines = [f"environment {report['environment']}: labelled {progress}"]
    if not report["rows"]:
        lines.append("no evaluation yet: label the test quarter (4) and let a worker run (`doorqual worker`)")
    else:
        lines.append(format_table(report))
        hours = ", ".join(f"{row_label(r)} {r['label_hours']:.2f} h" for r in report["rows"]
                          if r["label_hours"] is not None)
        lines.append(f"labelling (training data): {hours}; test quarter {report['test_label_hours']:.2f} h")
        self_trained = self_training_text(report["rows"])
        if self_trained:
            lines.append(self_trained)
        stale = [row_label(r) for r in report["rows"] if r["stale"]]
        if stale:
            lines.append(f"stale (labels changed since; a re-run is queued): {', '.join(stale)}")
        by_lighting = format_by_tag(report, "lighting")
        if by_lighting:
            lines += ["", by_lighting]
    if report["technicians"]:
        lines += ["", format_technicians(report["technicians"])]
    return "\n".join(lines)


def self_training_text(rows: list[dict[str, Any]]) -> str:
    """"self-training: QD15 (active) 126 of 198 other training captures pseudo-labelled, ..." for
    the rows whose model also learnt from its teacher's pseudo-labels; "" when none did."""
    parts = [f"{row_label(r)} {r['pseudo_images']} of {r['unlabelled_images']}" for r in rows
             if r.get("unlabelled_images")]
    return f"self-training: {', '.join(parts)} other training captures pseudo-labelled" if parts else ""


def format_technicians(rows: list[dict[str, Any]]) -> str:
    """One line per technician: captures labelled, active hours, captures per hour, and how many
    (and what share) of their captures someone else changed afterwards."""
    w = max([10] + [len(r["technician"]) for r in rows])
    lines = [f"{'Technician':<{w}} {'Labelled':>8} {'Hours':>6} {'Per hour':>8} {'Changed by others':>17}"]
    for r in rows:
        rate = "--" if r["captures_per_hour"] is None else f"{r['captures_per_hour']:.1f}"
        share = "--" if r["changed_share"] is None else f"{100 * r['changed_share']:.0f}%"
        changed = f"{r['changed_by_others']} ({share})"
        lines.append(f"{r['technician']:<{w}} {r['captures_labelled']:>8} {r['active_hours']:>6.2f} {rate:>8} "
                     f"{changed:>17}")
    return "\n".join(lines)


def report_dir(store, environment) -> Path:
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", environment.name).strip("._") or "env"
    return store.data_dir / "reports" / f"{environment.id}-{safe}"


def write_report(store, environment, report: dict[str, Any], out_dir: str | Path | None = None) -> list[Path]:
    """report.json and the two PNG plots into `out_dir` (default reports/<id>-<env>/)."""
    out = Path(out_dir) if out_dir is not None else report_dir(store, environment)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise UsageError(f"cannot write the report to {out}: {error.strerror}; pass another --out") from None
    paths = [out / "report.json"]
    paths[0].write_text(json.dumps(report, indent=2, default=str) + "\n")
    if report["rows"]:
        paths.append(plot_ap(report, out / "ap_vs_data.png"))
    if report["sweep"]:
        paths.append(plot_sweep(report, out / "tp_fp_bfd_vs_rho_c.png"))
    return paths


def plot_ap(report: dict[str, Any], path: Path) -> Path:
    """AP per status (%) against the % of the building's data used for training; GD dashed."""
    rows = [r for r in report["rows"] if r["name"] in FRACTION_OF and r["name"] != "QD100"]
    with _plot(path) as axes:
        for status, colour in (("closed", "tab:red"), ("open", "tab:green")):
            points = [(FRACTION_OF[r["name"]], 100 * r["ap"][status]) for r in rows if r["ap"][status] is not None]
            if points:
                axes.plot(*zip(*points), marker="o", color=colour, label=f"{status}")
            gd = next((r for r in rows if r["name"] == "GD" and r["ap"][status] is not None), None)
            if gd is not None:
                axes.axhline(100 * gd["ap"][status], color=colour, linestyle="--", linewidth=1,
                             label=f"GD baseline ({status})")
        ticks = sorted({0, 25, 50, 75} | {FRACTION_OF[r["name"]] for r in rows})
        axes.set(xlabel="% of the building's data used for fine-tuning", ylabel=f"AP (%, {report['mode']} mode)",
                 title=f"{report['environment']}: AP vs labelled data", xticks=ticks, ylim=(0, 100))
    return path


def plot_sweep(report: dict[str, Any], path: Path) -> Path:
    """TP%, FP%, BFD% of GT doors against rho_c for the latest qualified detector."""
    sweep = report["sweep"]
    rows = sweep["rows"]
    rho = [r["rho_c"] for r in rows]
    with _plot(path) as axes:
        for kind, colour in (("tp", "tab:green"), ("fp", "tab:orange"), ("bfd", "tab:red")):
            axes.plot(rho, [r[f"{kind}_pct"] if r[f"{kind}_pct"] is not None else float("nan") for r in rows],
                      marker=".", color=colour, label=f"{kind.upper()} %")
        axes.axvline(report["rho_c"] or RHO_C, color="grey", linestyle=":", linewidth=1, label="ρc used")
        axes.set(xlabel="confidence threshold ρc", ylabel="% of GT doors",
                 title=f"{report['environment']}: {sweep['name']} robot metrics vs ρc")
    return path


@contextmanager
def _plot(path: Path):
    """One report figure: yields its axes, then adds grid and legend and writes `path`."""
    import matplotlib
    matplotlib.use("Agg")  # no display on a server
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(5.5, 3.8), dpi=120)
    try:
        yield axes
        axes.grid(alpha=0.3)
        axes.legend(fontsize=8)
        figure.tight_layout()
        figure.savefig(path)
    finally:
        plt.close(figure)
