"""The report's course map (analysis/course_map.py): the controls' lines come from the reward
check's re-driven runs (nothing is driven again), a run without controls shows the shaped stage's
policies, each panel names trainer, reward and comfortable count, and the figure is deterministic."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "pipeline"))
from test_reward_check import tiny_run  # noqa: E402,F401  (the fixture: a tiny run with controls)

from comfort_irl.analysis.course_map import MAP_FIGURE, controls_panels, run_course_map, shaped_runs  # noqa: E402
from comfort_irl.io import read_json  # noqa: E402


def _group(trainer, reward, seeds):
    return SimpleNamespace(source="controls", info={"trainer": trainer, "reward": reward},
                           trajectories=tuple((s, f"traj {trainer} {reward} {s}") for s in seeds))


def test_controls_panels_pair_the_learned_reward_with_the_control_per_trainer():
    conditions = [{"trainer": t, "reward": r, "seeds": [{"seed": s, "comfortable": s != 2} for s in (1, 2, 3)]}
                  for t in ("constrained", "plain") for r in ("learned", "kai", "survival")]
    groups = [_group(t, r, (1, 2, 3)) for t in ("constrained", "plain") for r in ("survival", "kai", "learned")]
    groups[-1] = _group("plain", "learned", (3, 1))  # seed 2's policy missing: 2 of 3 drawn
    panels, rows = controls_panels(groups, conditions, "kai")
    assert list(panels) == ["constrained trainer, learned reward: 2/3 comfortable", "constrained trainer, kai reward: 2/3 comfortable",
                            "plain trainer, learned reward: 2/3 comfortable (2 drawn)", "plain trainer, kai reward: 2/3 comfortable"]
    assert list(panels["plain trainer, learned reward: 2/3 comfortable (2 drawn)"]) == ["seed 1", "seed 3"]  # by seed
    assert rows[2] == {"trainer": "plain", "reward": "learned", "comfortable": 2, "n": 3, "seeds": [1, 3]}
    panels, rows = controls_panels(groups, conditions, "tutorial")  # not a control of this run: the learned reward alone
    assert [(r["trainer"], r["reward"]) for r in rows] == [("constrained", "learned"), ("plain", "learned")]


def test_the_map_draws_the_reward_checks_runs_and_drives_nothing_again(tiny_run, monkeypatch):
    from comfort_irl import rollout
    from comfort_irl.analysis.reward_check import run_reward_check
    from comfort_irl.irl import RewardModel

    run, cfg = tiny_run
    _, _, groups = run_reward_check(run, RewardModel.load(run / "irl" / "reward_model"), cfg)

    def no_driving(*a, **k):
        raise AssertionError("the course map drove a policy again")

    monkeypatch.setattr(rollout, "rollout_course", no_driving)
    summary = read_json(run / "controls" / "summary.json")
    shaped = [read_json(run / "shaped" / "seed005.json")["metrics"]]
    entry = run_course_map(run, cfg.env, groups, controls=summary, shaped_seeds=shaped, threshold_g=0.3)
    judged = {(c["trainer"], c["reward"]): int(c["seeds"][0]["comfortable"]) for c in summary["conditions"]}
    # the tiny run's controls: constrained x learned and plain x kai have policies (plain x survival has none)
    assert entry["source"] == "controls" and entry["control"] == "kai" and entry["figure"] == MAP_FIGURE
    assert entry["panels"] == [{"trainer": "constrained", "reward": "learned", "comfortable": judged[("constrained", "learned")], "n": 1, "seeds": [5]},
                               {"trainer": "plain", "reward": "kai", "comfortable": judged[("plain", "kai")], "n": 1, "seeds": [5]}]
    first = (run / MAP_FIGURE).read_bytes()
    run_course_map(run, cfg.env, groups, controls=summary, shaped_seeds=shaped, threshold_g=0.3)
    assert (run / MAP_FIGURE).read_bytes() == first  # deterministic: the same bytes again
    entry = run_course_map(run, cfg.env, groups, controls=summary, shaped_seeds=shaped, threshold_g=0.3, control="survival")
    assert [(r["trainer"], r["reward"]) for r in entry["panels"]] == [("constrained", "learned")]
    assert "no survival policy of this run was re-driven" in entry["note"]
    other = dataclasses.replace(cfg.env, simulator="scr://127.0.0.1:3001")  # judged outside the built-in course
    assert run_course_map(run, other, groups, controls=summary, shaped_seeds=shaped, threshold_g=0.3) is None


def test_a_run_without_controls_maps_the_shaped_stages_policies_re_driven_as_judged(tiny_run, tmp_path):
    run, cfg = tiny_run
    rec = read_json(run / "shaped" / "seed005.json")["metrics"]
    ((seed, traj),) = shaped_runs(run, cfg.env, [5])
    assert seed == 5 and float(np.max(np.abs(traj.lat_acc_g))) == rec["max_lat_acc_g"]  # the judged run, bit for bit
    entry = run_course_map(run, cfg.env, [], controls=None, shaped_seeds=[{**rec, "trainer": "plain"}], threshold_g=0.3)
    assert entry["source"] == "shaped" and "this run has no controls" in entry["note"]
    assert entry["panels"] == [{"trainer": "plain", "reward": "learned", "comfortable": int(rec["comfortable"]), "n": 1, "seeds": [5]}]
    assert (run / MAP_FIGURE).stat().st_size > 0
    empty = tmp_path / "no_policies"
    empty.mkdir()
    assert run_course_map(empty, cfg.env, [], controls=None, shaped_seeds=[rec], threshold_g=0.3) is None
