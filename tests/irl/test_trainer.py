"""LogReg-IRL trainer: the known-solution LMDP test, determinism, input and config checks."""

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.config import ConfigError, from_dict, to_dict
from comfort_irl.rollout import ObsNormalizer
from comfort_irl.irl import IRLConfig, train_logreg_irl
from lmdp import make_lmdp, optimal_dynamics, sample_pairs, solve_lmdp, stationary

sys.path.insert(0, str(Path(__file__).parents[1]))
from float_bounds import LIBM_ULPS, U32, U64, gamma  # noqa: E402

K, GAMMA = 8, 0.9
N_EXPERT, N_BASELINE = 20_000, 30_000  # unequal on purpose: ln(N̄/N*) = 0.405

TABULAR = IRLConfig(
    hidden=(), dropout_in=0.0, dropout_hidden=0.0, l2=0.0, lr=0.05, batch_size=4096,
    max_epochs=200, patience=10, gamma=GAMMA, terminal_pricing="none",
)


@pytest.fixture(scope="module")
def lmdp_run():
    q, P_bar = make_lmdp(K, seed=0)
    V = solve_lmdp(q, P_bar, GAMMA)
    P_star = optimal_dynamics(P_bar, V, GAMMA)
    pi_star, pi_bar = stationary(P_star), stationary(P_bar)
    rng = np.random.default_rng(1)
    se, se1 = sample_pairs(P_star, pi_star, N_EXPERT, rng)
    sb, sb1 = sample_pairs(P_bar, pi_bar, N_BASELINE, rng)
    eye = np.eye(K, dtype=np.float32)
    model, hist = train_logreg_irl(eye[se], eye[se1], eye[sb], eye[sb1], TABULAR, progress=False)
    return dict(q=q, V=V, P_bar=P_bar, P_star=P_star, pi_star=pi_star, pi_bar=pi_bar, model=model, hist=hist, eye=eye)


def test_lmdp_solution_is_consistent():
    q, P_bar = make_lmdp(K, seed=0)
    V = solve_lmdp(q, P_bar, GAMMA)
    # eq. 12 holds, and eq. 15's conditional part: ln p*/p̄ = −q(s) − γV(s′) + V(s)
    # tol: V is a fixed point up to solve_lmdp's stop (|ΔV| < 1e-13, so |T V − V| <= γ 1e-13 for the
    # contraction T) and float64 rounding: T and each check take 2 exp/log (2 LIBM_ULPS each) and
    # an 8-term sum (8) and a few products (4), twice, each rounding worth up to 1 + max V of V
    # (exp's error follows its argument, log's its value); the relative residual of eq. 12 is that
    # of V; eq. 15's right side rounds 3 more times on its <= q + γV + V
    resid = GAMMA * 1e-13 + 2 * gamma(2 * (2 * 2 * LIBM_ULPS + 8 + 4), U64) * (1 + V.max())
    assert np.allclose(np.exp(-V), np.exp(-q) * (P_bar @ np.exp(-GAMMA * V)), rtol=resid, atol=0)  # tol: above
    P_star = optimal_dynamics(P_bar, V, GAMMA)
    s, s1 = np.nonzero(P_bar)
    rhs = -q[s] - GAMMA * V[s1] + V[s]
    assert np.allclose(np.log(P_star[s, s1] / P_bar[s, s1]), rhs, rtol=0,  # tol: above
                       atol=resid + gamma(3, U64) * (q.max() + (1 + GAMMA) * V.max()))  # tol: above


def test_recovers_state_cost_up_to_a_constant(lmdp_run):
    r = lmdp_run
    q_hat = r["model"].state_cost(r["eye"])
    assert np.corrcoef(q_hat, r["q"])[0, 1] >= 0.95
    V_hat = r["model"].state_value(r["eye"])
    assert np.corrcoef(V_hat, r["V"])[0, 1] >= 0.95


def test_density_ratio_is_the_per_class_mean_optimum(lmdp_run):
    """F ≈ ln p*(s)/p̄(s) (the eq. 21 optimum); eq. 20's ln p*/p̄ − ln(N̄/N*) matches it up to
    that constant, which we check as a correlation and as a level."""
    r = lmdp_run
    F = r["model"].density_ratio(r["eye"])
    log_ratio = np.log(r["pi_star"] / r["pi_bar"])
    eq20 = log_ratio - np.log(N_BASELINE / N_EXPERT)
    assert np.corrcoef(F, eq20)[0, 1] >= 0.95
    assert np.max(np.abs(F - log_ratio)) < 0.15  # sampling noise of ~2-6k samples per state
    assert abs(np.mean(F - log_ratio)) < 0.05 < 0.3 < abs(np.mean(F - eq20))


def test_shaped_reward_is_the_controlled_log_ratio(lmdp_run):
    """r(s, s′) = −(q + γV′ − V) = ln p*(s′|s)/p̄(s′|s), invariant to the constant: so r itself
    (level included) is identified."""
    r = lmdp_run
    s, s1 = np.nonzero(r["P_bar"])
    got = r["model"].shaped_reward(r["eye"][s], r["eye"][s1])
    want = np.log(r["P_star"][s, s1] / r["P_bar"][s, s1])
    assert np.corrcoef(got, want)[0, 1] >= 0.95
    assert np.mean(np.abs(got - want)) < 0.1


def test_history_records_both_stages(lmdp_run):
    h = lmdp_run["hist"]
    for stage in ("density_ratio", "state_cost_value"):
        st = h[stage]
        assert len(st["train_loss"]) == len(st["val_loss"]) == st["epochs_run"] >= st["best_epoch"] >= 1
        assert st["best_val_loss"] == st["val_loss"][st["best_epoch"] - 1]
        assert st["best_val_loss"] <= min(st["val_loss"]) + TABULAR.min_delta
        assert st["wall_s"] > 0 and st["samples_per_s"] > 0
    assert h["data"]["n_expert"] == N_EXPERT and h["data"]["n_val_baseline"] == 3000
    assert h["data"]["ln_nbar_over_nstar"] == pytest.approx(np.log(1.5))
    # the transition classifier adds information beyond the state classifier
    assert h["state_cost_value"]["best_val_loss"] < h["density_ratio"]["best_val_loss"]


def small_data(n=600, d=5, seed=0):
    rng = np.random.default_rng(seed)
    es = rng.normal(0, 1, (n, d))
    bs = rng.normal(0.5, 1.5, (n + 100, d))
    return es, es + rng.normal(0, 0.1, es.shape), bs, bs + rng.normal(0, 0.3, bs.shape)


QUICK = IRLConfig(hidden=(8, 4), batch_size=256, max_epochs=3, patience=2)


def test_seeded_runs_are_identical_and_seeds_matter():
    data = small_data()
    m1, h1 = train_logreg_irl(*data, QUICK, progress=False)
    m2, h2 = train_logreg_irl(*data, QUICK, progress=False)
    m3, _ = train_logreg_irl(*data, dataclasses.replace(QUICK, seed=1), progress=False)
    x = data[0][:50]
    assert np.array_equal(m1.state_cost(x), m2.state_cost(x))
    assert np.array_equal(m1.density_ratio(x), m2.density_ratio(x))
    assert h1["density_ratio"]["val_loss"] == h2["density_ratio"]["val_loss"]
    assert not np.array_equal(m1.state_cost(x), m3.state_cost(x))


def test_group_split_holds_out_whole_episodes():
    data = small_data()
    ge = np.repeat(np.arange(6), 100)
    gb = np.repeat(np.arange(7), 100)
    _, h = train_logreg_irl(*data, QUICK, progress=False, expert_groups=ge, baseline_groups=gb)
    assert h["data"]["split"] == "groups"
    assert h["data"]["n_val_expert"] % 100 == 0 and h["data"]["n_val_baseline"] % 100 == 0
    with pytest.raises(ValueError, match="expert_groups has 5 entries"):
        train_logreg_irl(*data, QUICK, progress=False, expert_groups=ge[:5])


def test_input_errors_name_the_array():
    es, es1, bs, bs1 = small_data()
    with pytest.raises(ValueError, match=r"baseline states have 4 features, expert states have 5"):
        train_logreg_irl(es, es1, bs[:, :4], bs1[:, :4], QUICK, progress=False)
    with pytest.raises(ValueError, match=r"expert_s_next has shape"):
        train_logreg_irl(es, es1[:-1], bs, bs1, QUICK, progress=False)
    bad = bs1.copy()
    bad[7, 2] = np.nan
    with pytest.raises(ValueError, match=r"baseline_s_next\[7, 2\] = nan is not finite"):
        train_logreg_irl(es, es1, bs, bad, QUICK, progress=False)


def test_config_validation_and_round_trip():
    cfg = from_dict(IRLConfig, {"hidden": [24, 12, 6], "lr": 1, "success_quantile": None}, source="test")
    assert cfg.hidden == (24, 12, 6) and cfg.lr == 1.0 and cfg.success_quantile is None
    assert from_dict(IRLConfig, to_dict(cfg)) == cfg
    assert IRLConfig().gamma == 0.99
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(IRLConfig, {"learning_rate": 1e-3})
    with pytest.raises(ConfigError, match="gamma"):
        from_dict(IRLConfig, {"gamma": 1.0})
    with pytest.raises(ConfigError, match="dropout_hidden"):
        from_dict(IRLConfig, {"dropout_hidden": 1.0})
    with pytest.raises(ConfigError, match=r"terminal_pricing: 'end' is not one of \['absorbing', 'offset', 'none'\]"):
        from_dict(IRLConfig, {"terminal_pricing": "end"})


def test_fit_rule_guards_constant_features():
    x = np.column_stack([np.full(100, 3.0), np.linspace(0, 1, 100), np.full(100, 0.25)])
    norm = ObsNormalizer.fit(x)
    assert norm.kind == "fit" and norm.offset.tolist() == pytest.approx([3.0, 0.5, 0.25])
    # constant features get scale max(1, |mean|), the others their std
    assert norm.scale.tolist() == pytest.approx([3.0, x[:, 1].std(), 1.0])
    assert abs(norm(np.array([[2.0, 0.5, 0.25]]))[0, 0]) < 1.0  # an unseen gear stays O(1)
    with pytest.raises(ValueError, match=r"expected \(N >= 2, D\) states, got \(1, 3\)"):
        ObsNormalizer.fit(x[:1])


def test_irl_stage_fits_its_normaliser_with_that_rule():
    # "fit" standardises on the pooled training states of both classes with ObsNormalizer.fit
    rng = np.random.default_rng(0)
    e, b = rng.normal(0, 1, (40, 3)), rng.normal(1, 2, (40, 3))
    e[:, 2] = b[:, 2] = 3.0  # a constant feature
    cfg = IRLConfig(hidden=(), max_epochs=1, normalizer="fit")
    model, hist = train_logreg_irl(e, e, b, b, cfg, progress=False)
    assert hist["data"]["n_train_expert"] == hist["data"]["n_train_baseline"] == 36
    assert model.normalizer.kind == "fit" and model.normalizer.scale[2] == 3.0 and model.normalizer.offset[2] == 3.0
    # the other scales are the std of both classes pooled (36 + 36 of the 80 rows), not of one class
    # tol: statistics: the 8 held-out rows move the std by about (8/80)·sqrt(2/7)/2 = 2.7 % (1 σ;
    # -2.0 % for these seeded rows); one class's own std is >= 20 % off the pooled one here
    assert model.normalizer.scale[:2] == pytest.approx(np.concatenate([e, b])[:, :2].std(0), rel=0.05)


def test_paper_mlp_without_dropout_also_recovers_the_cost():
    """The paper's 24-12-6 SELU MLP (dropout off: on one-hot states dropping the hot input
    erases the state) recovers q up to a constant too."""
    q, P_bar = make_lmdp(K, seed=0)
    V = solve_lmdp(q, P_bar, GAMMA)
    P_star = optimal_dynamics(P_bar, V, GAMMA)
    rng = np.random.default_rng(2)
    se, se1 = sample_pairs(P_star, stationary(P_star), N_EXPERT, rng)
    sb, sb1 = sample_pairs(P_bar, stationary(P_bar), N_BASELINE, rng)
    eye = np.eye(K, dtype=np.float32)
    cfg = IRLConfig(dropout_in=0.0, dropout_hidden=0.0, l2=0.0, gamma=GAMMA, max_epochs=100, patience=10)
    model, _ = train_logreg_irl(eye[se], eye[se1], eye[sb], eye[sb1], cfg, progress=False)
    assert np.corrcoef(model.state_cost(eye), q)[0, 1] >= 0.95


def test_history_and_model_are_json_artifacts(tmp_path):
    from comfort_irl.io import read_json, write_json
    from comfort_irl.irl import RewardModel

    data = small_data()
    model, hist = train_logreg_irl(*data, QUICK, progress=False)
    write_json(tmp_path / "history.json", hist)
    back = read_json(tmp_path / "history.json")
    assert back["density_ratio"]["val_loss"] == hist["density_ratio"]["val_loss"]
    assert back["terminal"]["mode"] == QUICK.terminal_pricing == "offset"  # the measured default
    model.save(tmp_path / "rm")
    loaded = RewardModel.load(tmp_path / "rm", expected_obs_dim=5, expected_normalizer=model.normalizer)
    assert loaded.meta["training_data"]["n_expert"] == 600 and loaded.meta["config"]["gamma"] == 0.99
    # terminal pricing from the data: the failure step is priced at the baseline 1 % quantile
    # tol: the same two neighbouring float32 order statistics a, b, interpolated a + f (b − a) by
    # np.quantile in float32 (a scalar q) and in float64 (a list of q): 3 float32 roundings on
    # <= |b − a| + |value| <= 3 |value| for a, b of one sign; float64 JSON both ways is exact
    assert loaded.terminal.failure_step_reward == pytest.approx(hist["reward_stats"]["baseline"]["q01"], rel=gamma(9, U32))
    s, s1 = data[2][:20], data[3][:20]
    assert np.array_equal(loaded.transition_reward(s, s1, np.ones(20, bool)), model.transition_reward(s, s1, np.ones(20, bool)))
