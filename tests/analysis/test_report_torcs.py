"""The report's "Built-in vs TORCS" section, from a hand-written RUN/torcs/compare.json
(comfort-irl torcs compare) beside the run's own results: the cells show the numbers put in."""

from __future__ import annotations

import json

from comfort_irl.analysis.render import render_html, render_md
from comfort_irl.analysis.sections import torcs_blocks


def _s(median, lo, hi, n=5):
    return {"n": n, "median": median, "min": lo, "max": hi, "mean": median, "ci95": [lo, hi]}


def _idx(acc, rec, prec, spec, f):
    return {"accuracy": acc, "recall": rec, "precision": prec, "specificity": spec, "f_score": f}


DRIVE = {
    "experts": 10, "seed": 0, "noise": {"expert": 0.01, "baseline": 0.2}, "reply_timeout_ms": 1000.0,
    "overlay_expert": "expert_00", "figure": "figures/torcs_vs_builtin.png",
    "summary": {
        "expert": {"n": 10, "finished": {"builtin": 10, "torcs": 5},
                   "median_distance_m": {"builtin": 600.265, "torcs": 552.07},
                   "median_max_abs_ay_proxy_g": {"builtin": 0.1612, "torcs": 0.0718},
                   "median_max_abs_ay_physical_g": {"builtin": 0.1767, "torcs": 0.1731},
                   "median_rms_lateral_diff_m": 1.3512},
        "baseline": {"n": 10, "finished": {"builtin": 2, "torcs": 0},
                     "median_distance_m": {"builtin": 219.75, "torcs": 216.92},
                     "median_max_abs_ay_proxy_g": {"builtin": 0.8876, "torcs": 0.7457},
                     "median_max_abs_ay_physical_g": {"builtin": 0.9582, "torcs": 0.8191},
                     "median_rms_lateral_diff_m": 0.822}},
    "trajectories": [],
}

TORCS_RUN = {
    "path": "/runs/torcs-quick", "config_hash": "0317a7edf48ab455", "profile": "quick", "simulator": "scr://127.0.0.1:3901",
    "course": {"track": "zcourse", "length_m": 600.0, "target_speed_kmh": 80.0},
    "table3": {"train": {"matrix": [[3872, 48], [3, 3525]], "n": 7448,
                         "indices_paper_convention": _idx(0.9932, 0.9992, 0.9878, 0.9991, 0.9935),
                         "indices_textbook": _idx(0.9932, 0.9992, 0.9878, 0.9866, 0.9935)}},
    "datasets": {"expert": {"episodes": 4, "transitions": 5166}, "baseline": {"episodes": 4, "transitions": 4265}},
    "shaped": {"summary": {"success_rate": 1.0, "comfort_rate": 0.5, "max_lat_acc_g": _s(0.1288, 0.1281, 0.1294, 2),
                           "max_lat_acc_proxy_g": _s(0.0007, 0.0006, 0.0008, 2)},
               "seeds": [{"seed": 100}, {"seed": 101}]},
    "controls": [{"trainer": "constrained", "reward": "kai", "n": 1,
                  "summary": {"success_rate": 1.0, "comfort_rate": 1.0, "max_lat_acc_g": _s(0.144, 0.144, 0.144, 1)}},
                 {"trainer": "plain", "reward": "permuted", "n": 1,
                  "summary": {"success_rate": 1.0, "comfort_rate": 0.0, "max_lat_acc_g": _s(0.628, 0.628, 0.628, 1)}}],
}


def _results():
    conf = {"indices_paper_convention": _idx(0.9926, 1.0, 0.9884, 1.0, 0.9942),
            "indices_textbook": _idx(0.9926, 1.0, 0.9884, 0.9803, 0.9942)}
    return {
        "profile": "paper", "config_hash": "f7f74c02259a2887",
        "classifier": {"train": conf},
        "datasets": {"expert": {"episodes": 10, "transitions": 13615}, "baseline": {"episodes": 10, "transitions": 7615}},
        "shaped": {"seeds": [{"seed": s} for s in range(5)],
                   "summary": {"success_rate": 1.0, "comfort_rate": 1.0, "max_lat_acc_g": _s(0.129, 0.127, 0.135),
                               "max_lat_acc_proxy_g": _s(0.0007, 0.0006, 0.0007)}},
        "controls": {"conditions": [
            {"trainer": "constrained", "reward": "kai", "n": 5,
             "summary": {"success_rate": 0.8, "comfort_rate": 0.8, "max_lat_acc_g": _s(0.125, 0.060, 0.166)}},
            {"trainer": "plain", "reward": "permuted", "n": 5,
             "summary": {"success_rate": 0.6, "comfort_rate": 0.0, "max_lat_acc_g": _s(0.575, 0.493, 0.685)}}]},
    }


def _write(tmp_path, drive=DRIVE, torcs_run=TORCS_RUN):
    (tmp_path / "torcs").mkdir(exist_ok=True)
    (tmp_path / "torcs" / "compare.json").write_text(json.dumps({
        "course": {"track": "zcourse", "length_m": 600.0, "target_speed_kmh": 80.0}, "drive": drive, "torcs_run": torcs_run}))


def _tables(blocks):
    return [b for b in blocks if b[0] == "table"]


def test_no_section_without_compare_json(tmp_path):
    assert torcs_blocks(tmp_path, _results()) == []


def test_drive_table_and_figure(tmp_path):
    _write(tmp_path, torcs_run=None)
    blocks = torcs_blocks(tmp_path, _results())
    assert blocks[0] == ("h2", "Built-in vs TORCS")
    drive = _tables(blocks)[0]
    assert drive[1] == ["", "built-in", "TORCS 1.3.7"]
    assert drive[2][0] == ["expert noise ±0.01: finished", "10/10", "5/10"]
    assert drive[2][1] == ["expert noise: median distance [m]", "600.3", "552.1"]
    assert drive[2][2] == ["expert noise: median max |a_y| physical / proxy [g]", "0.177 / 0.161", "0.173 / 0.072"]
    assert drive[2][3] == ["baseline noise ±0.2: finished", "2/10", "0/10"]
    assert drive[2][5][1:] == ["0.958 / 0.888", "0.819 / 0.746"]
    assert ("img", "figures/torcs_vs_builtin.png",
            "Lateral position along distRaced of expert_00, built-in and TORCS, same noise seed") in blocks
    md = render_md(blocks)
    assert "1.35 m (expert noise), 0.82 m (baseline noise)" in md
    assert "with the expert noise 5/10 runs finish in TORCS, fewer than built-in (10/10)" in md
    assert "with the baseline noise 0/10 runs finish in TORCS, fewer than built-in (2/10)" in md
    assert len(_tables(blocks)) == 1  # no TORCS run: no Table III beside


def test_torcs_run_tables_and_sentences(tmp_path):
    _write(tmp_path)
    blocks = torcs_blocks(tmp_path, _results())
    t3, ds, sh, ctl = _tables(blocks)[1:]
    assert t3[1] == ["data, convention", "accuracy", "recall", "precision", "specificity", "F-measure"]
    rows = {r[0]: r[1:] for r in t3[2]}
    assert rows["paper (Table III)"] == ["80.76 %", "60.43 %", "99.45 %", "73.01 %", "75.18 %"]
    assert rows["built-in, training data, paper's convention"] == ["99.26 %", "100.00 %", "98.84 %", "100.00 %", "99.42 %"]
    assert rows["TORCS, training data, paper's convention"] == ["99.32 %", "99.92 %", "98.78 %", "99.91 %", "99.35 %"]
    assert rows["TORCS, training data, textbook"][3] == "98.66 %"
    assert not any("held-out" in k for k in rows)  # neither run's fixture has a held-out split
    assert ds[2] == [["expert", "132,605", "10", "13,615", "4", "5,166"], ["baseline", "142,407", "10", "7,615", "4", "4,265"]]
    shaped = {r[0]: r[1:] for r in sh[2]}
    assert shaped["seeds"] == ["–", "5", "2"]
    assert shaped["comfortable"] == ["–", "5/5", "1/2"]
    assert shaped["max |a_y| physical [g]"] == ["–", "0.129 (0.127–0.135)", "0.129 (0.128–0.129)"]
    assert ctl[2] == [["constrained", "kai", "4/5", "1/1", "4/5", "1/1", "0.125 (0.060–0.166)", "0.144 (0.144–0.144)"],
                      ["plain", "permuted", "3/5", "1/1", "0/5", "0/1", "0.575 (0.493–0.685)", "0.628 (0.628–0.628)"]]
    md = render_md(blocks)
    # accuracy: |99.32 - 99.26| = 0.06 points, against 18.50 and 18.56 from the paper
    assert ("Table III accuracy (paper's convention, training data): 99.26 % built-in, 99.32 % on TORCS, 80.76 % in the "
            "paper; the simulators differ by 0.06 points, less than either differs from the paper") in md
    assert "the simulators differ by 0.07 points" in md  # F-measure 99.42 against 99.35
    assert ("Baseline trajectories hold more transitions than expert ones in the paper (142,407 against 132,605); as many "
            "or fewer in the built-in run (7,615 against 13,615) and the TORCS run (4,265 against 5,166)") in md
    assert "comfortable 5/5 built-in and 1/2 on TORCS (the comfortable share differs)" in md
    assert "the same for plain/permuted; higher on TORCS for constrained/kai" in md
    assert "different profiles (`paper` built-in, `quick` on TORCS)" in md
    assert "`/runs/torcs-quick` (profile `quick`, config digest 0317a7edf48ab455" in md
    html = render_html(blocks, tmp_path)
    assert "<h2>Built-in vs TORCS</h2>" in html and "<td>99.32 %</td>" in html and "<td>5/10</td>" in html


def test_table3_only_compare_json(tmp_path):
    """compare.json from `--no-drive --torcs-run`: the TORCS run's tables without the drive."""
    _write(tmp_path, drive=None)
    blocks = torcs_blocks(tmp_path, _results())
    assert len(_tables(blocks)) == 4 and not any(b[0] == "img" for b in blocks)
    assert "The drive:" not in render_md(blocks)


def test_the_section_is_in_the_written_report(tmp_path):
    """write_report appends it (report.md and report.html) when compare.json exists."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_report import _results as full_results  # noqa: E402

    from comfort_irl.analysis.report import write_report

    _write(tmp_path)
    paths = write_report(tmp_path, full_results(), {})
    md, html = paths["report_md"].read_text(), paths["report_html"].read_text()
    assert "## Built-in vs TORCS" in md and "| expert noise ±0.01: finished | 10/10 | 5/10 |" in md
    assert "<h2>Built-in vs TORCS</h2>" in html
    assert "figure missing: figures/torcs_vs_builtin.png" in html  # named, not silently dropped
