"""benchmarks/peers.py and benchmarks/peers/peer_models.py in this project's environment: the
exported peers' forward passes on hand-set weights, and the comparison's bookkeeping."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


sys.path.insert(0, str(ROOT / "tests"))
from float_bounds import ACT_ULPS, gamma  # noqa: E402

F32_ULPS = ACT_ULPS["tanh"]  # a float32 tanh, exp or log1p of torch: within 4 ulps (2 roundings each)

peer_models = _load("peer_models", ROOT / "benchmarks" / "peers" / "peer_models.py")
peers = _load("peers_benchmark", ROOT / "benchmarks" / "peers.py")

D = 31


def _identity_meta(**extra):
    return {"obs_offset": [0.0] * D, "obs_scale": [1.0] * D, **extra}


def test_policy_forward_on_hand_set_weights(tmp_path):
    # one tanh hidden unit reading feature 0, output 2·h, clipped to [-1, 1], times the action scale
    w0 = torch.zeros(1, D)
    w0[0, 0] = 1.0
    t = {"h.weight": w0, "h.bias": torch.zeros(1), "out.weight": torch.tensor([[2.0]]), "out.bias": torch.zeros(1)}
    meta = _identity_meta(kind="policy", action_scale=0.1,
                          layers=[{"linear": "h", "act": "tanh"}, {"linear": "out", "act": None}])
    meta["obs_offset"][0], meta["obs_scale"][0] = 1.0, 2.0  # feature 0 seen as (x - 1) / 2
    peer_models.save(tmp_path / "pol", t, meta)
    m = peer_models.PeerModel(tmp_path / "pol")
    obs = np.zeros((3, D))
    obs[:, 0] = [1.0, 2.0, 9.0]
    got = m.policy(obs)[:, 0]
    want = [0.0, 0.1 * 2 * math.tanh(0.5), 0.1 * 1.0]  # the last one clipped at 1
    # tol: float32: (x − 1)/2, ×1, +0, ×2 are exact; tanh F32_ULPS ulps, 0.1's float32 rounding
    # and the product's: relative gamma(2 F32_ULPS + 2)
    assert got == pytest.approx(want, rel=gamma(2 * F32_ULPS + 2), abs=0)


def test_airl_and_gail_rewards_on_hand_set_weights(tmp_path):
    # g(s) = s0 (after a RunningNorm with mean 1, var 4 - eps); h(s) = relu(s1) · 3
    g = {"g.n.running_mean": torch.full((D,), 1.0), "g.n.running_var": torch.full((D,), 4.0 - 1e-5),
         "g.l.weight": torch.zeros(1, D), "g.l.bias": torch.zeros(1)}
    g["g.l.weight"][0, 0] = 1.0
    h = {"h.a.weight": torch.zeros(1, D), "h.a.bias": torch.zeros(1), "h.b.weight": torch.tensor([[3.0]]),
         "h.b.bias": torch.zeros(1)}
    h["h.a.weight"][0, 1] = 1.0
    layers = [{"norm": "g.n", "eps": 1e-5}, {"linear": "g.l", "act": None}]
    pot = [{"linear": "h.a", "act": "relu"}, {"linear": "h.b", "act": None}]
    peer_models.save(tmp_path / "airl", {**g, **h}, _identity_meta(kind="reward", layers=layers, inputs=["state"],
                                                                  potential_layers=pot, discount=0.9, output="airl"))
    peer_models.save(tmp_path / "gail", g, _identity_meta(kind="reward", layers=layers, inputs=["state"], output="gail"))
    s = np.zeros((2, D))
    s[:, 0] = [5.0, -3.0]  # g = (s0 - 1) / 2 = 2, -2
    s[:, 1] = [1.0, 1.0]  # h(s) = 3
    s_next = np.zeros((2, D))
    s_next[:, 1] = [2.0, 2.0]  # h(s') = 6
    done = np.array([False, True])
    airl = peer_models.PeerModel(tmp_path / "airl").reward(s, s_next, done)
    # tol: float32: g = (s0 − 1)/sqrt(fl(4 − 1e-5) + 1e-5) within gamma(4) of ±2 (the variance's
    # two roundings, sqrt, the division); γ(1 − done)h(s′) gamma(3) of 5.4 (0.9's rounding, two
    # products); two sums on <= 2 + 5.4 + 3: gamma(6) of 10.4 in all
    assert airl == pytest.approx([2 + 0.9 * 6 - 3, -2 + 0 - 3], rel=0, abs=gamma(6) * 10.4)
    gail = peer_models.PeerModel(tmp_path / "gail").reward(s, s_next, done)
    want = [math.log1p(math.exp(2.0)), math.log1p(math.exp(-2.0))]  # −log σ(−L)
    # tol: float32 logsigmoid of L = ±2 (within gamma(4)·2, passed on with slope σ <= 1): its exp
    # and log1p F32_ULPS ulps each, a sum: gamma(4 F32_ULPS + 2) of <= 2.13
    assert gail == pytest.approx(want, rel=0, abs=gamma(4) * 2 + gamma(4 * F32_ULPS + 2) * 2.13)
    with pytest.raises(ValueError, match="has no policy"):
        peer_models.PeerModel(tmp_path / "gail").policy(s)


def test_peer_model_refuses_another_format(tmp_path):
    peer_models.save(tmp_path / "m", {"x": torch.zeros(1)}, _identity_meta(kind="policy"))
    text = (tmp_path / "m.json").read_text().replace(peer_models.FORMAT, "something-else")
    (tmp_path / "m.json").write_text(text)
    with pytest.raises(ValueError, match="something-else"):
        peer_models.PeerModel(tmp_path / "m")


def _cell(success, comfortable, a, steps=1000, wall=10.0, reward_wall=None):
    return {"success": success, "comfortable": comfortable, "max_lat_acc_g": a, "max_lat_acc_proxy_g": a / 2,
            "env_steps_to_policy": steps, "wall_to_policy_s": wall, "reward_wall_s": reward_wall, "reward_env_steps": None}


def test_best_hand_reward_ranks_comfort_then_finished_then_median():
    cells = {
        "kai/plain": [_cell(True, True, 0.2), _cell(True, False, 0.4)],  # 1 comfortable
        "tutorial/plain": [_cell(True, True, 0.25), _cell(True, True, 0.29)],  # 2 comfortable
        "survival/plain": [_cell(True, True, 0.1), _cell(True, True, 0.12)],  # 2 comfortable, lower median
        "kai/constrained": [_cell(False, False, 0.1)],
        "tutorial/constrained": [_cell(True, False, 0.5)],  # more finished wins over kai
    }
    assert peers.best_hand(cells, "plain") == "survival/plain"
    assert peers.best_hand(cells, "constrained") == "tutorial/constrained"
    assert peers.best_hand(cells, "other") is None


def test_summarize_method_counts_failed_runs_apart():
    cells = [_cell(True, True, 0.1, reward_wall=2.0), _cell(False, False, 0.3, reward_wall=4.0), {"seed": 3, "failed": "exit 1"}]
    s = peers.summarize_method(cells)
    assert (s["n"], s["failed_runs"], s["finished"], s["comfortable"]) == (3, 1, 1, 1)
    assert s["max_lat_acc_g"]["median"] == pytest.approx(0.2) and s["reward_wall_s"]["median"] == pytest.approx(3.0)
    assert s["reward_env_steps"] is None  # not a number for every seed


def test_table_csv_has_one_row_per_method():
    rows = [{"method": "BC", "trainer": "-", **peers.summarize_method([_cell(True, True, 0.1), _cell(True, True, 0.3)])}]
    lines = peers.table_csv(rows).strip().splitlines()
    assert lines[0].startswith("method,trainer,n,failed_runs,finished,comfortable,median_max_lat_acc_g")
    assert lines[1].startswith("BC,-,2,0,2,2,0.2,")


def test_the_peers_training_counts_cells_done_of_total_and_keeps_finished_ones(tmp_path):
    """train_peers on a stand-in interpreter that writes each record: a line per cell ending in
    [k/n cells ...], the cells with a record of this budget counted as done and not rerun."""
    import json as _json

    fake = tmp_path / "python"  # argv: train.py --run R --method M --seed S --out DIR --env-steps N
    fake.write_text("#!/bin/sh\n"
                    'shift; while [ $# -gt 0 ]; do case $1 in --method) m=$2;; --seed) s=$2;; --out) o=$2;; '
                    '--env-steps) n=$2;; esac; shift 2; done\n'
                    'mkdir -p "$o"; tag=$(printf "%s_seed%03d" "$m" "$s")\n'
                    'printf \'{"method":"%s","seed":%s,"env_step_budget":%s,"env_steps":%s,"wall_s":1}\' '
                    '"$m" "$s" "$n" "$n" > "$o/$tag.json"\n')
    fake.chmod(0o755)
    setup = peers.Setup(run=tmp_path, env=None, comfort=None, shaped=None, controls=None, seeds=(100, 101), env_steps=500,
                        trainers=("plain",), workers=2)
    models = tmp_path / "peers" / "models"
    models.mkdir(parents=True)
    (models / "bc_seed100.json").write_text(_json.dumps({"method": "bc", "seed": 100, "env_step_budget": 500,
                                                           "env_steps": 500, "wall_s": 1}))
    lines: list[str] = []
    done = peers.train_peers(setup, fake, lines.append, progress=False)
    assert sorted(done) == sorted(f"{m}_seed{s}" for m in peers.PEERS for s in ("100", "101"))
    assert len(lines) == 5 and all(ln.startswith("[peers] ") for ln in lines)  # bc_seed100 was kept
    counts = sorted(int(ln.split("[")[-1].split("/")[0]) for ln in lines)
    assert counts == [2, 3, 4, 5, 6] and all("/6 cells" in ln for ln in lines)
