"""Sweeps on hand-made experts with a small DDPG budget: grid files, points that start from the
run's stages, one table and one figure per axis, resuming, and the run's report section."""

import csv
import json
import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from handmade import with_handmade_experts  # noqa: E402
from test_stages import OVERRIDES  # noqa: E402

from comfort_irl.config import ConfigError
from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
from comfort_irl.jobs.manifest import Manifest, run_stages
from comfort_irl.pipeline.stages import pipeline_stages
from comfort_irl.experiments.sweep import grid_points, load_grid, point_config, run_sweep

GRID = """
name = "noise"
seeds = [5]
[axes]
"generate.baseline_noise" = [0.2, 0.4]
[set]
"controls.rewards" = ["learned", "permuted"]
"controls.trainers" = ["plain"]
"""


def _grid(tmp_path, text=GRID):
    p = tmp_path / "grid.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, says", [
    ('seeds = [1]\n[axes]\n', "[axes] is empty"),
    ('seeds = [1, 1]\n[axes]\n"generate.baseline_noise" = [0.1]\n', "distinct integers"),
    ('seeds = [1]\nsweep = 2\n[axes]\n"generate.baseline_noise" = [0.1]\n', "unknown key(s) ['sweep']"),
    ('seeds = [1]\n[axes]\n"generate.baseline_noise" = []\n', "non-empty list"),
    ('seeds = [1]\n[axes]\nbaseline_noise = [0.1]\n', "expected SECTION.KEY"),
    ('seeds = [1]\n[axes]\n"generate.baseline_noise" = [0.1]\n[set]\n"generate.baseline_noise" = 0.2\n', "both swept"),
])
def test_bad_grid_files_say_what_is_wrong(tmp_path, text, says):
    with pytest.raises(ConfigError) as info:
        load_grid(_grid(tmp_path, text))
    assert says in str(info.value) and "grid.toml" in str(info.value)


def test_points_are_every_combination_and_carry_the_seeds(tmp_path):
    g = load_grid(Path(__file__).parents[2] / "benchmarks" / "grids" / "baseline_noise.toml")
    pts = grid_points(g)
    assert len(pts) == 8 and pts[0]["id"] == "00_baseline_noise-0.05_noise_distribution-uniform"
    assert pts[-1]["values"] == {"generate.baseline_noise": 0.4, "generate.noise_distribution": "gaussian"}
    cfg = point_config(load_pipeline_config("quick"), g, pts[3]["values"])
    assert (cfg.generate.baseline_noise, cfg.generate.noise_distribution) == (0.1, "gaussian")
    assert cfg.shaped.seeds == cfg.controls.seeds == (100, 101, 102, 103, 104) and len(g.seeds) >= 5
    assert cfg.controls.rewards == ("learned", "permuted") and cfg.controls.trainers == ("plain",)
    bad = load_grid(_grid(tmp_path, 'seeds = [1]\n[axes]\n"generate.no_such_key" = [1]\n'))
    with pytest.raises(ConfigError, match="no_such_key"):
        point_config(load_pipeline_config("quick"), bad, grid_points(bad)[0]["values"])


def test_the_noise_time_grid_holds_each_baseline_draw_for_T_at_two_widths():
    """benchmarks/grids/baseline_noise_time.toml: w in {0.05, 0.2} x hold T in {0.02 (one control
    step: the white noise), 0.25, 0.5, 1.0} s, the expert noise white; T = 0.02 holds each draw 1 step."""
    from comfort_irl.rollout.noise import hold_steps

    g = load_grid(Path(__file__).parents[2] / "benchmarks" / "grids" / "baseline_noise_time.toml")
    pts = grid_points(g)
    assert [tuple(p["values"].values()) for p in pts] == [(w, t) for w in (0.05, 0.2) for t in (0.02, 0.25, 0.5, 1.0)]
    assert pts[4]["id"] == "04_baseline_noise-0.2_baseline_noise_time_s-0.02"
    base = load_pipeline_config("quick")
    for p in pts:
        cfg = point_config(base, g, p["values"])
        gen = cfg.generate
        assert (gen.baseline_noise, gen.baseline_noise_time_s) == tuple(p["values"].values())
        assert gen.process_for("baseline") == ("hold", gen.baseline_noise_time_s)
        assert gen.process_for("expert") == ("white", None) and gen.noise_distribution == "uniform"
        assert cfg.shaped.seeds == (100, 101, 102, 103, 104) and cfg.controls.trainers == ("plain",)
    steps = [hold_steps(t, base.env.control_dt) for t in g.axes["generate.baseline_noise_time_s"]]
    assert base.env.control_dt == 0.02 and steps == [1, 12, 25, 50]


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    run = tmp_path_factory.mktemp("sweep") / "run"
    cfg = load_pipeline_config("quick", overrides=OVERRIDES)
    save_run_config(run, cfg)
    # the hand-made expert stage lists the weights only, as older manifests do: a point copies the sidecars too
    stages = with_handmade_experts(pipeline_stages(cfg, progress=False))
    run_stages(run, stages, log=lambda s: None)
    lines = []
    res = run_sweep(run, load_grid(_grid(run.parent)), progress=False, log=lines.append)
    return run, res, lines


def test_sweep_writes_one_table_a_summary_and_a_figure_per_axis(swept):
    run, res, lines = swept
    rows = list(csv.DictReader((run / "sweep" / "results.csv").open()))
    # 2 points x (the shaped cell + the two plain-trainer controls cells), seed 5
    assert [(r["generate.baseline_noise"], r["reward"], r["trainer"], r["seed"]) for r in rows] == [
        (w, rw, tr, "5") for w in ("0.2", "0.4") for rw, tr in (("learned", "constrained"), ("learned", "plain"),
                                                                ("permuted", "plain"))]
    summary = json.loads((run / "sweep" / "summary.json").read_text())
    assert [p["values"]["generate.baseline_noise"] for p in summary["points"]] == [0.2, 0.4]
    for p in summary["points"]:
        assert 0.0 <= p["table_iii"]["train"]["accuracy"] <= 1.0
        assert p["shaped"]["n"] == 1
        assert [(m["reward"], m["trainer"]) for m in p["controls_margin"]] == [("permuted", "plain")]
    assert (run / summary["figures"]["generate.baseline_noise"]).stat().st_size > 10_000
    report = (run / "report.md").read_text()
    assert "## Sweep `noise`" in report and "sweep/fig_generate_baseline_noise.png" in report


def test_a_point_at_the_runs_own_setting_reuses_its_stages_and_equals_its_cells(swept):
    """baseline_noise 0.2 is the run's own: its datasets and reward model are the run's (not
    regenerated), so its shaped cell has the run's key and the run's result."""
    run, res, lines = swept
    same, other = (run / "sweep" / "points" / p for p in res["points"])
    assert not any(f"[sweep {same.name}] [generate] running" in line for line in lines)
    assert not any(line.startswith(f"[sweep {same.name}] seed005: finished") for line in lines)  # copied from RUN
    assert any(line.startswith(f"[sweep {other.name}] seed005: finished") for line in lines)
    assert any(f"[sweep {other.name}] [generate] running" in line for line in lines)
    mine, theirs = (json.loads((d / "shaped" / "seed005.json").read_text()) for d in (same, run))
    assert mine["cell_key"] == theirs["cell_key"] and mine["metrics"]["max_lat_acc_g"] == theirs["metrics"]["max_lat_acc_g"]
    assert Manifest.open(other).entry("generate")["key"] != Manifest.open(run).entry("generate")["key"]


def test_a_second_sweep_trains_nothing(swept, tmp_path):
    run, _, _ = swept
    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    lines = []
    run_sweep(copy, load_grid(_grid(tmp_path)), progress=False, log=lines.append)
    assert not [line for line in lines if "finished=" in line or "running" in line and "RUN" not in line], lines


def test_part_of_a_grid_is_checked(swept, tmp_path):
    run, _, _ = swept
    with pytest.raises(ConfigError, match=r"--points \[2\]: expected numbers of points 0..1"):
        run_sweep(run, load_grid(_grid(tmp_path)), progress=False, log=lambda s: None, only=[2])
