"""Gradient analysis on reward models with known state costs."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from comfort_irl.analysis.gradients import (
    PAPER_SIGNS,
    compare_with_paper,
    gradient_table,
    plot_gradient_histograms,
    state_cost_gradients,
)
from comfort_irl.sim.observation import OBS_DIM, SENSOR_INDEX, SENSOR_NAMES


class LinearCost:
    """q̃(s) = w·s + b as a torch module with dropout, gradient by autograd (as RewardModel)."""

    def __init__(self, w):
        self.w = torch.tensor(w, dtype=torch.float64)
        self.drop = torch.nn.Dropout(0.5)
        self.drop.train()

    def eval(self):
        self.drop.eval()

    def state_cost_gradient(self, s):
        x = torch.as_tensor(np.asarray(s), dtype=torch.float64).requires_grad_(True)
        q = (self.drop(x) @ self.w + 3.0).sum()
        (g,) = torch.autograd.grad(q, x)
        return g


def _paper_like_w():
    w = np.zeros(OBS_DIM)
    for name, sign in PAPER_SIGNS.items():
        w[SENSOR_INDEX[name]] = 0.5 * sign
    w[SENSOR_INDEX["track15"]] = +0.25  # disagrees with the paper (read negative)
    w[SENSOR_INDEX["speedZ"]] = 0.0  # no majority sign: "mixed"
    w[SENSOR_INDEX["rpm"]] = -2.0
    return w


def _states(n=64):
    # column i alternates ±(i+1): mean 0, standard deviation exactly i+1
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    return sign[:, None] * (np.arange(OBS_DIM) + 1.0)[None, :]


def test_linear_cost_gives_its_weights():
    w = _paper_like_w()
    res = state_cost_gradients(LinearCost(w), _states(), batch=10)  # batches of 10 exercise the split
    g = res["gradients"]
    assert g.shape == (64, OBS_DIM)
    np.testing.assert_allclose(g, np.broadcast_to(w, g.shape))  # eval(): dropout off, exact weights
    rows = {r["sensor"]: r for r in res["table"]}
    for i, name in enumerate(SENSOR_NAMES):
        r = rows[name]
        assert r["mean"] == pytest.approx(w[i]) and r["median"] == pytest.approx(w[i])
        assert r["share_positive"] == (1.0 if w[i] > 0 else 0.0)
        assert r["state_std"] == pytest.approx(i + 1)
        assert r["mean_abs_times_std"] == pytest.approx(abs(w[i]) * (i + 1))
    # Ranked by |w_i| * std(s_i): track19 (index 24) 0.5*25 beats rpm 2*3.
    ranked = [r["sensor"] for r in res["table"]]
    assert ranked[0] == "track19" and rows["track19"]["rank"] == 1
    assert [r["rank"] for r in res["table"]] == list(range(1, OBS_DIM + 1))
    cmp = res["paper_comparison"]
    assert cmp["num_compared"] == 12
    assert sorted(cmp["disagree"]) == ["speedZ", "track15"]
    assert cmp["num_agree"] == 10
    assert {r["sensor"]: r["observed_sign"] for r in cmp["sensors"]}["speedZ"] == "mixed"
    assert "differs on speedZ, track15" in cmp["summary"]


def test_quadratic_cost_median_and_share():
    # q̃ = sum_i c_i s_i^2  =>  dq̃/ds_i = 2 c_i s_i; with s_i in {1, 2, 3, -4}: median 2c*1.5.
    c = np.linspace(-1, 1, OBS_DIM)
    s = np.repeat(np.array([1.0, 2.0, 3.0, -4.0])[:, None], OBS_DIM, axis=1)
    grads = 2 * c[None, :] * s
    rows = {r["sensor"]: r for r in gradient_table(grads, rank_by="mean_abs")}
    r = rows["track12"]
    ci = c[SENSOR_INDEX["track12"]]
    assert ci > 0
    assert r["median"] == pytest.approx(2 * ci * 1.5)
    assert r["mean"] == pytest.approx(2 * ci * 0.5)
    assert r["share_positive"] == 0.75 and r["share_negative"] == 0.25
    assert (rows["angle"]["rank"], rows["z"]["rank"]) == (1, 2)  # |c| = 1 at both ends; ties by index


def test_bad_shapes():
    with pytest.raises(ValueError, match=r"states: expected shape \(N, K·31\)"):
        state_cost_gradients(LinearCost(np.zeros(OBS_DIM)), np.zeros((4, 30)))

    class Wrong:
        def state_cost_gradient(self, s):
            return np.zeros((len(s), 3))

    with pytest.raises(ValueError, match="state_cost_gradient: expected shape"):
        state_cost_gradients(Wrong(), np.zeros((4, OBS_DIM)))
    with pytest.raises(ValueError, match="rank_by"):
        gradient_table(np.zeros((2, OBS_DIM)), rank_by="nope")


def test_histogram_figure(tmp_path):
    rng = np.random.default_rng(0)
    g = rng.normal(size=(500, OBS_DIM))
    g[:, 1] = 0.0  # a constant column must not break the bins
    out = plot_gradient_histograms(g, tmp_path / "fig8.png")
    with Image.open(out) as im:
        assert im.size[0] > 600 and im.size[1] > 400
    assert compare_with_paper(gradient_table(g))["num_compared"] == 12
