"""The report's "Compared with other methods" section, from RUN/peers/results.json (benchmarks/peers.py)."""

from __future__ import annotations

import json

from comfort_irl.analysis.render import render_md as _render_md
from comfort_irl.analysis.sections import peers_blocks


def _summary(median, lo, hi):
    return {"n": 5, "median": median, "min": lo, "max": hi, "mean": median, "ci95": [lo, hi]}


def test_no_section_without_peers_results(tmp_path):
    assert peers_blocks(tmp_path) == []


def test_section_lists_each_method_with_counts_and_intervals(tmp_path):
    rows = [
        {"method": "LogReg-IRL reward + DDPG", "trainer": "plain", "n": 5, "failed_runs": 0, "finished": 5, "comfortable": 4,
         "max_lat_acc_g": _summary(0.2255, 0.0677, 0.4571), "max_lat_acc_proxy_g": _summary(0.1805, 0.0339, 0.4355),
         "env_steps_to_policy": _summary(8000, 4000, 12000), "wall_to_policy_s": _summary(31.4, 20, 40),
         "reward_wall_s": _summary(1.53, 1.53, 1.53)},
        {"method": "BC", "trainer": "-", "n": 5, "failed_runs": 0, "finished": 0, "comfortable": 0,
         "max_lat_acc_g": _summary(0.05, 0.04, 0.06), "max_lat_acc_proxy_g": None,
         "env_steps_to_policy": _summary(0, 0, 0), "wall_to_policy_s": _summary(18.2, 17, 19), "reward_wall_s": None},
    ]
    (tmp_path / "peers").mkdir()
    (tmp_path / "peers" / "results.json").write_text(json.dumps({
        "seeds": [100, 101, 102, 103, 104], "threshold_g": 0.3, "measure": "physical", "env_step_budget": 60000,
        "action_scale": 0.1, "versions": {"imitation": "1.0.1", "stable_baselines3": "2.2.1", "gymnasium": "0.29.1"},
        "rows": rows, "figure": "peers/comparison.png"}))
    blocks = peers_blocks(tmp_path)
    assert blocks[0] == ("h2", "Compared with other methods")
    table = next(b for b in blocks if b[0] == "table")
    assert table[2][0][:5] == ["LogReg-IRL reward + DDPG", "plain", "5/5", "4/5", "0.226 (0.068–0.457)"]
    assert table[2][0][6:] == ["8,000", "31", "1.5"]
    assert table[2][1][2:6] == ["0/5", "0/5", "0.050 (0.040–0.060)", "–"] and table[2][1][8] == "–"
    md = _render_md(blocks)
    assert "## Compared with other methods" in md and "imitation 1.0.1" in md and "60,000 env steps" in md
    assert ("img", "peers/comparison.png", "Max |a_y| physical per seed and method (benchmarks/peers.py)") in blocks
