"""Expert search: seed ordering, K reached vs attempt cap, crash-safe re-run, config checks."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from comfort_irl.agents.policy import Policy
from comfort_irl.agents.networks import Actor
from comfort_irl.rollout import ObsNormalizer
from comfort_irl.config import ConfigError, from_dict
from comfort_irl.io import write_json
from comfort_irl.pipeline import experts
from comfort_irl.pipeline.experts import ExpertSearchConfig, train_experts
from comfort_irl.rollout.comfort import ComfortConfig

COMFORT = ComfortConfig()  # the criterion the search is handed (a pipeline's [comfort])


def fake_attempts(monkeypatch, passing, crash_at=None):
    """Replace the DDPG attempt by one that passes for the seeds in ``passing``."""
    calls = []

    def fake(out_dir, config, seed, progress_queue=None, progress=False, *, comfort):
        if seed == crash_at:
            raise KeyboardInterrupt
        calls.append(seed)
        adir = experts._attempt_dir(Path(out_dir), seed)
        adir.mkdir(parents=True, exist_ok=True)
        torch.manual_seed(seed)
        Policy(Actor(31, 1, (8,)), ObsNormalizer.torcs(), {"seed": seed}).save(adir / "policy")
        ok = seed in passing
        rec = {"seed": seed, "status": "passed" if ok else "failed", "reason": "fake",
               "metrics": {"passed": ok, "max_abs_lat_acc_g": 0.1 + seed / 100, "max_abs_lat_acc_proxy_g": 0.01,
                           "distance_m": 600.0, "time_s": 27.0},
               "training": {"wall_s": 2.0 + seed, "env_steps": 100}, "first_pass_wall_s": 1.0 + seed if ok else None}
        write_json(adir / "result.json", rec)
        return rec

    monkeypatch.setattr(experts, "run_attempt", fake)
    return calls


def cfg(**kw):
    return ExpertSearchConfig(workers=1, **kw)


def test_first_k_passing_seeds_in_order(tmp_path, monkeypatch):
    calls = fake_attempts(monkeypatch, passing={1, 3, 4})
    summary = train_experts(tmp_path, cfg(k=2, max_attempts=6), comfort=COMFORT, progress=False)
    assert calls == [0, 1, 2, 3]
    assert summary["reached_k"] and summary["count"] == 2 and summary["attempts"] == 4 and not summary["cap_hit"]
    assert [e["id"] for e in summary["accepted"]] == ["expert_00", "expert_01"]
    assert [e["seed"] for e in summary["experts"]] == [1, 3]
    assert summary["failed"] == [0, 2] and "found K = 2" in summary["message"]
    assert summary["first_expert_train_s"] == 2.0
    meta = json.loads((tmp_path / "experts" / "expert_01.json").read_text())
    assert meta["seed"] == 3 and meta["expert_index"] == 1 and meta["normalizer"]["kind"] == "torcs"
    np.testing.assert_array_equal(Policy.load(tmp_path / "experts" / "expert_00")(np.zeros((2, 31))),
                                  Policy.load(tmp_path / "attempts" / "seed_0001" / "policy")(np.zeros((2, 31))))
    att = json.loads((tmp_path / "experts" / "attempts.json").read_text())
    assert [a["seed"] for a in att["attempts"]] == [0, 1, 2, 3] and att["experts"] == [1, 3]
    assert json.loads((tmp_path / "experts" / "summary.json").read_text())["count"] == 2


def test_attempt_cap_is_reported(tmp_path, monkeypatch):
    fake_attempts(monkeypatch, passing={2})
    summary = train_experts(tmp_path, cfg(k=3, max_attempts=4), comfort=COMFORT, progress=False)
    assert not summary["reached_k"] and summary["cap_hit"] and summary["count"] == 1 and summary["attempts"] == 4
    assert "attempt cap hit: 1 of K = 3" in summary["message"]


def test_rerun_after_kill_keeps_accepted_models_and_continues(tmp_path, monkeypatch):
    fake_attempts(monkeypatch, passing={0, 2, 3}, crash_at=3)
    with pytest.raises(KeyboardInterrupt):
        train_experts(tmp_path, cfg(k=3, max_attempts=8), comfort=COMFORT, progress=False)
    first = (tmp_path / "experts" / "expert_01.safetensors").read_bytes()
    assert json.loads((tmp_path / "experts" / "expert_01.json").read_text())["seed"] == 2
    calls = fake_attempts(monkeypatch, passing={0, 2, 3})
    summary = train_experts(tmp_path, cfg(k=3, max_attempts=8), comfort=COMFORT, progress=False)
    assert calls == [3]  # finished attempts are not re-run
    assert [e["seed"] for e in summary["experts"]] == [0, 2, 3]
    assert (tmp_path / "experts" / "expert_01.safetensors").read_bytes() == first
    # a bigger K on the same directory goes on from there
    calls = fake_attempts(monkeypatch, passing={0, 2, 3, 5})
    summary = train_experts(tmp_path, cfg(k=4, max_attempts=8), comfort=COMFORT, progress=False)
    assert calls == [4, 5] and summary["count"] == 4


def test_other_configuration_in_same_out_dir_is_refused(tmp_path, monkeypatch):
    fake_attempts(monkeypatch, passing={0})
    train_experts(tmp_path, cfg(k=1, max_attempts=2), comfort=COMFORT, progress=False)
    with pytest.raises(ConfigError, match="threshold_g"):  # another comfort criterion is another search
        train_experts(tmp_path, cfg(k=1, max_attempts=2), comfort=ComfortConfig(threshold_g=0.2), progress=False)


def test_the_search_stamp_is_the_one_of_searches_made_with_a_comfort_copy(tmp_path, monkeypatch):
    """ExpertSearchConfig held threshold_g and measure until [comfort] was passed down: the stamp
    of an out_dir is still the hash of the config with them, so such a search goes on."""
    from comfort_irl import numerics
    from comfort_irl.config import config_hash, to_dict

    fake_attempts(monkeypatch, passing={0})
    config, comfort = cfg(k=1, max_attempts=2), ComfortConfig(threshold_g=0.25, measure="proxy")
    train_experts(tmp_path, config, comfort=comfort, progress=False)
    old = {k: v for k, v in to_dict(config).items() if k not in ("k", "max_attempts", "workers", "start_method")}
    old.update(threshold_g=0.25, measure="proxy", numerics=numerics.apply())  # as the old to_dict(config) had them
    stamp = json.loads((tmp_path / "experts" / "search_config.json").read_text())
    assert stamp["hash"] == config_hash(old) and list(stamp["config"]).index("threshold_g") < list(stamp["config"]).index("eval_seed")
    summary = json.loads((tmp_path / "experts" / "summary.json").read_text())
    assert (summary["threshold_g"], summary["measure"]) == (0.25, "proxy")


def test_config_validation_and_profiles():
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(ExpertSearchConfig, {"ddpg": {"lr": 1e-3}})
    with pytest.raises(ConfigError, match="max_attempts"):
        ExpertSearchConfig(k=5, max_attempts=3)
    c = ExpertSearchConfig()
    assert c.k == 10 and c.ddpg.gamma == 0.99 and not hasattr(c, "threshold_g")  # the criterion is [comfort]
    from comfort_irl.pipeline.config import load_pipeline_config

    assert load_pipeline_config("quick").experts.k <= 3  # the profiles are the one source of these settings
    assert load_pipeline_config("paper").experts.k == 10


@pytest.mark.slow
def test_real_search_finds_comfortable_experts_in_parallel(tmp_path):
    """Two workers (spawn) on the built-in simulator; the quick profile's settings."""
    import dataclasses

    from comfort_irl.pipeline.config import load_pipeline_config

    config = dataclasses.replace(load_pipeline_config("quick").experts, k=2, workers=2)
    summary = train_experts(tmp_path, config, comfort=COMFORT, progress=False)
    assert summary["reached_k"], summary["message"]
    for e in summary["accepted"]:
        assert e["max_abs_lat_acc_g"] < 0.3 and e["distance_m"] > 590
        assert Policy.load(tmp_path / "experts" / e["id"])(np.zeros((1, 31))).shape == (1, 1)
    # a second run is a no-op that keeps the same experts
    again = train_experts(tmp_path, config, comfort=COMFORT, progress=False)
    assert [e["seed"] for e in again["accepted"]] == [e["seed"] for e in summary["accepted"]]


def test_worker_processes_serve_several_attempts_with_the_same_results(tmp_path, monkeypatch):
    """Three short real attempts on two spawned worker processes: the pool starts two processes,
    not three, and every attempt's policy has the same bits as in the one-process search."""
    import dataclasses

    from comfort_irl.pipeline.config import load_pipeline_config

    base = load_pipeline_config("quick").experts
    config = dataclasses.replace(base, k=3, max_attempts=3, workers=2,
                                 ddpg=dataclasses.replace(base.ddpg, total_env_steps=1600, eval_interval=800))
    from comfort_irl.jobs import executor

    started = []
    real_pool = executor.ProcessPoolExecutor

    def counting(*args, **kwargs):
        started.append(args[0])
        return real_pool(*args, **kwargs)

    monkeypatch.setattr(executor, "ProcessPoolExecutor", counting)
    pooled = train_experts(tmp_path / "pool", config, comfort=COMFORT, progress=False)
    alone = train_experts(tmp_path / "alone", dataclasses.replace(config, workers=1), comfort=COMFORT, progress=False)
    assert started == [2]  # one pool of two processes for the three attempts; none for the one-process search
    assert pooled["attempts"] == alone["attempts"] == 3
    for seed in range(3):
        a = experts._attempt_dir(tmp_path / "pool", seed) / "policy.safetensors"
        b = experts._attempt_dir(tmp_path / "alone", seed) / "policy.safetensors"
        assert a.read_bytes() == b.read_bytes()
        ra, rb = (json.loads((p.parent / "result.json").read_text()) for p in (a, b))
        assert ra["status"] == rb["status"] and ra["metrics"] == rb["metrics"]
