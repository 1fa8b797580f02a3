"""``comfort-irl torcs compare`` without TORCS: ``--no-drive --torcs-run`` copies a TORCS run's
numbers into RUN/torcs/compare.json (keeping the drive rows already there), bad input ends in one
error line naming the path or field, and compare.json is an input of the analyse stage's key."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from handmade import write_handmade_experts  # noqa: E402

from comfort_irl.io import write_json
from comfort_irl.cli import main
from comfort_irl.pipeline.config import load_pipeline_config, save_run_config


def _s(median, lo, hi, n):
    return {"n": n, "median": median, "min": lo, "max": hi, "mean": median, "ci95": [lo, hi]}


def _idx(acc, f, spec):
    return {"accuracy": acc, "recall": 0.75, "precision": 0.5, "specificity": spec, "f_score": f,
            "false_baseline_rate": 0.1, "false_expert_rate": 0.2}


def _run(tmp_path) -> Path:
    run = tmp_path / "run"
    save_run_config(run, load_pipeline_config("quick"))
    write_handmade_experts(run, 1)
    return run


def _trun(tmp_path, track="zcourse", **extra) -> Path:
    trun = tmp_path / "trun"
    save_run_config(trun, load_pipeline_config("quick", simulator="scr://127.0.0.1:3901"))
    write_json(trun / "results.json", {
        "profile": "quick", "config_hash": "abcdef0123456789", "created": "2026-12-15T00:00:00+00:00",
        "course": {"track": track, "length_m": 600.0, "target_speed_kmh": 80.0},
        "classifier": {"train": {"matrix": [[3, 1], [1, 3]], "n": 8, "indices_textbook": _idx(0.625, 0.6, 0.7),
                                 "indices_paper_convention": _idx(0.875, 0.8, 0.9)},
                       "heldout": {"matrix": [[1, 0], [0, 1]], "n": 2, "indices_textbook": _idx(1.0, 1.0, 1.0),
                                   "indices_paper_convention": _idx(1.0, 1.0, 1.0)},
                       "paper": {"matrix": [[1, 1], [1, 1]]}},
        "datasets": {"expert": {"episodes": 4, "transitions": 5166, "comfort_rate": 1.0},
                     "baseline": {"episodes": 4, "transitions": 4265, "comfort_rate": 0.0}},
        "shaped": {"seeds": [{"seed": 100, "success": True, "comfortable": True, "max_lat_acc_g": 0.128,
                              "max_lat_acc_proxy_g": 0.0007, "distance_m": 600.1}],
                   "summary": {"success_rate": 1.0, "comfort_rate": 1.0, "max_lat_acc_g": _s(0.128, 0.128, 0.128, 1),
                               "max_lat_acc_proxy_g": _s(0.0007, 0.0007, 0.0007, 1), "train_wall_s": _s(60, 60, 60, 1)}},
        "controls": {"conditions": [{"trainer": "plain", "reward": "kai", "n": 1, "seeds": [],
                                     "summary": {"success_rate": 1.0, "comfort_rate": 0.0,
                                                 "max_lat_acc_g": _s(0.275, 0.275, 0.275, 1)}}]},
        **extra})
    return trun


def test_no_drive_copies_the_torcs_runs_numbers_and_keeps_the_drive(tmp_path, capsys):
    run, trun = _run(tmp_path), _trun(tmp_path)
    (run / "torcs").mkdir()
    drive = {"experts": 1, "summary": {"expert": {"n": 1}}, "trajectories": [{"expert": "expert_00", "class": "expert"}]}
    (run / "torcs" / "compare.json").write_text(json.dumps({"drive": drive, "torcs_run": None}))
    assert main(["torcs", "compare", "--run", str(run), "--torcs-run", str(trun), "--no-drive"]) == 0
    c = json.loads((run / "torcs" / "compare.json").read_text())
    assert c["drive"] == drive  # kept as it was
    t = c["torcs_run"]
    assert t["path"] == str(trun) and t["config_hash"] == "abcdef0123456789" and t["profile"] == "quick"
    assert t["simulator"] == "scr://127.0.0.1:3901"
    assert t["table3"]["train"]["indices_paper_convention"] == {"accuracy": 0.875, "recall": 0.75, "precision": 0.5,
                                                                "specificity": 0.9, "f_score": 0.8}
    assert t["table3"]["train"]["indices_textbook"]["accuracy"] == 0.625
    assert t["table3"]["train"]["matrix"] == [[3, 1], [1, 3]] and t["table3"]["train"]["n"] == 8
    assert t["table3"]["heldout"]["indices_paper_convention"]["f_score"] == 1.0 and "paper" not in t["table3"]
    assert t["datasets"] == {"expert": {"episodes": 4, "transitions": 5166, "comfort_rate": 1.0},
                             "baseline": {"episodes": 4, "transitions": 4265, "comfort_rate": 0.0}}
    assert t["shaped"]["summary"]["max_lat_acc_g"]["median"] == 0.128 and "train_wall_s" not in t["shaped"]["summary"]
    assert t["shaped"]["seeds"] == [{"seed": 100, "success": True, "comfortable": True, "max_lat_acc_g": 0.128,
                                     "max_lat_acc_proxy_g": 0.0007}]
    assert t["controls"] == [{"trainer": "plain", "reward": "kai", "n": 1,
                              "summary": {"success_rate": 1.0, "comfort_rate": 0.0, "max_lat_acc_g": _s(0.275, 0.275, 0.275, 1)}}]
    assert c["course"] == {"track": "zcourse", "length_m": 600.0, "target_speed_kmh": 80.0}
    out = json.loads(capsys.readouterr().out)
    assert out["report_refreshed"] is False and out["torcs_run"]["table3_train"]["accuracy"] == 0.875


def test_no_drive_without_compare_json_writes_the_table3_part_only(tmp_path):
    run, trun = _run(tmp_path), _trun(tmp_path)
    assert main(["torcs", "compare", "--run", str(run), "--torcs-run", str(trun), "--no-drive"]) == 0
    c = json.loads((run / "torcs" / "compare.json").read_text())
    assert c["drive"] is None and c["torcs_run"]["datasets"]["baseline"]["transitions"] == 4265
    assert not (run / "figures" / "torcs_vs_builtin.png").exists()


def _error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("comfort-irl: error: ")
    return err[0]


def test_bad_input_is_one_error_line(tmp_path, capsys):
    run = tmp_path / "run"
    save_run_config(run, load_pipeline_config("quick"))
    err = _error(capsys, ["torcs", "compare", "--run", str(run), "--dir", str(tmp_path / "no-torcs")])
    assert f"{run / 'experts'}: no expert_*.safetensors" in err  # before any TORCS is looked for
    write_handmade_experts(run, 1)
    err = _error(capsys, ["torcs", "compare", "--run", str(run), "--torcs-run", str(tmp_path / "empty"), "--no-drive"])
    assert f"{tmp_path / 'empty' / 'results.json'}: no results.json" in err
    trun = _trun(tmp_path, track="arc")
    err = _error(capsys, ["torcs", "compare", "--run", str(run), "--torcs-run", str(trun), "--no-drive"])
    assert f"{trun / 'results.json'}: course.track is 'arc', the built-in run's is 'zcourse'" in err
    err = _error(capsys, ["torcs", "compare", "--run", str(run), "--no-drive"])
    assert "--no-drive: nothing to do without --torcs-run" in err
    err = _error(capsys, ["torcs", "compare", "--run", str(run), "--no-drive", "--shaped", "--dir", str(tmp_path / "no-torcs")])
    assert f"{run / 'shaped'}: no policy_*.safetensors" in err  # before any TORCS is looked for
    err = _error(capsys, ["torcs", "compare", "--run", str(tmp_path / "nowhere"), "--no-drive", "--torcs-run", str(trun)])
    assert f"{tmp_path / 'nowhere' / 'config.json'}: file not found" in err
    broken = _trun(tmp_path)
    r = json.loads((broken / "results.json").read_text())
    del r["datasets"]
    write_json(broken / "results.json", r)
    err = _error(capsys, ["torcs", "compare", "--run", str(run), "--torcs-run", str(broken), "--no-drive"])
    assert f"{broken / 'results.json'}: field 'datasets' missing" in err
    builtin = _trun(tmp_path)
    save_run_config(builtin, load_pipeline_config("quick"))  # a built-in run passed as the TORCS run
    err = _error(capsys, ["torcs", "compare", "--run", str(run), "--torcs-run", str(builtin), "--no-drive"])
    assert f"{builtin / 'config.json'}: env.simulator is 'builtin': --torcs-run expects a run reproduced on TORCS" in err
    assert not (run / "torcs" / "compare.json").exists()  # nothing written on a refusal


@pytest.mark.parametrize("argv, message", [
    (["--experts", "0"], "argument --experts: expected a positive number, got 0"),
    (["--seed", "-1"], "argument --seed: expected a number >= 0, got -1"),
])
def test_bad_arguments(tmp_path, capsys, argv, message):
    run = _run(tmp_path)
    assert message in _error(capsys, ["torcs", "compare", "--run", str(run), *argv])
