"""The rule that chooses a candidate general detector and decides whether it ships
(docs/experiments/choose_general.py), on score records of the shape score_general.py writes."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "experiments" / "choose_general.py"
spec = importlib.util.spec_from_file_location("choose_general", SCRIPT)
choose_general = importlib.util.module_from_spec(spec)
spec.loader.exec_module(choose_general)


def record(model, name, closed, opened, paper=None):
    paper = paper or (closed, opened)
    return {"model": model, "set": name, "standard": {"closed": closed, "open": opened},
            "paper": {"closed": paper[0], "open": paper[1]}}


def write(tmp_path, records) -> str:
    path = tmp_path / "scores.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    return str(path)


def selection(model, ahead, renders, paper_open_ahead=None):
    """Records of `model` on the selection sets: on real photos `ahead` over the shipped
    detector's every AP (its paper-mode open doors `paper_open_ahead` over, if given)."""
    real = {mode: {s: ap + ahead for s, ap in aps.items()} for mode, aps in choose_general.SHIPPED_REAL.items()}
    if paper_open_ahead is not None:
        real["paper"]["open"] = choose_general.SHIPPED_REAL["paper"]["open"] + paper_open_ahead
    return [record(model, "real", real["standard"]["closed"], real["standard"]["open"],
                   paper=(real["paper"]["closed"], real["paper"]["open"])),
            record(model, "b08", *renders), record(model, "b09", *renders)]


def test_choose_takes_the_best_mean_among_those_ahead_on_real_photos(tmp_path, capsys):
    records = (selection("A.pt", 0.01, (0.70, 0.50))
               + selection("B.pt", 0.02, (0.75, 0.55))
               # the best mean, but its real open doors in paper mode are not ahead: not a candidate
               + selection("C.pt", 0.10, (0.90, 0.90), paper_open_ahead=0.0))
    assert choose_general.main(["choose", write(tmp_path, records)]) == 0
    assert capsys.readouterr().out.strip() == "B.pt"
    assert choose_general.main(["choose", write(tmp_path, records), "--exclude", "B.pt"]) == 0
    assert capsys.readouterr().out.strip() == "A.pt"


def test_choose_fails_when_no_candidate_beats_the_shipped_detector(tmp_path, capsys):
    records = selection("A.pt", -0.01, (0.9, 0.9))
    assert choose_general.main(["choose", write(tmp_path, records)]) == 1
    assert capsys.readouterr().out == ""


def test_ship_needs_the_floor_or_the_shipped_detector_where_it_is_under_it(tmp_path, capsys):
    shipped = choose_general.SHIPPED
    fresh = [record(shipped, "fresh-x00", 0.72, 0.60), record(shipped, "fresh-x01", 0.70, 0.62),
             record("A.pt", "fresh-x00", 0.70, 0.62), record("A.pt", "fresh-x01", 0.71, 0.61),
             record("B.pt", "fresh-x00", 0.75, 0.55), record("B.pt", "fresh-x01", 0.75, 0.60)]
    path = write(tmp_path, fresh)
    # A: closed over the floor, open under it but level with the shipped detector, itself under it
    assert choose_general.main(["ship", path, "--model", "A.pt"]) == 0
    assert capsys.readouterr().out.startswith("ships: A.pt 0.705 / 0.615")
    # B: open doors under the floor and under the shipped detector
    assert choose_general.main(["ship", path, "--model", "B.pt", "--fresh", "fresh-x"]) == 1
    assert "does not ship" in capsys.readouterr().out
