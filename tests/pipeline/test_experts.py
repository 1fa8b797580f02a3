"""Expert search: seed ordering, K reached vs attempt cap, crash-safe re-run, config checks, and
the acceptance rule with the expert noise (a fragile policy is refused, a robust one accepted)."""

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

    def fake(out_dir, config, seed, progress_queue=None, progress=False, *, comfort, noise=None):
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
    # noisy_runs = 0: the search as it was then (the field is left out of the stamp)
    config, comfort = cfg(k=1, max_attempts=2, noisy_runs=0), ComfortConfig(threshold_g=0.25, measure="proxy")
    train_experts(tmp_path, config, comfort=comfort, progress=False)
    old = {k: v for k, v in to_dict(config).items()
           if k not in ("k", "max_attempts", "workers", "start_method", "noisy_runs")}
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


# ---------------------------------------------------------------------------- the acceptance rule
# The paper's premise is that the *noisy* expert trajectories (±0.01) are comfortable; an attempt
# is accepted only when its noise-free run and experts.noisy_runs runs with that noise all are.


class FragilePolicy:
    """Comfortable without noise, not with it: the hand-made lane keeper, plus a hard steering kick
    whenever the heading error |angle| exceeds the largest the lane keeper reaches on its own
    noise-free course run (by 1 %). Without noise that never happens, so its noise-free run is the
    lane keeper's, bit for bit; the expert noise ±0.01 pushes |angle| past it (by 8-15 % here), and
    the kick (half the steering lock) swings |a_y| far over the threshold."""

    def __init__(self, base, trigger_rad: float, kick: float = 0.5):
        self.base, self.trigger, self.kick = base, trigger_rad, kick

    def __call__(self, obs):
        from comfort_irl.sim.observation import IDX_ANGLE

        obs = np.asarray(obs)
        a = np.asarray(self.base(obs), dtype=np.float64).reshape(len(obs), 1)
        angle = obs[:, IDX_ANGLE].astype(np.float64)
        kick = np.where(np.abs(angle) > self.trigger, -self.kick * np.sign(angle), 0.0)
        return np.clip(a + kick[:, None], -1.0, 1.0)


@pytest.fixture(scope="module")
def policies():
    """(the robust lane keeper, the fragile one) on the default course and task."""
    from comfort_irl.rollout import rollout_course
    from comfort_irl.sim.env import EnvConfig
    from comfort_irl.sim.observation import IDX_ANGLE

    import sys

    if str(Path(__file__).parent) not in sys.path:  # as the other tests of this folder import it
        sys.path.insert(0, str(Path(__file__).parent))
    from handmade import lane_keeper_policy

    robust = lane_keeper_policy()
    traj = rollout_course(robust, EnvConfig(), num_cars=1, seed=0)[0]
    return robust, FragilePolicy(robust, 1.01 * float(np.abs(traj.observations[:, IDX_ANGLE]).max()))


def test_expert_acceptance_rejects_a_planted_fragile_policy(policies):
    from comfort_irl.sim.env import EnvConfig

    robust, fragile = policies
    env, noise = EnvConfig(), experts.ExpertNoise()  # the generate stage's default expert noise: ±0.01 uniform, white
    assert (noise.width, noise.distribution, noise.process) == (0.01, "uniform", "white")
    # the search before noisy_runs accepts it: its noise-free run is comfortable
    alone = experts.evaluate_expert(fragile, env, comfort=COMFORT, noisy_runs=0)
    assert alone["passed"] and alone["max_abs_lat_acc_g"] < 0.3 and "noisy" not in alone
    # with its noisy trajectories tested it is refused, and the record says why
    res = experts.evaluate_expert(fragile, env, comfort=COMFORT, noisy_runs=3, noise=noise, noise_seed=experts.noisy_seed(0, 7))
    assert res["noise_free_passed"] and not res["passed"]
    assert res["max_abs_lat_acc_g"] == alone["max_abs_lat_acc_g"]  # the noise-free run is the same run
    noisy = res["noisy"]
    assert noisy["runs"] == 3 and noisy["n_passed"] < 3 and not all(noisy["run_passed"])
    assert max(noisy["max_abs_lat_acc_g"]) > 0.3 and len(noisy["max_abs_lat_acc_g"]) == 3
    assert noisy["noise"] == {"width": 0.01, "distribution": "uniform", "process": "white", "time_s": None}
    assert "comfortable without noise, not with the expert noise ±0.01" in res["reason"]
    # the robust lane keeper is accepted: every noisy run finishes under the threshold
    ok = experts.evaluate_expert(robust, env, comfort=COMFORT, noisy_runs=3, noise=noise, noise_seed=experts.noisy_seed(0, 7))
    assert ok["passed"] and ok["noise_free_passed"] and ok["noisy"]["n_passed"] == 3
    assert all(0 < a < 0.3 for a in ok["noisy"]["max_abs_lat_acc_g"])
    assert max(ok["noisy"]["max_abs_lat_acc_g"]) > ok["max_abs_lat_acc_g"]  # the noise adds to the noise-free peak
    # a failing noise-free run is not driven with noise
    strict = experts.evaluate_expert(robust, env, comfort=ComfortConfig(threshold_g=0.05), noisy_runs=3, noise=noise)
    assert not strict["passed"] and strict["noise_free_passed"] is False and strict["noisy"] is None


def test_noisy_runs_zero_is_the_noise_free_comfort_test(policies):
    from comfort_irl.rollout import comfort_test, rollout_course
    from comfort_irl.sim.env import EnvConfig

    robust, _ = policies
    traj = rollout_course(robust, EnvConfig(), num_cars=1, seed=0)[0]
    assert experts.evaluate_expert(robust, EnvConfig(), comfort=COMFORT, noisy_runs=0) == comfort_test(traj).to_dict()


def test_an_attempt_trains_on_past_a_fragile_pass_and_records_the_noisy_runs(tmp_path, monkeypatch, policies):
    """run_attempt with a stand-in for train_ddpg whose policy is fragile at the first evaluation
    and robust at the second: the first does not stop training, the second is the accepted one,
    and result.json and the policy's sidecar record the noisy runs."""
    from comfort_irl.agents.history import TrainingHistory

    robust, fragile = policies

    def fake_train(env, ddpg, *, seed, checkpoint, evaluator, callback, curves, progress, **kw):
        history = TrainingHistory()
        for steps, pol in ((4000, fragile), (8000, robust)):
            m = evaluator(pol)
            history.evals.append({"env_steps": steps, "updates": steps // 4, "wall_s": steps / 1000, **m})
            if m["passed"]:
                break
        history.summary = {"stop_reason": "passed" if m["passed"] else "budget", "env_steps": steps, "updates": steps // 4,
                           "wall_s": steps / 1000}
        return robust, history

    monkeypatch.setattr(experts, "train_ddpg", fake_train)
    rec = experts.run_attempt(tmp_path, cfg(noisy_runs=3), 5, comfort=COMFORT)
    assert rec["status"] == "passed" and rec["evaluations"] == 2
    assert rec["first_pass_env_steps"] == 8000 and rec["first_noise_free_pass_env_steps"] == 4000
    assert rec["noise_free_passes"] == 2 and rec["fragile_evaluations"] == 1
    assert rec["metrics"]["noisy"]["n_passed"] == 3 and rec["metrics"]["noise_free_passed"]
    meta = json.loads((experts._attempt_dir(tmp_path, 5) / "policy.json").read_text())
    assert meta["search"]["noisy_runs"] == 3 and meta["search"]["noise"]["width"] == 0.01
    assert meta["search"]["noise_seed"] == experts.noisy_seed(0, 5)
    # noisy_runs = 0: the fragile policy's first evaluation is the pass, as before
    rec0 = experts.run_attempt(tmp_path / "before", cfg(noisy_runs=0), 5, comfort=COMFORT)
    assert rec0["status"] == "passed" and rec0["evaluations"] == 1 and "noise_free_passes" not in rec0
    assert "noisy" not in rec0["metrics"]


def test_the_noisy_acceptance_is_part_of_the_search_stamp(tmp_path, monkeypatch):
    fake_attempts(monkeypatch, passing={0})
    train_experts(tmp_path, cfg(k=1, max_attempts=2, noisy_runs=3), comfort=COMFORT, progress=False)
    with pytest.raises(ConfigError, match="noisy_runs"):  # the search before it is another search
        train_experts(tmp_path, cfg(k=1, max_attempts=2, noisy_runs=0), comfort=COMFORT, progress=False)
    with pytest.raises(ConfigError, match="noisy_noise"):  # and so is another expert noise
        train_experts(tmp_path, cfg(k=1, max_attempts=2, noisy_runs=3), comfort=COMFORT, progress=False,
                      noise=experts.ExpertNoise(width=0.02))
    summary = train_experts(tmp_path, cfg(k=1, max_attempts=2, noisy_runs=3), comfort=COMFORT, progress=False)
    assert summary["acceptance"]["noisy_runs"] == 3 and summary["acceptance"]["noise"]["width"] == 0.01
    assert summary["attempts"] == 1 and summary["wall_s"] >= 0 and summary["attempts_train_s"] == 2.0
    with pytest.raises(ConfigError, match="noisy_runs"):
        ExpertSearchConfig(noisy_runs=-1)


def test_the_expert_noise_comes_from_the_generate_stage_and_is_in_the_experts_key():
    from comfort_irl.jobs.manifest import stage_key
    from comfort_irl.pipeline.config import load_pipeline_config
    from comfort_irl.pipeline.stages import pipeline_stages

    def experts_key(*overrides):
        cfg_ = load_pipeline_config("paper", overrides=list(overrides))
        return stage_key(pipeline_stages(cfg_, progress=False)[0].config, [])

    for profile in ("paper", "history"):
        c = load_pipeline_config(profile)
        assert c.experts.noisy_runs >= 3
        assert experts.ExpertNoise.of(c.generate) == experts.ExpertNoise(c.generate.expert_noise, c.generate.noise_distribution)
    assert experts_key("generate.expert_noise=0.02") != experts_key()  # the noise the experts are accepted with
    assert experts_key("experts.noisy_runs=5") != experts_key()
    # the search before noisy_runs: no expert noise in its key
    assert experts_key("experts.noisy_runs=0", "generate.expert_noise=0.02") == experts_key("experts.noisy_runs=0")
