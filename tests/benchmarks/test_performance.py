"""benchmarks/performance.py and docs/performance.md: the FLOP count by hand, the committed
summary's schema and its ratios recomputed from its own figures, the guard's rule, ``comfort-irl
docs --check`` against a planted change in a performance table, and the guard against a planted
slowdown of the simulator (slow: it reruns the short measurement)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from comfort_irl.agents.ddpg import DDPGConfig
from comfort_irl.analysis.performance_page import PERF_BLOCKS, load_performance, render_performance
from comfort_irl.io import ArtifactError

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def perf(load_benchmark):
    return load_benchmark("performance")


def test_update_flops_by_hand(perf):
    cfg = DDPGConfig(hidden_sizes=(64, 64), batch_size=256)
    # actor 31-64-64-1: 2(31*64 + 64*64 + 64) = 12288; critic 32-64-64-1: 2(32*64 + 64*64 + 64) = 12416;
    # plain: 4 actor passes (target, forward, backward x2) and 6 critic ones, per sample, x 256
    assert perf.mlp_flops([31, 64, 64, 1]) == 12288 and perf.mlp_flops([32, 64, 64, 1]) == 12416
    assert perf.ddpg_update_flops(cfg, 31) == (4 * 12288 + 6 * 12416) * 256
    caps = DDPGConfig(hidden_sizes=(64, 64), batch_size=256, smooth_temporal=1.0, smooth_spatial=1.0, mirror_actor=True)
    assert perf.ddpg_update_flops(caps, 31) == (2 * 10 * 12288 + 6 * 12416) * 256  # mirrored, +2 x 3 actor passes


def test_the_committed_summary_has_its_schema_and_its_own_ratios(perf):
    s = load_performance(ROOT / "docs" / "results" / "performance.json")
    assert s is not None and s["schema"] == perf.SCHEMA
    for mode in ("native", "portable"):
        rec = s["kernels"]["by_mode"][mode]
        assert set(rec["vector_env"]) == {"1", "64", "1024", "4096"} and rec["mode"] == mode
    # the page's ratios are the guard's own on the host's code path, and every code path has all four
    host = s["kernels"]["by_mode"]["portable"]["numba_cpu"]
    assert s["ratios"] == s["guard"][host]["ratios"] and set(s["guard"]) >= {"x86-64-v3", host}
    for g in s["guard"].values():
        assert set(g["ratios"]) == set(perf.GUARD_RATIOS) == set(perf.GUARD_PAIRS)
        assert all(lo <= g["ratios"][k] <= hi for k, (lo, hi) in g["spread"].items())  # a median inside its range
    blocks = render_performance(s)
    assert set(blocks) == set(PERF_BLOCKS) and all(blocks.values())


def test_a_summary_without_its_fields_is_refused(tmp_path):
    p = tmp_path / "performance.json"
    p.write_text(json.dumps({"schema": "comfort-irl/performance/1", "commit": "abc"}))
    with pytest.raises(ArtifactError, match="performance.json: field 'cpu' missing"):
        load_performance(p)


def test_the_guard_fails_a_ratio_only_below_its_floor(perf):
    want = {n: 1.0 for n in perf.GUARD_RATIOS}
    got = {**want, "sim_over_reference_4096": 0.79, "ddpg_update_share_of_matmul_peak": 0.81,
           "sim_portable_over_native_64": 3.0}
    rows = perf.compare_ratios(want, got, 0.2)
    assert [n for n, r in rows.items() if not r["ok"]] == ["sim_over_reference_4096"]
    with pytest.raises(SystemExit, match="no ratio sim_portable_over_native_64"):
        perf.compare_ratios({k: v for k, v in want.items() if k != "sim_portable_over_native_64"}, got, 0.2)


def test_docs_check_fails_on_a_planted_change_in_a_performance_table(tmp_path):
    for rel in ("README.md", "docs"):
        src = ROOT / rel
        (shutil.copytree if src.is_dir() else shutil.copy)(src, tmp_path / rel)
    exe = [sys.executable, "-m", "comfort_irl.cli", "docs", "--check", "--root", str(tmp_path)]
    assert subprocess.run(exe, capture_output=True, text=True).returncode == 0
    page = tmp_path / "docs" / "performance.md"
    text = page.read_text()
    start = text.index("<!-- generated: performance-simulator -->")
    row = text.index("| vector env, N = 4096 |", start)
    end = text.index("\n", row)
    page.write_text(text[:row] + "| vector env, N = 4096 | 1 | 2 | 2.00 |" + text[end:])
    out = subprocess.run(exe, capture_output=True, text=True)
    assert out.returncode == 1 and "block 'performance-simulator' differs" in out.stderr


@pytest.mark.perf  # timing: the CI step make test-performance, beside the guard itself (docs/performance.md)
def test_the_guard_fails_on_a_simulator_that_runs_twice():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "performance.py"), "guard", "--rounds", "7",
                          "--plant-slow-sim"], capture_output=True, text=True, timeout=900)
    assert out.returncode == 1, out.stdout + out.stderr
    res = json.loads(out.stdout)
    assert res["failed"] == ["sim_over_reference_4096"]  # half the car-steps per reference step, nothing else
    assert res["measurements"] == 2  # a failing ratio is measured twice before the guard fails
    row = res["ratios"]["sim_over_reference_4096"]
    assert row["measured"] < 0.65 * row["committed"], row  # tol: twice the work is 0.5x; 0.65 leaves the pairing's spread
    # both modes step twice, so their quotient stays put: a planted slowdown is not mistaken for a mode's
    assert res["ratios"]["sim_portable_over_native_64"]["ok"]


def test_the_guard_pairs_each_ratio_from_the_figures_it_names(perf):
    for name, ((m1, f1), (m2, f2)) in perf.GUARD_PAIRS.items():
        assert {m1, m2} <= set(perf.MODES) and {f1, f2} <= set(perf.GuardBlocks.FIGURES), name
    assert perf.GUARD_PAIRS["sim_portable_over_native_64"] == (("portable", "sim_64"), ("native", "sim_64"))


def test_the_guard_names_a_missing_code_path(perf, tmp_path):
    p = tmp_path / "performance.json"
    p.write_text(json.dumps({"schema": perf.SCHEMA, "guard": {"x86-64-v2": {}}}))
    with pytest.raises(SystemExit, match="no reference for the code path 'x86-64-v3'"):
        perf.main(["guard", "--summary", str(p), "--target", "x86-64-v3"])


@pytest.mark.slow
def test_ddpg_against_sb3_measures_ddpg_and_td3():
    """benchmarks/ddpg_experts.py's throughput part, which the performance page reads: ours and SB3's
    DDPG in a round, SB3's DDPG and TD3 with their defaults once, each a positive rate."""
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "ddpg_experts.py"), "--throughput-only", "--rounds", "1"],
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout)
    assert res["sb3_throughput_default"]["algo"] == "ddpg" and res["sb3_td3_throughput_default"]["algo"] == "td3"
    assert res["sb3_td3_throughput_default"]["env_steps_per_s"] > 0
    assert res["throughput_1_update_per_env_step"]["ours_env_steps_per_s_median"] > 0


def test_the_ddpg_tables_put_each_rate_over_ours():
    """Every row of the DDPG block is a table row of its header's width (no Python list printed),
    and each "÷ ours" is that trainer's env steps/s over ours, as the committed figures give it."""
    s = load_performance(ROOT / "docs" / "results" / "performance.json")
    text = render_performance(s)["performance-ddpg"]
    assert "[" not in text.replace("[400, 300]", "")
    for table in text.split("\n\n"):
        lines = table.splitlines()
        assert all(line.count("|") == lines[0].count("|") for line in lines), table
    d = s["ddpg_vs_sb3"]
    ours = d["throughput_1_update_per_env_step"]["ours_env_steps_per_s_median"]
    td3 = d["sb3_td3_throughput_default"]["env_steps_per_s"]
    assert f"| SB3 TD3, its defaults | {td3:,.0f} | {td3 / ours:.2f} |" in text


def test_the_simulator_work_row_is_its_own_count_times_the_substeps():
    s = load_performance(ROOT / "docs" / "results" / "performance.json")
    w = s["sim_work"]
    assert w["physics_flop_per_car_step"] == w["physics_substep_ops_vector_body"] * w["n_sub"] and w["vector_lanes"] >= 2
    assert w["physics_gflops"] == w["physics_flop_per_car_step"] * w["physics_car_steps_per_s_4096"] / 1e9
    assert f"{w['physics_gflops']:.1f} GFLOP/s" in render_performance(s)["performance-limits"]


def test_the_update_benchmark_runs_on_both_profiles(perf):
    """bench_ddpg_update (the page's DDPG rows) builds each profile's shaped-stage learner: the
    paper profile's one frame (31 inputs) and the history profile's two (62)."""
    out = perf.bench_ddpg_update(1, 2)
    assert {p: out[p]["obs_dim"] for p in out} == {"paper": 31, "history": 62}
    assert all(u["updates_per_s"] > 0 and u["gflops"] == u["updates_per_s"] * u["flops_per_update"] / 1e9 for u in out.values())
