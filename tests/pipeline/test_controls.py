"""The oracle-free shaped stage and its controls: no comfort info is read before the final
judgement, the permutation control, the one normalisation path, resume per cell."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.agents.ddpg import DDPGConfig
from comfort_irl.analysis.stats import bootstrap_median_diff_ci
from comfort_irl.pipeline import rewards as R
from comfort_irl.pipeline import shaped as S
from comfort_irl.sim.env import EnvConfig

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import U32  # noqa: E402

COMFORT_KEYS = ("lat_acc_g", "lat_acc_proxy_g")


class ComfortRead(AssertionError):
    pass


class GuardedInfo(dict):
    """An info dict whose comfort entries raise when read, by key or by iteration over values."""

    def _check(self, key):
        if key in COMFORT_KEYS:
            raise ComfortRead(f"info[{key!r}] was read")

    def __getitem__(self, key):
        self._check(key)
        return super().__getitem__(key)

    def get(self, key, default=None):
        self._check(key)
        return super().get(key, default)

    def items(self):
        raise ComfortRead("info.items() was read")

    def values(self):
        raise ComfortRead("info.values() was read")


class GuardedVectorEnv:
    """A SAME_STEP vector env passing everything through but the comfort infos."""

    def __init__(self, venv):
        self._venv = venv

    def __getattr__(self, name):
        return getattr(self._venv, name)

    def step(self, action):
        obs, r, term, trunc, info = self._venv.step(action)
        info = GuardedInfo(info)
        if isinstance(info.get("final_info"), dict):
            dict.__setitem__(info, "final_info", GuardedInfo(dict.__getitem__(info, "final_info")))
        return obs, r, term, trunc, info


@pytest.fixture
def guarded_sim(monkeypatch):
    """Every vector env the package builds from an EnvConfig is guarded."""
    import comfort_irl.rollout.envs as envs

    real = envs.make_vector_env
    monkeypatch.setattr(envs, "make_vector_env", lambda *a, **k: GuardedVectorEnv(real(*a, **k)))
    return real


def _tiny_ddpg(**kw) -> DDPGConfig:
    base = dict(total_env_steps=1600, warmup_steps=200, eval_interval=400, checkpoint_interval=100, batch_size=64,
                smooth_temporal=300.0, smooth_spatial=1000.0, smooth_sigma_range=1.0, mirror_actor=True)
    base.update(kw)
    return DDPGConfig(**base)


def test_the_guard_bites(guarded_sim):
    """A comfort-reading rollout on the guarded env fails: the proof below can fail."""
    from comfort_irl.rollout import rollout_course

    with pytest.raises(ComfortRead):
        rollout_course(lambda o: np.zeros((len(o), 1)), EnvConfig(), num_cars=1, seed=0, max_steps=2000)


@pytest.mark.parametrize("patience", [0, -1])
def test_training_stopping_and_selection_never_read_comfort(guarded_sim, tmp_path, patience):
    """train_and_select (training, stop and selection of the shaped stage) runs on an env whose
    a_y infos raise when read; its selection uses returns and the success flag only."""
    reward = R.TrainingReward("survival", "kai", R.SurvivalReward(0.99), 1.0)
    policy, rec = S.train_and_select(EnvConfig(), _tiny_ddpg(), reward, seed=3, patience=patience,
                                     checkpoint=tmp_path / "ckpt")
    assert rec["evaluations"] >= 1 and rec["env_steps"] <= 1600
    assert rec["selected"] in ("best finished evaluation", "final policy (no evaluation finished the course)")
    curves = (tmp_path / "ckpt.curves.csv").read_text()
    assert "max_abs_lat_acc_g" in curves.splitlines()[0]


def test_kai_condition_never_reads_comfort_infos(guarded_sim, tmp_path):
    """The env's own reward (kai reads Yac inside the env step) does not need the infos either."""
    reward = R.build_reward("kai", tmp_path, 0.99)
    assert reward.fn is None and reward.env_reward == "kai"
    S.train_and_select(EnvConfig(), _tiny_ddpg(total_env_steps=800, mirror_actor=False), reward, seed=1, patience=0)


def test_selector_picks_the_best_finished_return_and_stops_after_patience():
    sel = S._Selector(EnvConfig(), None, 0, patience=2, snapshot=None, earlier=[])

    class FakeReward:
        def __init__(self, seq):
            self.seq = iter(seq)

        def course_return(self, traj):
            return next(self.seq)

    import comfort_irl.rollout as C

    outcomes = iter([False, True, True, True])
    real = C.rollout_course
    C.rollout_course = lambda *a, **k: [type("T", (), {"success": next(outcomes), "distance_m": 1.0, "num_steps": 3})()]
    try:
        sel.reward = FakeReward([5.0, 1.0, 3.0, 2.0])
        passed = [sel(f"policy{i}")["passed"] for i in range(4)]
    finally:
        C.rollout_course = real
    assert passed == [False, False, False, True]  # first finish at the 2nd evaluation, 2 more after it
    assert sel.best_return == 3.0 and sel.best_policy == "policy2"  # 5.0 did not finish


def test_survival_reward_hand_values():
    r = R.SurvivalReward(0.99)(None, None, np.array([False, True, True]), np.array([False, False, True]))
    # float32: 0.99/0.01 = 99 − 9e-14 rounds to 99, and 1 + 99 is exact
    np.testing.assert_array_equal(r, [1.0, 0.0, 1.0 + 99.0])


def test_reward_scales_known_answer():
    vals = {"learned": np.array([3.0, -4.0]), "kai": np.array([1.0, 1.0]), "survival": np.ones(5)}
    sc = R.reward_scales(vals, "learned_rms")
    assert sc["learned"]["scale"] == 1.0  # exactly: the shaped stage's reward is unchanged
    assert sc["learned"]["rms"] == pytest.approx(np.sqrt(12.5))
    assert sc["kai"]["scale"] == pytest.approx(np.sqrt(12.5))
    unit = R.reward_scales(vals, "unit_rms")
    assert unit["learned"]["scale"] == pytest.approx(1 / np.sqrt(12.5)) and unit["kai"]["scale"] == pytest.approx(1.0)
    assert all(v["scale"] == 1.0 for v in R.reward_scales(vals, "none").values())
    with pytest.raises(ValueError, match="cannot normalise"):
        R.reward_scales({"learned": np.zeros(3)}, "none")
    with pytest.raises(ValueError, match="needs the learned reward"):
        R.reward_scales({"kai": np.ones(3)}, "learned_rms")


def test_every_condition_is_scaled_through_reward_scale(tmp_path):
    """One normalisation path: the factor reaches the trainer as DDPGConfig.reward_scale, for the
    env's rewards and the callables alike, and returns are reported on the same scale."""
    cfg = DDPGConfig(reward_scale=2.0)
    for name in ("kai", "tutorial", "survival"):
        tr = R.build_reward(name, tmp_path, 0.99, scale=0.5)
        assert tr.ddpg_config(cfg).reward_scale == 1.0
    traj = type("T", (), {"rewards": np.array([1.0, 2.0]), "terminated": np.array([False, True]), "success": False,
                          "observations": np.zeros((3, 31))})()
    assert R.TrainingReward("kai", "kai", None, 0.5).course_return(traj) == pytest.approx(1.5)
    assert R.TrainingReward("survival", "kai", R.SurvivalReward(0.99), 2.0).course_return(traj) == pytest.approx(2.0)


def test_kai_from_sensors_matches_the_env_reward():
    """The normalisation's kai values (Yac from Δ speedY/Δt of the sensors) match the env's kai
    reward on the same steps of a lane-keeping drive."""
    from comfort_irl.rollout import rollout_course
    from comfort_irl.sim.controller import lane_keeping_steer

    cfg = EnvConfig()
    traj = rollout_course(lambda o: lane_keeping_steer(o).reshape(-1, 1), cfg, num_cars=1, seed=0, steer_noise=0.05)[0]
    obs = traj.observations
    keep = ~traj.terminated
    ours = R._per_step_values("kai", None, obs[:-1][keep], obs[1:][keep], cfg.control_dt)
    # tol: the env's kai reward reads its float64 state, ours the float32 sensors (U32 of each),
    # and the reward is stored in float32 (U32 of it); the terms' largest slopes: 0.2/η·3√3/8 = 13
    # per rad of angle or unit of trackPos, 0.3/100 per km/h of speedX, 0.3·3√3/8 = 0.195 per
    # km/h/s of Yac = Δ speedY/dt; steps whose |Yac| lies within its error of the 5 km/h/s switch
    # (a jump) are left out
    from comfort_irl.sim.observation import IDX_ANGLE, IDX_SPEED_X, IDX_SPEED_Y, IDX_TRACK_POS

    s, s1 = obs[:-1][keep].astype(np.float64), obs[1:][keep].astype(np.float64)
    yac = (s1[:, IDX_SPEED_Y] - s[:, IDX_SPEED_Y]) / cfg.control_dt
    e_yac = U32 * (np.abs(s[:, IDX_SPEED_Y]) + np.abs(s1[:, IDX_SPEED_Y])) / cfg.control_dt
    want = traj.rewards[keep].astype(np.float64)
    bound = (U32 * np.abs(want) + 13 * U32 * (np.abs(s1[:, IDX_ANGLE]) + np.abs(s1[:, IDX_TRACK_POS]))
             + 0.003 * U32 * np.abs(s1[:, IDX_SPEED_X]) + 0.195 * e_yac + 1e-12)
    far = np.abs(np.abs(yac) - 5.0) > e_yac
    assert far.sum() >= far.size - 2
    err = np.abs(ours - want)[far]
    assert np.all(err <= bound[far]), (err.max(), bound[far][err > bound[far]])


def test_permutation_keeps_class_sizes_and_changes_labels():
    truth = np.r_[np.ones(3, bool), np.zeros(4, bool)]
    for seed in range(20):
        lab = R.permute_episode_labels(3, 4, seed)
        assert lab.sum() == 3 and lab.size == 7
        assert np.sum(lab[:3] == 0) == 1 and np.sum(lab[3:]) == 1  # k = min(3, 4) // 2 = 1 swapped each way
    lab = R.permute_episode_labels(10, 10, 7)
    assert np.sum(lab[:10]) == 5 and np.sum(lab[10:]) == 5  # half of each class relabelled
    np.testing.assert_array_equal(lab, R.permute_episode_labels(10, 10, 7))
    assert not np.array_equal(R.permute_episode_labels(10, 10, 7), R.permute_episode_labels(10, 10, 8))
    assert not np.array_equal(R.permute_episode_labels(3, 4, 0), truth)
    with pytest.raises(ValueError, match="at least 2 episodes"):
        R.permute_episode_labels(1, 4, 0)


def test_median_difference_interval_known_answer():
    d = bootstrap_median_diff_ci([2.0, 2.0, 2.0], [0.5, 0.5])
    assert d == {"diff": 1.5, "ci95": [1.5, 1.5]}
    d = bootstrap_median_diff_ci([1.0, 2.0, 3.0, 4.0, 5.0], [0.0] * 5)
    assert d["diff"] == 3.0 and 1.0 <= d["ci95"][0] < 3.0 < d["ci95"][1] <= 5.0


def _job(folder, tag, **fields):
    from comfort_irl.jobs.cells import TrainJob
    from comfort_irl.sim.env import EnvConfig

    base = dict(reward="kai", scale=1.0, ddpg=DDPGConfig(), env=EnvConfig(), seed=1, patience=0, threshold_g=0.3,
                measure="physical", model_digest=None, out=str(folder), tag=tag, stage="t")
    return TrainJob(**{**base, **fields})


def test_cells_resume_after_a_kill(tmp_path, monkeypatch):
    """A killed controls run keeps its finished cells: the rerun trains only the missing ones."""
    from comfort_irl.io import write_json

    ran = []

    def fake(job):
        if job.tag == "c2" and not ran.count("killed"):
            ran.append("killed")
            raise KeyboardInterrupt  # the kill, after c1 was written
        ran.append(job.tag)
        m = {"seed": job.seed, "success": True, "max_lat_acc_g": 0.1, "max_lat_acc_proxy_g": 0.01,
             "selected_env_steps": 10, "train_wall_s": 1.0}
        write_json(job.record, {"cell_key": job.key, "metrics": m})
        return m

    monkeypatch.setattr(S, "train_cell", fake)
    jobs = [_job(tmp_path, f"c{i}", seed=i) for i in (1, 2, 3)]
    with pytest.raises(KeyboardInterrupt):
        S.run_cells(jobs, workers=1, log=lambda s: None)
    assert ran == ["c1", "killed"]
    done = S.run_cells(jobs, workers=1, log=lambda s: None)
    assert ran == ["c1", "killed", "c2", "c3"] and sorted(done) == ["c1", "c2", "c3"]
    jobs[0] = dataclasses.replace(jobs[0], patience=3)  # a changed setting retrains that cell only
    S.run_cells(jobs, workers=1, log=lambda s: None)
    assert ran[-1] == "c1" and len(ran) == 5


def test_controls_config_errors():
    from comfort_irl.pipeline.controls import ControlsConfig

    with pytest.raises(ValueError, match="controls.rewards"):
        ControlsConfig(rewards=("learned", "nope"))
    with pytest.raises(ValueError, match="learned reward must be"):
        ControlsConfig(rewards=("kai",))
    with pytest.raises(ValueError, match="plain_action_scale"):
        S.ShapedConfig(plain_action_scale=0.0)
    with pytest.raises(ValueError, match="shaped.trainer"):
        S.ShapedConfig(trainer="fancy")
    with pytest.raises(ValueError, match="eval_interval"):
        S.ShapedConfig(ddpg=DDPGConfig(eval_interval=0))


def test_plain_trainer_drops_the_constraints_only():
    from comfort_irl.pipeline.shaped import trainer_config

    shaped = S.ShapedConfig().ddpg
    plain = trainer_config("plain", shaped, 0.25)
    assert (plain.smooth_temporal, plain.smooth_spatial, plain.mirror_actor, plain.action_scale) == (0.0, 0.0, False, 0.25)
    same = {f.name for f in dataclasses.fields(DDPGConfig)} - {"smooth_temporal", "smooth_spatial", "smooth_sigma_range",
                                                                "mirror_actor", "action_scale"}
    assert all(getattr(plain, k) == getattr(shaped, k) for k in same)
    assert trainer_config("constrained", shaped, 0.25) is shaped


def test_fisher_exact_known_answers():
    from comfort_irl.analysis.stats import fisher_exact_greater

    assert fisher_exact_greater(5, 5, 0, 5) == pytest.approx(1 / 252)  # C(10,5) = 252 tables, one as extreme
    assert fisher_exact_greater(5, 5, 1, 5) == pytest.approx(5 / 210)  # C(10,6) = 210; a has all 5 in 5 of them
    assert fisher_exact_greater(3, 5, 3, 5) == pytest.approx((10 * 10 + 5 * 10 + 1 * 5) / 210)  # a has 3, 4 or 5 of 6
    assert fisher_exact_greater(0, 5, 5, 5) == 1.0
    with pytest.raises(ValueError, match="group b"):
        fisher_exact_greater(1, 5, 6, 5)


def test_verdict_counts_rates_before_maxima():
    """A control whose runs left the road early has a low max a_y; it is still clearly worse."""
    from comfort_irl.pipeline.controls import clearly_worse, verdict

    def row(reward, comfortable, finished, ay, p=None, ci=None):
        r = {"trainer": "plain", "reward": reward, "n": 5,
             "summary": {"comfort_rate": comfortable / 5, "success_rate": finished / 5,
                         "max_lat_acc_g": {"median": ay}, "max_lat_acc_proxy_g": {"median": ay}}}
        if p is not None:
            r["comfort_p_learned_better"] = p
            r["vs_learned"] = {"max_lat_acc_g": {"diff": 0.0, "ci95": ci}}
        return r

    crashed = row("survival", 0, 0, 0.05, p=1 / 252, ci=[-0.1, -0.05])
    close = row("kai", 4, 5, 0.14, p=0.5, ci=[-0.02, 0.03])
    assert clearly_worse(crashed) and not clearly_worse(close)
    text = verdict([row("learned", 5, 5, 0.13), crashed, close], 0.3)[0]
    assert "Clearly worse: survival (0/5 comfortable, 0/5 finished" in text and "Not clearly worse: kai" in text
    few = [dict(r, n=1) for r in (row("learned", 5, 5, 0.13), crashed, close)]
    text = verdict(few, 0.3)[0]
    assert "this is no verdict" in text and "Clearly" not in text and "Not clearly" not in text


def test_a_cell_written_before_the_measures_gets_them_from_its_trajectory(tmp_path, monkeypatch):
    """A finished cell without comfort measures is not retrained: they come from its stored arrays."""
    from comfort_irl.io import read_json, write_json
    from comfort_irl.rollout import measures_from_arrays

    def never(job):
        raise AssertionError("a finished cell was retrained")

    monkeypatch.setattr(S, "train_cell", never)
    lat = [0.0, 0.05, 0.12, 0.12, 0.05, 0.0, 0.0, 0.0]
    traj = {"dist_raced": list(range(8)), "lat_acc_g": lat, "lat_acc_proxy_g": [0.0] * 8, "steer": [0.0, 0.01] * 4}
    m = {"seed": 1, "success": True, "max_lat_acc_g": 0.12, "max_lat_acc_proxy_g": 0.0, "selected_env_steps": 10,
         "train_wall_s": 1.0}
    job = _job(tmp_path, "c1")
    assert job.env.control_dt == 0.02 and job.threshold_g == 0.3
    write_json(tmp_path / "c1.json", {"cell_key": job.key, "metrics": m, "trajectory": traj})
    done = S.run_cells([job], workers=1, log=lambda s: None)
    want = measures_from_arrays(lat, [0.0] * 8, [0.0, 0.01] * 4, 0.02, 0.3)
    assert done["c1"]["measures"] == want
    assert done["c1"]["measures"]["time_above_0p1g_frac"] == 0.25
    assert read_json(tmp_path / "c1.json")["metrics"]["measures"] == want  # written back


def test_a_whole_budget_run_gives_the_first_finish_stop_too(tmp_path):
    """Training up to the first finished evaluation is the same whatever comes after it, so the
    whole-budget run's first finished policy is the policy a patience-0 run reports, bit for bit."""
    import torch

    track = tmp_path / "short.toml"
    track.write_text('name = "short"\ndescription = "60 m straight"\nwidth_m = 12.0\n\n'
                     '[[segments]]\ntype = "straight"\nlength_m = 60.0\n')
    env = EnvConfig(track=str(track), reward="oracle")
    reward = R.build_reward("oracle", tmp_path, 0.99)
    cfg = _tiny_ddpg(total_env_steps=2400, mirror_actor=False, smooth_temporal=0.0, smooth_spatial=0.0, smooth_sigma_range=0.0)
    first, rec0 = S.train_and_select(env, cfg, reward, seed=3, patience=0, checkpoint=tmp_path / "first")
    whole, rec1 = S.train_and_select(env, cfg, reward, seed=3, patience=-1, checkpoint=tmp_path / "whole", keep_first=True)
    assert rec0["stop_reason"] == "finished the course" and rec1["stop_reason"] == "total_env_steps"
    assert rec1["first_finish_env_steps"] == rec0["selected_env_steps"] < rec1["env_steps"]
    kept = rec1["first_finish_policy"]
    # the kept policies' snapshots do not overwrite the training checkpoint (a resume reads it)
    from comfort_irl.io import read_json

    assert read_json(tmp_path / "whole.json")["format"] == "comfort_irl.ddpg_checkpoint/1"
    assert read_json(tmp_path / "whole_selected_first.json")["evaluation"] == 1
    assert all(torch.equal(a, b) for a, b in zip(first.actor.state_dict().values(), kept.actor.state_dict().values()))


def test_the_oracle_is_left_out_on_an_scr_simulator():
    """An SCR server sends no physical a_y: the controls (and the grid) drop the oracle there."""
    from comfort_irl.pipeline.controls import ControlsConfig, on_simulator

    ctl = ControlsConfig(rewards=("learned", "kai", "oracle"))
    assert on_simulator(ctl, EnvConfig()).rewards == ("learned", "kai", "oracle")
    assert on_simulator(ctl, EnvConfig(simulator="scr://127.0.0.1:3001")).rewards == ("learned", "kai")
