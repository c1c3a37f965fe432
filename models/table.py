"""The qualification table: one row per evaluated detector, in the paper's layout (AP per
status, the increment over the row above, TP / FP / BFD at rho_c, label hours), several
environments aggregated as the paper's Table I, and all of it as text.

    document = table({"GD": gd_evaluation, "QD25": evaluation, ...}, mode="paper")
    print(format_table(document))
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from models import metrics
from models.config import ModelError
from models.rows import ordered_row, row_label, table_rows_of
from vocabulary import PROTOCOL, ROW_ORDER, TRAINING_QUARTERS

NOT_TESTED = "QD100 is trained on the test quarter too: its scores are not an honest test"


def _increment(now: float | None, before: float | None) -> float | None:
    """Relative increment over the row above, as the paper's tables (70% = 0.70)."""
    if now is None or before is None or before == 0:
        return None
    return (now - before) / before


def row(name: str, evaluation: Mapping[str, Any], *, mode: str = "paper", above: Mapping[str, Any] | None = None,
        label_hours: float | None = None, train_images: int | None = None,
        order: str = PROTOCOL) -> dict[str, Any]:
    """One row of the table from one evaluation (see table_rows); `above` is the previous row;
    `order` picked its training captures (a row of an order other than the protocol's says so
    in "order" and has no "training_quarters")."""
    if mode not in metrics.MODES:
        raise ModelError(f"unknown evaluation mode {mode!r}; use 'paper' or 'standard'")
    ap = dict(evaluation[mode]["ap"])

    def difference(status: str) -> float | None:
        if above is None or ap[status] is None or above["ap"][status] is None:
            return None
        return ap[status] - above["ap"][status]

    out = {
        "name": name,
        "ap": ap,
        "increment": {s: _increment(ap[s], above["ap"][s]) if above else None for s in metrics.STATUSES},
        "increment_points": {s: difference(s) for s in metrics.STATUSES},
        "ap_paper": dict(evaluation["paper"]["ap"]),
        "ap_standard": dict(evaluation["standard"]["ap"]),
        **{key: evaluation["robot"][key] for key in ("gt", "tp", "fp", "bfd", "tp_pct", "fp_pct", "bfd_pct")},
        "training_quarters": None if ordered_row(name, order) else list(TRAINING_QUARTERS.get(name, ())),
        "train_images": train_images,
        "label_hours": label_hours,
    }
    if ordered_row(name, order):
        out["order"] = order
    split = tag_scores(evaluation, mode)
    if split is not None:
        out["by_tag"] = split
    if name == "QD100":
        out["note"] = NOT_TESTED
    return out


def tag_scores(evaluation: Mapping[str, Any], mode: str = "paper") -> dict[str, dict[str, Any]] | None:
    """A row's scores per tag of its test images, or None when the evaluation was not split.

    {tag: {"images", "gt", "ap" (of `mode`), "ap_paper", "ap_standard", "tp", "fp", "bfd",
    "tp_pct", "fp_pct", "bfd_pct"}}, from the "by_tag" of each mode's document
    (models.evaluation.score with tags).
    """
    paper = evaluation["paper"].get("by_tag")
    standard = (evaluation.get("standard") or {}).get("by_tag") or {}
    if not paper:
        return None
    out = {}
    for tag, scores in paper.items():
        standard_ap = dict(standard[tag]["ap"]) if tag in standard else None
        out[tag] = {
            "images": scores["images"],
            "gt": scores["gt"],
            "ap": dict(scores["ap"]) if mode == "paper" else standard_ap,
            "ap_paper": dict(scores["ap"]),
            "ap_standard": standard_ap,
            **{key: scores[key] for key in ("tp", "fp", "bfd", "tp_pct", "fp_pct", "bfd_pct")},
        }
    return out


def table_rows(evaluations: Mapping[str, Mapping[str, Any]], *, mode: str = "paper",
               label_hours: Mapping[int, float] | None = None,
               train_images: Mapping[str, int] | None = None, order: str = PROTOCOL) -> list[dict[str, Any]]:
    """The table of `qualify --json`, one row per evaluated detector, in GD, QD25 ... order
    (with `order` "active": GD, QD15, QD25 ..., those four naming their order).

    evaluations: {row name: evaluate_on_test(...)}; mode picks which AP fills "ap".
    Each row: "name", "ap" {"closed", "open"} (0..1), "increment" (relative to the row above,
    0.70 = +70 %, None for the first row or when the row above is 0), "increment_points" (AP
    difference), "ap_paper", "ap_standard", "gt", "tp", "fp", "bfd", "tp_pct", "fp_pct",
    "bfd_pct" (0..100 of gt), "training_quarters", "train_images", "label_hours" (hours spent
    labelling its training quarters; GD 0; None when unknown), for QD100 a "note", and when
    its evaluation was split by tags a "by_tag" (see tag_scores); a row of the active order has
    "order" and its label hours only from the caller (quarters do not say what it cost).
    """
    names = table_rows_of(order)
    unknown = sorted(set(evaluations) - set(names))
    if unknown:
        raise ModelError(f"unknown table rows {unknown}; rows are {list(names)}")
    rows: list[dict[str, Any]] = []
    for name in (n for n in names if n in evaluations):
        quarters = TRAINING_QUARTERS.get(name, ())
        hours = None
        if label_hours is not None and not ordered_row(name, order) and all(q in label_hours for q in quarters):
            hours = float(sum(label_hours[q] for q in quarters))
        rows.append(row(name, evaluations[name], mode=mode, above=rows[-1] if rows else None,
                        label_hours=hours, train_images=(train_images or {}).get(name), order=order))
    return rows


def table(evaluations: Mapping[str, Mapping[str, Any]], *, mode: str = "paper",
          label_hours: Mapping[int, float] | None = None,
          train_images: Mapping[str, int] | None = None, order: str = PROTOCOL) -> dict[str, Any]:
    """The whole `qualify --json` document: {"rows", "mode", "iou", "rho_c", "test_images", "gt"}
    (see table_rows for `order`)."""
    rows = table_rows(evaluations, mode=mode, label_hours=label_hours, train_images=train_images, order=order)
    first = next(iter(evaluations.values()), None)
    return {
        "rows": rows,
        "mode": mode,
        "iou": first["iou"] if first else None,
        "rho_c": first["rho_c"] if first else None,
        "test_images": first["images"] if first else 0,
        "gt": first["robot"]["gt"] if first else 0,
    }


# ---------------------------------------------------------------------------------------------
# Several environments: the paper's Table I (mean and sigma over environments)


def _spread(values: Sequence[float | None]) -> tuple[float | None, float | None, int]:
    """Mean and population standard deviation of the defined values, and how many there were."""
    defined = np.array([v for v in values if v is not None], dtype=np.float64)
    if defined.size == 0:
        return None, None, 0
    return float(defined.mean()), float(defined.std()), int(defined.size)


def aggregate(documents: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Table I of the paper from one qualify document per environment (leave-building-out).

    Per row and status: the mean AP and its sigma over environments, the mean of the
    per-environment relative increments and its sigma (the paper averages increments, so the
    mean increment is not the increment of the mean AP), and mean TP% / FP% / BFD%.
    Sigma is the population standard deviation; values that are None (no door of a status,
    increment over 0) are left out of that mean, and "n" counts what went in.
    Returns {"rows": [{"name", "environments", "ap", "ap_std", "ap_n", "increment",
    "increment_std", "increment_n", "increment_points" (+ _std, _n), "tp_pct", "fp_pct",
    "bfd_pct", "tp_pct_std", ...}], "mode", "environments"}.
    """
    if not documents:
        raise ModelError("no qualification results to aggregate; qualify at least one environment")
    modes = {document["mode"] for document in documents}
    if len(modes) != 1:
        raise ModelError(f"the results mix evaluation modes {sorted(modes)}; aggregate one mode at a time")
    rows = []
    for name in ROW_ORDER:
        found = [r for document in documents for r in document["rows"] if r["name"] == name]
        if not found:
            continue
        out: dict[str, Any] = {"name": name, "environments": len(found)}
        for key in ("ap", "increment", "increment_points"):
            out[key], out[f"{key}_std"], out[f"{key}_n"] = {}, {}, {}
            for status in metrics.STATUSES:
                mean, std, n = _spread([r[key][status] for r in found])
                out[key][status], out[f"{key}_std"][status], out[f"{key}_n"][status] = mean, std, n
        for key in ("tp_pct", "fp_pct", "bfd_pct"):
            out[key], out[f"{key}_std"], _ = _spread([r[key] for r in found])
        if name == "QD100":
            out["note"] = NOT_TESTED
        rows.append(out)
    return {"rows": rows, "mode": modes.pop(), "environments": len(documents)}


def format_aggregate(document: Mapping[str, Any]) -> str:
    """The paper's Table I: Exp., Label, AP, sigma, Increment, sigma (plus the mean gain in AP
    points and its sigma); then mean TP% / FP% / BFD%."""
    rows = document["rows"]
    w = max([6] + [len(r["name"]) + 1 for r in rows])
    lines = [f"mean over {document['environments']} environments ({document['mode']} mode)",
             f"{'Exp.':<{w}} {'Label':<7} {'AP':>4} {'sigma':>6} {'Increment':>10} {'sigma':>6} "
             f"{'+AP':>5} {'sigma':>6}"]
    for row in rows:
        for k, status in enumerate(metrics.STATUSES):
            lines.append(
                f"{row['name'] if k == 0 else '':<{w}} {status.capitalize():<7} {_pct(row['ap'][status]):>4} "
                f"{_pct(row['ap_std'][status]):>6} {_increment_text(row['increment'][status]):>10} "
                f"{_pct(row['increment_std'][status]):>6} {_points(row['increment_points'][status]):>5} "
                f"{_pct(row['increment_points_std'][status]):>6}")
    lines.append("")
    lines.append(f"{'Exp.':<{w}} {'TP%':>9} {'FP%':>9} {'BFD%':>9}")

    def share(row: Mapping[str, Any], kind: str) -> str:
        mean, std = row[f"{kind}_pct"], row[f"{kind}_pct_std"]
        return "--" if mean is None else f"{mean:.0f}+-{std:.0f}"

    for row in rows:
        lines.append(f"{row['name']:<{w}} {share(row, 'tp'):>9} {share(row, 'fp'):>9} {share(row, 'bfd'):>9}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# The paper's layout, as text


def percent(value: float | None, *, scale: float = 100, digits: int = 0, signed: bool = False,
            missing: str = "--") -> str:
    """An AP (0..1, as percent: scale 100) or a value already in percent (scale 1) as text:
    `digits` decimals, a sign when `signed`, `missing` for None. Every table of AP formats here."""
    if value is None:
        return missing
    return f"{scale * value:{'+' if signed else ''}.{digits}f}"


def _pct(value: float | None) -> str:
    return percent(value)


def _points(value: float | None) -> str:
    return percent(value, signed=True)


def _increment_text(value: float | None) -> str:
    return "--" if value is None else f"{100 * value:+.0f}%"


def format_table(document: Mapping[str, Any], where: str = "the test quarter") -> str:
    """Two blocks in the paper's layout: AP per status with the increment over the row above
    (relative, as the paper, and in AP points), then GT, TP (TP%), FP (FP%), BFD (BFD%)."""
    mode, rows = document["mode"], document["rows"]
    w = max([6] + [len(row_label(r)) + 1 for r in rows])
    lines = [
        f"AP ({mode} mode, IoU {document['iou']}, rho_c {document['rho_c']}) on {where}: "
        f"{document['test_images']} images, {document['gt']} doors",
        f"{'Exp.':<{w}} {'Label':<7} {'AP':>4} {'Increment':>10} {'+AP':>5}",
    ]
    for row in rows:
        for k, status in enumerate(metrics.STATUSES):
            name = row_label(row) if k == 0 else ""
            lines.append(f"{name:<{w}} {status.capitalize():<7} {_pct(row['ap'][status]):>4} "
                         f"{_increment_text(row['increment'][status]):>10} "
                         f"{_points(row['increment_points'][status]):>5}")
    lines.append("")
    lines.append(f"{'Exp.':<{w}} {'GT':>5} {'TP (TP%)':>12} {'FP (FP%)':>12} {'BFD (BFD%)':>12}")

    def count(row: Mapping[str, Any], kind: str) -> str:
        share = row[f"{kind}_pct"]
        return f"{row[kind]} ({'--' if share is None else f'{share:.0f}%'})"

    for row in rows:
        lines.append(f"{row_label(row):<{w}} {row['gt']:>5} {count(row, 'tp'):>12} {count(row, 'fp'):>12} "
                     f"{count(row, 'bfd'):>12}")
    if any(row["name"] == "QD100" for row in rows):
        lines.append(f"note: {NOT_TESTED}")
    return "\n".join(lines)


def format_by_tag(document: Mapping[str, Any], name: str = "tag") -> str:
    """Each row's AP per status and TP / FP / BFD on the test images of each tag, one line per
    row and tag; `name` says what the tags are (e.g. "lighting"). "" when no row is split."""
    rows = [row for row in document["rows"] if row.get("by_tag")]
    if not rows:
        return ""
    w = max([6] + [len(row_label(r)) + 1 for r in rows])
    t = max([len(name)] + [len(tag) for r in rows for tag in r["by_tag"]])
    lines = [f"by {name} ({document['mode']} mode, rho_c {document['rho_c']})",
             f"{'Exp.':<{w}} {name.capitalize():<{t}} {'Images':>6} {'GT':>5} {'AP closed':>9} {'AP open':>7} "
             f"{'TP (TP%)':>12} {'FP (FP%)':>12} {'BFD (BFD%)':>12}"]

    def count(scores: Mapping[str, Any], kind: str) -> str:
        share = scores[f"{kind}_pct"]
        return f"{scores[kind]} ({'--' if share is None else f'{share:.0f}%'})"

    for row in rows:
        for k, (tag, scores) in enumerate(row["by_tag"].items()):
            ap = scores["ap"] or {}
            lines.append(f"{row_label(row) if k == 0 else '':<{w}} {tag:<{t}} {scores['images']:>6} {scores['gt']:>5} "
                         f"{_pct(ap.get('closed')):>9} {_pct(ap.get('open')):>7} "
                         f"{count(scores, 'tp'):>12} {count(scores, 'fp'):>12} {count(scores, 'bfd'):>12}")
    return "\n".join(lines)


def format_row(name: str, evaluation: Mapping[str, Any], *, mode: str = "paper") -> str:
    """One evaluation in the table's layout (what `doorqual evaluate` prints)."""
    return format_table({"rows": [row(name, evaluation, mode=mode)], "mode": mode, "iou": evaluation["iou"],
                         "rho_c": evaluation["rho_c"], "test_images": evaluation["images"],
                         "gt": evaluation["robot"]["gt"]}, where="the given images")
