"""The qualification dashboard of one client: jobs with live progress, the table, the plot, the
rows by lighting (when the test quarter holds day and night captures) and the technicians.

The rows come straight from what the worker stores (the job queue, its models and evaluations);
`Dashboard.refresh()` is called every couple of seconds and only touches the GUI when
something changed, so an idle dashboard costs nothing in the browser.
"""
from __future__ import annotations

import html
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import viser

from app import deployment
from app.report import qualification_table, self_training_text, technicians
from models.rows import fraction, table_rows_of  # noqa: F401  (table_rows_of: the rows of an order)
from models.table import percent
from models.self_training import SELF_TRAINING_COUNTS
from storage import Store
from storage.queue import JobQueue
from storage.records import TechnicianWork

MAX_JOB_BARS = 6


@dataclass(frozen=True)
class LightingScores:
    """One row's scores on the test captures of one lighting."""

    lighting: str
    images: int
    ap_closed: float | None
    ap_open: float | None
    tp_pct: float | None
    fp_pct: float | None
    bfd_pct: float | None


@dataclass(frozen=True)
class Row:
    name: str
    ap_closed: float | None
    ap_open: float | None
    tp_pct: float | None
    fp_pct: float | None
    bfd_pct: float | None
    label_hours: float | None  # None: not known (a row of an order whose training recorded none)
    stale: bool
    by_lighting: tuple[LightingScores, ...] = ()  # empty unless the evaluation was split by lighting
    order: str | None = None  # the order that picked its training captures, when not the protocol's
    pseudo_images: int | None = None      # self-trained: the other training captures pseudo-labelled,
    unlabelled_images: int | None = None  # of those offered (models.self_training.SELF_TRAINING_COUNTS)

    @property
    def label(self) -> str:
        """The row's name as the table shows it: with its order when that is not the protocol's."""
        return f"{self.name} ({self.order})" if self.order else self.name


def active_jobs(store: Store, limit: int = MAX_JOB_BARS) -> list[dict]:
    """Running jobs first, then queued ones, then the latest finished ones; each a dict of the
    fields a job bar shows."""
    keys = ("id", "kind", "state", "progress", "epoch", "epochs", "loss", "eta_s", "error", "payload")
    return [{key: getattr(job, key) for key in keys} for job in JobQueue(store).recent(limit)]


def qualification_rows(store: Store, env_id: int, mode: str = "paper") -> list[Row]:
    """The rows of the environment's qualification table, as `doorqual report` has them
    (app.report.qualification_table: the same evaluation of each row, the same label hours),
    with the scores per lighting when the evaluation was split."""
    return [Row(r["name"], r["ap"]["closed"], r["ap"]["open"], r["tp_pct"], r["fp_pct"], r["bfd_pct"],
                r["label_hours"], r["stale"], _by_lighting(r.get("by_tag") or {}), r.get("order"),
                *(r.get(key) for key in SELF_TRAINING_COUNTS))
            for r in qualification_table(store, int(env_id), mode=mode)["rows"]]


def table_markdown(rows: list[Row]) -> str:
    if not rows:
        return "_No evaluation yet: label the test quarter (4) to get the GD baseline._"
    lines = ["| model | AP closed | Δ | AP open | Δ | TP % | FP % | BFD % | label h |",
             "|---|---|---|---|---|---|---|---|---|"]
    previous: Row | None = None
    for r in rows:
        name = r.label + (" (stale)" if r.stale else "") + (" ¹" if r.name == "QD100" else "")
        lines.append("| " + " | ".join([
            name, _pct(r.ap_closed), _delta(r.ap_closed, previous and previous.ap_closed),
            _pct(r.ap_open), _delta(r.ap_open, previous and previous.ap_open),
            _num(r.tp_pct), _num(r.fp_pct), _num(r.bfd_pct), _num(r.label_hours, 2)]) + " |")
        previous = r
    if any(r.name == "QD100" for r in rows):
        lines.append("\n¹ QD100 trains on the test quarter too: it has no honest test set.")
    self_trained = self_training_text([asdict(r) for r in rows])
    if self_trained:
        lines.append(f"\n{self_trained[0].upper()}{self_trained[1:]}.")
    return "\n".join(lines)


def _by_lighting(by_tag: dict) -> tuple[LightingScores, ...]:
    """A table row's "by_tag" ({lighting: scores}, models.table.tag_scores) as LightingScores,
    in its order."""
    found = []
    for lighting, scores in by_tag.items():
        ap = scores.get("ap") or {}
        found.append(LightingScores(lighting, scores.get("images") or 0, ap.get("closed"), ap.get("open"),
                                    scores.get("tp_pct"), scores.get("fp_pct"), scores.get("bfd_pct")))
    return tuple(found)


def lighting_markdown(rows: list[Row]) -> str:
    """Each row's AP and TP / FP / BFD on day and night test captures apart; "" when no row's
    evaluation was split by lighting."""
    split = [r for r in rows if r.by_lighting]
    if not split:
        return ""
    lines = ["**By lighting (paper mode, on the test quarter)**", "",
             "| model | lighting | images | AP closed | AP open | TP % | FP % | BFD % |",
             "|---|---|---|---|---|---|---|---|"]
    for r in split:
        for k, s in enumerate(r.by_lighting):
            lines.append("| " + " | ".join([
                r.label if k == 0 else "", s.lighting, str(s.images), _pct(s.ap_closed), _pct(s.ap_open),
                _num(s.tp_pct), _num(s.fp_pct), _num(s.bfd_pct)]) + " |")
    return "\n".join(lines)


def technicians_markdown(works: list[TechnicianWork]) -> str:
    """One line per technician: captures labelled, active hours, captures per hour, and the
    captures someone else changed afterwards (count and share)."""
    if not works:
        return "_No labels saved yet._"
    lines = ["| technician | labelled | active h | per hour | changed by others |", "|---|---|---|---|---|"]
    for w in works:
        share = "" if w.changed_share is None else f" ({100 * w.changed_share:.0f} %)"
        name = html.escape(w.author).replace("|", "\\|")  # a name must not end the table's cell
        lines.append("| " + " | ".join([name, str(w.captures_labelled), f"{w.active_hours:.2f}",
                                        _num(w.captures_per_hour), f"{w.changed_by_others}{share}"]) + " |")
    return "\n".join(lines)


def plot_data(rows: list[Row]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x = % of the building's captures used (GD = 0), y = AP closed / open in %."""
    pts = [(fraction(r.name), r.ap_closed, r.ap_open) for r in rows if r.name != "QD100"]  # no honest test
    x = np.array([p[0] for p in pts], dtype=np.float64)
    closed = np.array([np.nan if p[1] is None else 100 * p[1] for p in pts], dtype=np.float64)
    opened = np.array([np.nan if p[2] is None else 100 * p[2] for p in pts], dtype=np.float64)
    return x, closed, opened


def deployed_model(store: Store, env_id: int) -> Path | None:
    """The checkpoint to deploy (app.deployment), or None."""
    found = deployment.deployed(store, env_id)
    return found[1] if found else None


class Dashboard:
    """The Dashboard tab's widgets for one client."""

    def __init__(self, client: viser.ClientHandle, store: Store) -> None:
        self.client, self.store = client, store
        self.env_id: int | None = None
        self._shown: tuple | None = None
        gui = client.gui
        gui.add_markdown("**Jobs**")
        self.bars = []
        for _ in range(MAX_JOB_BARS):
            text = gui.add_markdown("", visible=False)
            bar = gui.add_progress_bar(0.0, visible=False)
            self.bars.append((text, bar))
        self.no_jobs = gui.add_markdown("_No jobs yet._")
        gui.add_markdown("**Qualification (paper mode, on the test quarter)**")
        self.table = gui.add_markdown(table_markdown([]))
        self.plot = gui.add_uplot(
            (np.array([0.0]), np.array([np.nan]), np.array([np.nan])),
            ({"label": "% of training data"},
             {"label": "AP closed %", "stroke": "red", "width": 2},
             {"label": "AP open %", "stroke": "green", "width": 2}),
            title="AP vs labelled data", scales={"x": {"time": False, "range": [0, 75]}, "y": {"range": [0, 100]}},
            aspect=1.6)
        self.lighting = gui.add_markdown("", visible=False)
        gui.add_markdown("**Technicians**")
        self.technicians = gui.add_markdown(technicians_markdown([]))
        self.download = gui.add_button("Download the deployed model", disabled=True)
        self.download.on_click(lambda event: self._send_model(event.client, "pt"))
        self.download_onnx = gui.add_button("Download it for the robot (ONNX)", disabled=True)
        self.download_onnx.on_click(lambda event: self._send_model(event.client, "onnx"))

    def refresh(self) -> None:
        if self.env_id is None:
            return
        jobs = active_jobs(self.store)
        rows = qualification_rows(self.store, self.env_id)
        model = deployed_model(self.store, self.env_id)
        works = technicians(self.store, self.env_id)
        shown = (json.dumps(jobs, default=str), rows, str(model), works)
        if shown == self._shown:
            return
        self._shown = shown
        with self.client.atomic():
            for (text, bar), job in zip(self.bars, jobs + [None] * MAX_JOB_BARS):
                text.visible = bar.visible = job is not None
                if job is None:
                    continue
                text.content = _job_line(job)
                bar.value = 100.0 * float(job["progress"] or 0.0)
                bar.animated = job["state"] == "running"
                bar.color = {"failed": "red", "done": "green"}.get(job["state"], "blue")
            self.no_jobs.visible = not jobs
            self.table.content = table_markdown(rows)
            self.lighting.content = lighting_markdown(rows)
            self.lighting.visible = bool(self.lighting.content)
            self.technicians.content = technicians_markdown(works)
            x, closed, opened = plot_data(rows)
            if len(x):
                self.plot.data = (x, closed, opened)
            self.download.disabled = self.download_onnx.disabled = model is None

    def _send_model(self, client: viser.ClientHandle | None, fmt: str) -> None:
        found = deployment.deployed(self.store, self.env_id) if self.env_id is not None else None
        if client is None or found is None:
            return
        if fmt == "onnx":
            client.add_notification("Preparing the ONNX file", "exporting and checking it against torch…",
                                    auto_close_seconds=5.0)
        path = deployment.robot_file(found[1], fmt)
        client.send_file_download(path.name, path.read_bytes(), save_immediately=True)


def _job_line(job: dict) -> str:
    parts = [f"#{job['id']} {html.escape(str(job['kind']))} · {job['state']}"]
    if job["epochs"]:
        parts.append(f"epoch {job['epoch'] or 0}/{job['epochs']}")
    if job["loss"] is not None:
        parts.append(f"loss {job['loss']:.3f}")
    if job["eta_s"] and job["state"] == "running":
        parts.append(f"ETA {int(job['eta_s']) // 60} min {int(job['eta_s']) % 60} s")
    if job["error"]:
        parts.append("error: " + html.escape(str(job["error"]).splitlines()[0][:120]))
    return " · ".join(parts)


def _pct(value: float | None) -> str:
    return percent(value, digits=1, missing="–")


def _num(value: float | None, digits: int = 1) -> str:
    return percent(value, scale=1, digits=digits, missing="–")


def _delta(value: float | None, before: float | None) -> str:
    return "" if value is None or before is None else percent(value - before, digits=1, signed=True)
