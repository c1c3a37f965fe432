"""The report from stored rows: which evaluation fills each row, the paper's layout, increments,
staleness, QD100's note, the plots as real PNGs, and the command's bad input."""
from __future__ import annotations

import json
import re

import pytest
from PIL import Image

from app.cli import main
from app.report import build_report, format_report, report_dir, write_report
from models import Detector
from models.config import get_config
from storage.results import Results
from vocabulary import TEST_SPLIT

SWEEP = [{"rho_c": r, "tp_pct": 80 - 50 * r, "fp_pct": 10 * (1 - r), "bfd_pct": 30 * (1 - r),
          "tp": 0, "fp": 0, "bfd": 0, "gt": 20, "ap": {"closed": 0.5, "open": 0.5}} for r in (0.05, 0.5, 0.95)]


def scores(mode, closed, opened, tp=10, fp=2, bfd=3, gt=20):
    return {"mode": mode, "ap": {"closed": closed, "open": opened}, "tp": tp, "fp": fp, "bfd": bfd,
            "gt": gt, "tp_pct": 100 * tp / gt, "fp_pct": 100 * fp / gt, "bfd_pct": 100 * bfd / gt,
            "duplicates": 0, "detections": tp + fp + bfd, "iou": 0.5, "rho_c": 0.75, "images": 12,
            "negative_images": 0}


@pytest.fixture
def rows(store, env):
    """GD and three QDs with known APs, each evaluated in both modes on the test quarter."""
    results = Results(store)
    path = store.data_dir / "models" / "any.pt"
    Detector.build(get_config("small").with_(input_short=64, input_max=96)).save(path)
    gd = results.general_model(path)
    made = {"GD": gd}
    for fraction in (25, 50, 75):
        made[f"QD{fraction}"] = results.add_model("qualified", path, environment_id=env.id, fraction=fraction,
                                                 parent_id=gd.id, name=f"QD{fraction}", label_hours=fraction / 100)
    aps = {"GD": (0.20, 0.40), "QD25": (0.40, 0.50), "QD50": (0.50, 0.60), "QD75": (0.60, 0.54)}
    for name, (closed, opened) in aps.items():
        for mode in ("paper", "standard"):
            results.add_evaluation(made[name].id, env.id, TEST_SPLIT, scores(mode, closed, opened),
                                   sweep=SWEEP if mode == "paper" else None, fingerprint="f")
    return made


def test_the_table_has_the_paper_rows_increments_and_costs(store, env, rows):
    report = build_report(store, env)
    assert [r["name"] for r in report["rows"]] == ["GD", "QD25", "QD50", "QD75"]
    gd, qd25, qd50, qd75 = report["rows"]
    assert qd25["increment"]["closed"] == pytest.approx(1.0)  # 20 -> 40: +100 %, the paper's way
    assert qd75["increment"]["open"] == pytest.approx(-0.1)
    assert qd50["increment_points"]["open"] == pytest.approx(0.1)
    assert (qd25["tp_pct"], qd25["fp_pct"], qd25["bfd_pct"]) == (50.0, 10.0, 15.0)
    assert [r["label_hours"] for r in report["rows"]] == [0.0, 0.25, 0.5, 0.75]
    assert report["sweep"]["name"] == "QD75"
    text = format_report(report)
    assert re.search(r"QD25 +Closed +40 +\+100%", text) and re.search(r"Open +54 +-10%", text)
    assert re.search(r"GD +20 +10 \(50%\) +2 \(10%\) +3 \(15%\)", text)


def test_standard_mode_and_a_fresh_row_beats_a_stale_one(store, env, rows):
    results = Results(store)
    results.add_evaluation(rows["QD25"].id, env.id, TEST_SPLIT, scores("paper", 0.9, 0.9), fingerprint="g")
    results.add_evaluation(rows["QD25"].id, env.id, TEST_SPLIT, scores("standard", 0.8, 0.8), fingerprint="g")
    assert build_report(store, env)["rows"][1]["ap"]["closed"] == 0.9  # the newest
    assert build_report(store, env, mode="standard")["rows"][1]["ap"]["closed"] == 0.8
    for evaluation in results.evaluations(model_id=rows["QD25"].id)[-2:]:
        results.mark_evaluation_stale(evaluation.id)
    row = build_report(store, env)["rows"][1]
    assert (row["ap"]["closed"], row["stale"]) == (0.4, False)  # back to the fresh one
    results.mark_model_stale(rows["QD25"].id)
    report = build_report(store, env)
    assert report["rows"][1]["stale"]
    assert "stale (labels changed since; a re-run is queued): QD25" in format_report(report)


def test_qd100_is_shown_with_its_caveat(store, env, rows):
    results = Results(store)
    path = results.resolve(rows["GD"].path)
    qd100 = results.add_model("qualified", path, environment_id=env.id, fraction=100, parent_id=rows["GD"].id)
    for mode in ("paper", "standard"):
        results.add_evaluation(qd100.id, env.id, TEST_SPLIT, scores(mode, 0.9, 0.9), fingerprint="f")
    report = build_report(store, env)
    assert report["rows"][-1]["name"] == "QD100"
    assert "not an honest test" in report["rows"][-1]["note"]
    assert "not an honest test" in format_report(report)


def test_plots_are_pngs_in_reports(store, env, rows):
    paths = write_report(store, env, build_report(store, env))
    assert [p.name for p in paths] == ["report.json", "ap_vs_data.png", "tp_fp_bfd_vs_rho_c.png"]
    assert all(p.parent == report_dir(store, env) for p in paths)
    assert report_dir(store, env).parent == store.data_dir / "reports"
    for path in paths[1:]:
        with Image.open(path) as image:
            assert image.format == "PNG" and image.size[0] > 300
    assert json.loads(paths[0].read_text())["rows"][0]["name"] == "GD"


def test_report_command_bad_input(store, env, rows, capsys, tmp_path):
    data = str(store.data_dir)
    assert main(["report", "--env", "nowhere", "--data", data]) == 2
    assert "no environment 'nowhere'" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["report", "--env", env.name, "--data", data, "--out", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write the report" in err
    with pytest.raises(SystemExit) as exit_:
        main(["report", "--env", env.name, "--data", data, "--mode", "coco"])
    assert exit_.value.code == 2
    assert main(["report", "--env", env.name, "--data", data]) == 0
    assert "QD75" in capsys.readouterr().out
