"""Trajectory generation, Minari round trips and the loader's checks (toy env stand-in)."""

from __future__ import annotations

import csv
import math
import os
import shutil
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from comfort_irl.config import ConfigError, from_dict
from comfort_irl.data.generate import GenerateConfig, find_expert_models, generate_trajectories
from comfort_irl.rollout.comfort import ComfortConfig
from comfort_irl.data.loader import DatasetError, load_irl_arrays, read_trajectories
from comfort_irl.data.minari_io import dataset_id, minari_datasets_path, write_datasets
from comfort_irl.rollout import rollout_course

from toy_data_env import ToyVectorEnv, lane_keeper

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import actor_pre_error, gamma, tanh_diff_bound  # noqa: E402


def _generate(run, policies, M=2, seed=0, track="toy", comfort=ComfortConfig(), **kw):
    cfg = GenerateConfig(episodes_per_model=M, seed=seed, **kw)
    env = ToyVectorEnv(len(policies) * M)
    return generate_trajectories(run, cfg, env, comfort=comfort, progress=False, policies=policies, track=track)


def test_generate_outputs_and_totals(tmp_path, toy_policies):
    s = _generate(tmp_path, toy_policies, M=2)
    # 2 models x 2 episodes per class, every toy episode is 40 steps unless it leaves the road.
    assert s["episodes"] == {"expert": 4, "baseline": 4}
    assert s["totals"]["transitions"] == s["transitions"] and "premise" in s["totals"]
    arrays = load_irl_arrays(tmp_path)
    assert s["transitions"] == {"expert": arrays.num_expert, "baseline": arrays.num_baseline}
    with open(tmp_path / "datasets" / "trajectories.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 8
    assert sum(int(r["steps"]) for r in rows if r["class"] == "expert") == s["transitions"]["expert"]
    # The comfort flag follows the row's own numbers (success and max |a_y| < 0.3 g).
    for r in rows:
        want = r["success"] == "True" and float(r["max_abs_lat_acc_g"]) < 0.3
        assert (r["comfort_satisfied"] == "True") == want
    assert s["premise"]["expert_satisfy_rate"] == s["comfort_satisfied_rate"]["expert"]
    assert math.isclose(s["premise"]["baseline_violate_rate"], 1 - s["comfort_satisfied_rate"]["baseline"])
    # Baseline noise 0.2 gives |a_y| up to 0.4 g more than expert noise: every baseline run violates.
    assert s["comfort_satisfied_rate"]["baseline"] == 0.0
    for rel in s["outputs"]:
        assert (tmp_path / rel).exists(), rel
    assert {p.split("/")[-1] for p in s["figures"]} == {
        "fig5_expert_example.png", "fig6_baseline_example.png", "trajectories_overlay.png"}
    # Minari itself loads both datasets from the run directory.
    import minari
    before = os.environ.get("MINARI_DATASETS_PATH")
    with minari_datasets_path(tmp_path / "datasets"):
        ds = minari.load_dataset("comfort-irl/toy/expert-v0")
        assert ds.total_episodes == 4 and ds.total_steps == s["transitions"]["expert"]
    assert os.environ.get("MINARI_DATASETS_PATH") == before


def test_generation_is_reproducible(tmp_path, toy_policies):
    _generate(tmp_path / "a", toy_policies, seed=7)
    _generate(tmp_path / "b", toy_policies, seed=7)
    _generate(tmp_path / "c", toy_policies, seed=8)
    a, b, c = (load_irl_arrays(tmp_path / x) for x in "abc")
    for name in ("expert_s", "expert_s_next", "baseline_s", "baseline_s_next", "labels", "expert_episode"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.baseline_s.shape != c.baseline_s.shape or not np.array_equal(a.baseline_s, c.baseline_s)


def test_rerun_replaces_cleanly(tmp_path, toy_policies):
    _generate(tmp_path, toy_policies, M=3)
    _generate(tmp_path, toy_policies, M=1)
    arrays = load_irl_arrays(tmp_path)
    assert sorted(set(arrays.expert_episode.tolist())) == [0, 1]
    assert not [p for p in (tmp_path / "datasets").iterdir() if p.name.startswith(".")]


def _toy_trajs(w, n=4, seed=0, dist="uniform"):
    env = ToyVectorEnv(n)
    return rollout_course(lane_keeper(0.5), env, num_cars=n, seed=seed, steer_noise=w,
                          noise_distribution=dist, meta={"id": "toy"})


def test_write_then_read_gives_the_same_arrays(tmp_path):
    exp, base = _toy_trajs(0.01), _toy_trajs(0.2, n=3, seed=1)
    write_datasets(tmp_path, {"expert": [(t, "m0", 0) for t in exp], "baseline": [(t, "m0", 0) for t in base]},
                   track="toy", models=["m0"])
    for cls, orig in (("expert", exp), ("baseline", base)):
        back = read_trajectories(tmp_path, cls)
        assert len(back) == len(orig)
        for t, u in zip(orig, back):
            for f in ("observations", "actions_policy", "actions", "rewards", "terminated", "truncated",
                      "dist_raced", "lat_acc_g", "lat_acc_proxy_g"):
                np.testing.assert_array_equal(getattr(t, f), getattr(u, f), err_msg=f)
                assert getattr(t, f).dtype == getattr(u, f).dtype, f
            assert t.success == u.success and t.meta == u.meta
    arrays = load_irl_arrays(tmp_path)
    np.testing.assert_array_equal(arrays.expert_s, np.concatenate([t.observations[:-1] for t in exp]))
    np.testing.assert_array_equal(arrays.baseline_s_next, np.concatenate([t.observations[1:] for t in base]))
    assert arrays.labels.tolist() == [1] * arrays.num_expert + [-1] * arrays.num_baseline


@pytest.mark.parametrize("w", [0.01, 0.2])
def test_applied_noise_bounds_and_spread(tmp_path, toy_policies, w):
    _generate(tmp_path, toy_policies, M=4, expert_noise=w, baseline_noise=w)
    for cls in ("expert", "baseline"):
        trajs = read_trajectories(tmp_path, cls)
        a = np.concatenate([t.actions for t in trajs]).ravel().astype(np.float64)
        p = np.concatenate([t.actions_policy for t in trajs]).ravel().astype(np.float64)
        noise = (a - p)[np.abs(a) < 1.0]  # unclipped steps
        assert noise.size > 200
        assert np.all(np.abs(noise) <= w * (1 + 1e-5))
        # U(-w, w) has standard deviation w/sqrt(3).
        # tol: statistics: the sample std of N draws of U(−w, w) has a relative standard error
        # sqrt((μ4/σ⁴ − 1)/4N) = sqrt(0.2/N): 2.5 % for the N = 320 here; 0.12 is ~5 of it
        assert np.std(noise) == pytest.approx(w / math.sqrt(3), rel=0.12)
        assert abs(np.mean(noise)) < 0.15 * w
        assert all(t.meta["steer_noise"] == w for t in trajs)


def test_gaussian_noise_spread(tmp_path, toy_policies):
    _generate(tmp_path, toy_policies, M=4, baseline_noise=0.05, noise_distribution="gaussian")
    trajs = read_trajectories(tmp_path, "baseline")
    noise = np.concatenate([(t.actions - t.actions_policy).ravel() for t in trajs])
    # tol: statistics: the std of N = 320 normal draws has a relative standard error 1/sqrt(2N) = 4 %: 3 of it
    assert np.std(noise) == pytest.approx(0.05, rel=0.12)


def test_baseline_noise_with_a_correlation_time_is_recorded(tmp_path, toy_policies):
    """baseline_noise_process="hold" holds each baseline draw round(T/dt) = 10 control steps; the
    expert noise stays white; the table, the CSV, the sidecar and the meta name process and T."""
    import json
    from types import SimpleNamespace

    cfg = GenerateConfig(episodes_per_model=2, figures=False, baseline_noise_process="hold", baseline_noise_time_s=0.2)
    env = ToyVectorEnv(4)
    env.cfg = SimpleNamespace(control_dt=0.02)  # the control step rollout_course reads off a built env
    s = generate_trajectories(tmp_path, cfg, env, comfort=ComfortConfig(), progress=False, policies=toy_policies, track="toy")
    for cls, want, steps in (("expert", ("white", None), 1), ("baseline", ("hold", 0.2), 10)):
        trajs = read_trajectories(tmp_path, cls)
        for t in trajs:
            assert (t.meta["noise_process"], t.meta["noise_time_s"]) == want
            noise = (t.actions - t.actions_policy).ravel().astype(np.float64)  # |a| < 1: never clipped here
            # tol: float32: the applied and the policy's steering (|x| <= 1) are stored as float32, so their
            # difference carries up to 2 half-ulps of 1 (1.2e-7) besides the noise; draws differ by far more
            changed = np.flatnonzero(np.abs(np.diff(noise)) > 1e-6) + 1
            np.testing.assert_array_equal(changed, np.arange(steps, t.num_steps, steps))
        assert [(r["noise_process"], r["noise_time_s"]) for r in s["table"] if r["class"] == cls] == [want] * 4
        side = json.loads((tmp_path / "datasets" / dataset_id(cls, "toy") / "episodes.json").read_text())
        assert [(e["noise_process"], e["noise_time_s"]) for e in side["episodes"]] == [want] * 4
    with open(tmp_path / "datasets" / "trajectories.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {(r["class"], r["noise_process"], r["noise_time_s"]) for r in rows} == {("expert", "white", ""),
                                                                                  ("baseline", "hold", "0.2")}


@pytest.fixture
def written(tmp_path, toy_policies):
    _generate(tmp_path, toy_policies, M=1, figures=False)
    return tmp_path


def _h5(run, cls):
    return run / "datasets" / dataset_id(cls, "toy") / "data" / "main_data.hdf5"


def test_missing_dataset_error(written):
    shutil.rmtree(written / "datasets" / "comfort-irl" / "toy" / "baseline-v0")
    with pytest.raises(DatasetError, match=r"dataset comfort-irl/toy/baseline-v0 \(.*/datasets/comfort-irl/toy/baseline-v0\): missing"):
        load_irl_arrays(written)
    with pytest.raises(DatasetError, match="no datasets found"):
        load_irl_arrays(written / "nowhere")


def test_truncated_dataset_error(written):
    f = _h5(written, "expert")
    data = f.read_bytes()
    f.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=r"dataset comfort-irl/toy/expert-v0.*(cannot be opened|episode 0: cannot be read)"):
        load_irl_arrays(written)


def test_wrong_shaped_observations_error(written):
    with h5py.File(_h5(written, "baseline"), "a") as h:
        obs = h["episode_1/observations"][:]
        del h["episode_1/observations"]
        h["episode_1/observations"] = obs[:, :30]
    with pytest.raises(DatasetError, match=r"comfort-irl/toy/baseline-v0, episode 1, field observations: expected shape \(T\+1, 31\)"):
        load_irl_arrays(written)


def test_length_mismatch_error(written):
    with h5py.File(_h5(written, "expert"), "a") as h:
        act = h["episode_0/actions"][:]
        del h["episode_0/actions"]
        h["episode_0/actions"] = act[:-3]
    with pytest.raises(DatasetError, match=r"episode 0, field actions: expected shape"):
        load_irl_arrays(written)


def test_non_finite_and_label_errors(written):
    with h5py.File(_h5(written, "expert"), "a") as h:
        h["episode_1/observations"][5, 25] = np.nan
    with pytest.raises(DatasetError, match=r"expert-v0, episode 1, field observations: non-finite value at step 5, sensor 25"):
        load_irl_arrays(written)
    with h5py.File(_h5(written, "expert"), "a") as h:
        h["episode_1/observations"][5, 25] = 0.0
        del h["episode_0/infos/label"]
    with pytest.raises(DatasetError, match=r"expert-v0, episode 0, field infos/label: missing"):
        load_irl_arrays(written)


def test_wrong_label_error(written):
    with h5py.File(_h5(written, "baseline"), "a") as h:
        h["episode_0/infos/label"][...] = 1
    with pytest.raises(DatasetError, match=r"baseline-v0, episode 0, field infos/label: expected -1"):
        load_irl_arrays(written)


def test_find_expert_models(tmp_path):
    with pytest.raises(FileNotFoundError, match="no accepted expert models"):
        find_expert_models(tmp_path)
    d = tmp_path / "experts"
    d.mkdir()
    for i, acc in ((0, True), (1, False), (2, None)):
        (d / f"expert_{i:02d}.safetensors").write_bytes(b"x")
        (d / f"expert_{i:02d}.json").write_text("{}" if acc is None else f'{{"accepted": {str(acc).lower()}}}')
    (d / "expert_03.json").write_text("{}")  # no weights: incomplete
    assert [p.name for p in find_expert_models(tmp_path)] == ["expert_00", "expert_02"]


def test_config_validation():
    with pytest.raises(ValueError, match="episodes_per_model"):
        GenerateConfig(episodes_per_model=0)
    with pytest.raises(ValueError, match="baseline_noise"):
        GenerateConfig(baseline_noise=-0.1)
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(GenerateConfig, {"noise": 0.1})
    with pytest.raises(ValueError, match=r"^baseline_noise_process: 'pink' is not 'white', 'hold' or 'ou'$"):
        GenerateConfig(baseline_noise_process="pink")
    for bad in (0.0, -0.5, math.nan, math.inf, True, "0.5"):
        with pytest.raises(ValueError, match=r"^baseline_noise_time_s: must be a finite number of seconds > 0, got "):
            GenerateConfig(baseline_noise_process="ou", baseline_noise_time_s=bad)
    c = GenerateConfig()
    assert (c.episodes_per_model, c.expert_noise, c.baseline_noise, c.noise_distribution) == (1, 0.01, 0.2, "uniform")
    assert (c.baseline_noise_process, c.baseline_noise_time_s) == ("white", 0.5)
    assert c.process_for("baseline") == c.process_for("expert") == ("white", None)
    ou = GenerateConfig(baseline_noise_process="ou", baseline_noise_time_s=1)
    assert (ou.process_for("baseline"), ou.process_for("expert")) == (("ou", 1.0), ("white", None))
    assert c.seed_for("expert") != c.seed_for("baseline")


def test_experts_loaded_from_run_and_routed_per_car(tmp_path):
    """Each car's recorded pre-noise action is its own model's action on its own states."""
    import torch

    from comfort_irl.agents.policy import Policy
    from comfort_irl.agents.networks import Actor
    from comfort_irl.rollout import ObsNormalizer

    for i in range(3):
        torch.manual_seed(i)
        actor = Actor(31, 1, (8,), final_init=1.0)
        Policy(actor, ObsNormalizer.identity(31), {"seed": i}).save(
            tmp_path / "experts" / f"expert_{i:02d}", extra_meta={"accepted": i != 1})
    cfg = GenerateConfig(episodes_per_model=2, figures=False)
    s = generate_trajectories(tmp_path, cfg, ToyVectorEnv(4), comfort=ComfortConfig(), progress=False, track="toy")
    assert s["models"] == ["expert_00", "expert_02"]
    for cls in ("expert", "baseline"):
        trajs = read_trajectories(tmp_path, cls)
        assert [t.meta["model"] for t in trajs] == ["expert_00", "expert_00", "expert_02", "expert_02"]
        for t in trajs:
            pol = Policy.load(tmp_path / "experts" / t.meta["model"])
            x = pol.normalizer(t.observations[:-1])
            with torch.no_grad():
                pre = pol.actor.pre(torch.from_numpy(x)).numpy().astype(np.float64)
            want = pol(t.observations[:-1])
            # tol: tests/float_bounds.py: the rollout's forwards (a batch of the env's cars) and this
            # one (the episode's rows): other GEMM shapes, each within e_p of the exact pre-activation,
            # so their tanh differ by <= 2 e_p sech² + 4 ulps each, times action_scale (one rounding)
            s = pol.actor.action_scale
            bound = s * tanh_diff_bound(pre, pre, 2 * actor_pre_error(pol.actor, x)) + gamma(1) * 2 * np.abs(want)
            err = np.abs(t.actions_policy.astype(np.float64) - want)
            assert np.all(err <= bound), (err.max(), bound[err > bound])


def test_fig5_shows_a_finished_expert_episode(tmp_path, monkeypatch):
    """The first expert episode left the track; Fig. 5 must show the second, which finished."""
    import types

    from comfort_irl.rollout import figures
    from comfort_irl.data import generate

    calls = []
    monkeypatch.setattr(figures, "plot_lateral_acceleration",
                        lambda trajs, path, **kw: calls.append((trajs, Path(path).name, kw)) or Path(path))
    monkeypatch.setattr(figures, "plot_class_overlay",  # the overlay: experts in front of the baselines' band
                        lambda front, band, path, **kw: calls.append((front + band, Path(path).name, kw)) or Path(path))
    ep = lambda ok, d: types.SimpleNamespace(success=ok, distance_m=d)  # noqa: E731
    cfg = generate.GenerateConfig()
    left, done = ep(False, 505.0), ep(True, 600.0)
    generate._figures(tmp_path, {"expert": [(left, "e0", 0), (done, "e1", 1)], "baseline": [(ep(False, 90.0), "e0", 0)]}, cfg, ComfortConfig())
    fig5 = next(c for c in calls if c[1] == "fig5_expert_example.png")
    assert fig5[0] == [done] and fig5[2]["title"] == "Expert trajectory (paper Fig. 5)"
    calls.clear()
    generate._figures(tmp_path, {"expert": [(left, "e0", 0)], "baseline": [(ep(False, 90.0), "e0", 0)]}, cfg, ComfortConfig())
    fig5 = next(c for c in calls if c[1] == "fig5_expert_example.png")
    assert fig5[0] == [left] and "no expert episode finished" in fig5[2]["title"] and "505 m" in fig5[2]["title"]


def test_dataset_ids_name_the_course(tmp_path, toy_policies):
    s = _generate(tmp_path, toy_policies, M=1, figures=False)
    assert s["datasets"] == {"expert": {"id": "comfort-irl/toy/expert-v0", "path": "datasets/comfort-irl/toy/expert-v0"},
                             "baseline": {"id": "comfort-irl/toy/baseline-v0", "path": "datasets/comfort-irl/toy/baseline-v0"}}
    with open(tmp_path / "datasets" / "trajectories.csv") as fh:
        assert {r["dataset"] for r in csv.DictReader(fh)} == {"comfort-irl/toy/expert-v0", "comfort-irl/toy/baseline-v0"}
    assert dataset_id("expert", "src/comfort_irl/sim/tracks/zcourse.toml") == "comfort-irl/zcourse/expert-v0"
    with pytest.raises(ValueError, match=r"track 'my course': the course name 'my course' in the dataset id must be"):
        dataset_id("expert", "my course")
    with pytest.raises(ValueError, match="no track to name the datasets by: pass track= or an env_config with a .track"):
        generate_trajectories(tmp_path, GenerateConfig(), ToyVectorEnv(2), comfort=ComfortConfig(), progress=False, policies=toy_policies)
    # a new course replaces the run's datasets: one course per run
    _generate(tmp_path, toy_policies, M=1, figures=False, track="other")
    assert sorted(p.name for p in (tmp_path / "datasets" / "comfort-irl").iterdir() if p.is_dir()) == ["other"]


def test_datasets_of_an_older_run_still_load(tmp_path, toy_policies):
    """Runs written before the course was in the id hold comfort-irl/expert-v0: still read."""
    import json

    _generate(tmp_path, toy_policies, M=2, figures=False)
    before = load_irl_arrays(tmp_path)
    ns = tmp_path / "datasets" / "comfort-irl"
    for cls in ("expert", "baseline"):  # the old layout, ids included
        os.replace(ns / "toy" / f"{cls}-v0", ns / f"{cls}-v0")
        meta = ns / f"{cls}-v0" / "data" / "metadata.json"
        meta.write_text(json.dumps(dict(json.loads(meta.read_text()), dataset_id=f"comfort-irl/{cls}-v0")))
    shutil.rmtree(ns / "toy")
    after = load_irl_arrays(tmp_path)
    np.testing.assert_array_equal(after.expert_s, before.expert_s)
    np.testing.assert_array_equal(after.baseline_s_next, before.baseline_s_next)
    assert len(read_trajectories(tmp_path, "baseline")) == 4
    shutil.rmtree(ns / "baseline-v0")
    with pytest.raises(DatasetError, match=r"dataset comfort-irl/baseline-v0 \(.*comfort-irl/baseline-v0\): missing"):
        load_irl_arrays(tmp_path)


def test_datasets_of_two_courses_are_an_error(written):
    ns = written / "datasets" / "comfort-irl"
    shutil.copytree(ns / "toy", ns / "other")
    with pytest.raises(DatasetError, match=r"datasets of several courses \['other', 'toy'\]; expected those of one"):
        load_irl_arrays(written)


def test_generation_summary_carries_the_comfort_measures_per_class(tmp_path, toy_policies):
    s = _generate(tmp_path, toy_policies, M=2, figures=False)
    with open(tmp_path / "datasets" / "trajectories.csv") as fh:
        rows = list(csv.DictReader(fh))
    for cls in ("expert", "baseline"):
        mine = [r for r in rows if r["class"] == cls]
        peak = [float(r["max_abs_lat_acc_g"]) for r in mine]
        rms = [float(r["rms_lat_acc_g"]) for r in mine]  # the measures are CSV columns
        m = s["measures"][cls]
        assert m["max_lat_acc_g"]["max"] == pytest.approx(max(peak)) and m["max_lat_acc_g"]["n"] == 4
        assert m["rms_lat_acc_g"]["median"] == pytest.approx(float(np.median(rms)))
        assert all(0.0 <= rr <= pp + 1e-12 for rr, pp in zip(rms, peak))  # RMS never exceeds the maximum
    # baseline noise makes every run less smooth than the experts' (the premise, by the measures)
    assert s["measures"]["baseline"]["rms_lat_acc_g"]["median"] > s["measures"]["expert"]["rms_lat_acc_g"]["median"]


def test_the_comfort_criterion_handed_to_generation_judges_the_table_and_is_recorded_as_before(tmp_path, toy_policies):
    """The table is judged by the criterion passed in; summary.json's config and the datasets'
    sidecars carry it under GenerateConfig's former field names, in their former place."""
    import json

    s = _generate(tmp_path, toy_policies, M=1, figures=False, comfort=ComfortConfig(threshold_g=0.25, measure="proxy"))
    assert {(r["comfort_threshold_g"], r["comfort_measure"]) for r in s["table"]} == {(0.25, "proxy")}
    keys = list(s["config"])
    assert (s["config"]["comfort_threshold_g"], s["config"]["comfort_measure"]) == (0.25, "proxy")
    assert keys[-3:] == ["comfort_threshold_g", "comfort_measure", "figures"]
    sidecar = next((tmp_path / "datasets").rglob("episodes.json"))
    assert json.loads(sidecar.read_text())["generation"]["generate_config"] == s["config"]
