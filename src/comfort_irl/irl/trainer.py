"""LogReg-IRL training on arrays of (s, s′) pairs (paper §II-B, §III-A).

Two stages, each minibatch Adam with early stopping on a held-out split:

1. The density-ratio network F on expert vs baseline STATES with the eq. 21 loss.
2. The state-cost q̃ and state-value Ṽ networks on expert vs baseline TRANSITIONS with the
   eq. 23 logit in the eq. 21 loss form, with F held FIXED (eval mode, its outputs computed
   once). This order is our reading of the paper: eq. 22 is built on the F already estimated
   and Fig. 1 is not in the text. Joint training is not offered: it was not measured to help.

Nothing here knows about driving: the state dimension comes from the arrays.

q̃ and Ṽ start with zero output weights (``zero_init_output``), so the eq. 23 classifier starts
exactly as F's and the second stage can only add what the transitions tell beyond the states;
measured on the benchmark data, random output weights left it on a plateau that early stopping
mistook for convergence (held-out loss 0.552 vs 0.447).

Minibatches keep the per-class means of eq. 21 unbiased: each epoch both classes are shuffled
separately and cut into the same number of batches, so batch k holds ≈ N*/M expert and ≈ N̄/M
baseline samples and its loss averages each class over its own rows.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from ..rollout.normalization import ObsNormalizer
from ..config import config_hash, field, to_dict
from .losses import density_ratio_loss, l2_penalty, transition_logit, transition_loss
from .networks import PAPER_HIDDEN, architecture, build_networks
from .reward_model import DEFAULT_TERMINAL_PRICING, RewardModel, TerminalMode, TerminalPricing

__all__ = ["IRLConfig", "train_logreg_irl", "DDPG_DEFAULT_GAMMA"]

DDPG_DEFAULT_GAMMA = 0.99  # the DDPG stage's default discount; the paper does not print γ


@dataclasses.dataclass(frozen=True)
class IRLConfig:
    """Configuration of LogReg-IRL training. Defaults are the paper's settings where it gives
    them (architecture, activation, dropout) and measured choices elsewhere."""

    hidden: tuple[int, ...] = field(PAPER_HIDDEN, "hidden layer widths of F, q̃ and Ṽ (paper §IV-C: 24, 12, 6); [] = linear")
    dropout_in: float = field(0.2, "dropout rate on the network input (paper §IV-C: 20 %)")
    dropout_hidden: float = field(0.5, "dropout rate after each hidden layer (paper §IV-C: 50 %)")
    l2: float = field(1e-4, "λ of eq. 21's (λ/2)‖w‖² on weight matrices, both stages (not printed in the paper)")
    lr: float = field(1e-2, "Adam learning rate, both stages (docs/decisions.md)")
    batch_size: int = field(4096, "samples (expert + baseline) per minibatch (docs/decisions.md)")
    max_epochs: int = field(60, "upper bound on epochs per stage")
    patience: int = field(4, "early stopping: epochs without held-out improvement > min_delta before stopping")
    min_delta: float = field(1e-4, "early stopping: smallest held-out loss decrease that counts as improvement")
    val_fraction: float = field(0.1, "held-out fraction of each class (by episode when groups are given)")
    gamma: float = field(DDPG_DEFAULT_GAMMA, "discount γ of eqs. 22-24; default = the DDPG stage's default discount 0.99 (paper does not print γ)")
    seed: int = field(0, "seed of initialisation, dropout, shuffling and the held-out split")
    torch_threads: int = field(1, "torch.set_num_threads during training (0 = leave as is)")
    zero_init_output: bool = field(
        True, "start q̃ and Ṽ with zero output weights, so the eq. 23 classifier starts as F's"
    )
    normalizer: Literal["fit", "torcs", "identity"] = field(
        "fit", "input normalisation: 'fit' standardises on the training states, 'torcs' fixed 31-sensor scales"
    )
    terminal_pricing: TerminalMode = field(
        DEFAULT_TERMINAL_PRICING, "how transition_reward prices episode ends (irl/reward_model.py): absorbing failure state, "
                  "offset, or none (docs/decisions.md)"
    )
    failure_quantile: float = field(0.01, "quantile of baseline shaped rewards that prices each step of the absorbing failure state")
    success_quantile: float | None = field(0.5, "quantile of expert shaped rewards that prices each step after a finished course; None = no tail")

    def __post_init__(self) -> None:
        def bad(name: str, want: str) -> None:
            raise ValueError(f"IRLConfig.{name}: {getattr(self, name)!r} — expected {want}")

        if any(int(h) < 1 for h in self.hidden):
            bad("hidden", "positive widths")
        for name in ("dropout_in", "dropout_hidden"):
            if not 0.0 <= getattr(self, name) < 1.0:
                bad(name, "a rate in [0, 1)")
        if self.l2 < 0:
            bad("l2", ">= 0")
        if not self.lr > 0:
            bad("lr", "> 0")
        if self.batch_size < 2:
            bad("batch_size", ">= 2")
        if self.max_epochs < 1:
            bad("max_epochs", ">= 1")
        if self.patience < 1:
            bad("patience", ">= 1")
        if self.min_delta < 0:
            bad("min_delta", ">= 0")
        if not 0.0 < self.val_fraction < 0.5:
            bad("val_fraction", "a fraction in (0, 0.5)")
        if not 0.0 < self.gamma < 1.0:
            bad("gamma", "a discount in (0, 1)")
        if self.torch_threads < 0:
            bad("torch_threads", ">= 0")
        if not 0.0 <= self.failure_quantile <= 1.0:
            bad("failure_quantile", "a quantile in [0, 1]")
        if self.success_quantile is not None and not 0.0 <= self.success_quantile <= 1.0:
            bad("success_quantile", "a quantile in [0, 1] or None")


# ---------------------------------------------------------------------------- data checks
def _check_pairs(name: str, s: np.ndarray, s_next: np.ndarray, dim: int | None) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(s)
    s_next = np.asarray(s_next)
    if s.ndim != 2:
        raise ValueError(f"train_logreg_irl: {name}_s must be (N, D), got shape {s.shape}")
    if s_next.shape != s.shape:
        raise ValueError(f"train_logreg_irl: {name}_s_next has shape {s_next.shape}, {name}_s has {s.shape}")
    if dim is not None and s.shape[1] != dim:
        raise ValueError(f"train_logreg_irl: {name} states have {s.shape[1]} features, expert states have {dim}")
    for arr, label in ((s, f"{name}_s"), (s_next, f"{name}_s_next")):
        if not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"train_logreg_irl: {label} must be numeric, got dtype {arr.dtype}")
        finite = np.isfinite(arr)
        if not finite.all():
            i, j = np.argwhere(~finite)[0]
            raise ValueError(f"train_logreg_irl: {label}[{i}, {j}] = {arr[i, j]} is not finite")
    return s, s_next


def _split(n: int, groups: np.ndarray | None, frac: float, rng: np.random.Generator, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(train indices, held-out indices); by whole groups (episodes) when given."""
    if groups is None:
        perm = rng.permutation(n)
        n_val = max(1, int(round(frac * n)))
        if n - n_val < 1:
            raise ValueError(f"train_logreg_irl: {name} has {n} samples, too few for a held-out split")
        return np.sort(perm[n_val:]), np.sort(perm[:n_val])
    groups = np.asarray(groups).reshape(-1)
    if groups.shape[0] != n:
        raise ValueError(f"train_logreg_irl: {name}_groups has {groups.shape[0]} entries for {n} samples")
    uniq = rng.permutation(np.unique(groups))
    if uniq.shape[0] < 2:
        raise ValueError(f"train_logreg_irl: {name}_groups has one group; a held-out split by group needs >= 2")
    counts = {g: c for g, c in zip(*np.unique(groups, return_counts=True))}
    chosen, total = [], 0
    for g in uniq:
        if total >= frac * n:
            break
        chosen.append(g)
        total += counts[g]
    if len(chosen) == uniq.shape[0]:
        chosen = chosen[:-1]
    val = np.isin(groups, chosen)
    return np.flatnonzero(~val), np.flatnonzero(val)


# ---------------------------------------------------------------------------- training
def _batches(n_e: int, n_b: int, batch_size: int) -> int:
    return max(1, math.ceil((n_e + n_b) / batch_size))


def _train_stage(
    desc: str,
    nets: list[nn.Module],
    loss_fn,
    train_e: tuple[torch.Tensor, ...],
    train_b: tuple[torch.Tensor, ...],
    val_e: tuple[torch.Tensor, ...],
    val_b: tuple[torch.Tensor, ...],
    cfg: IRLConfig,
    gen: torch.Generator,
    progress: bool,
) -> dict[str, Any]:
    """Minibatch Adam on ``loss_fn(e_batch, b_batch)`` (data term) + L2, early stopping on the
    held-out data term; restores the best weights. Returns the stage's history."""
    params = [p for net in nets for p in net.parameters()]
    # fused: one kernel per step, whose √v is the CPU's exact square root; foreach's torch.sqrt goes
    # through MKL's vector math, which rounds differently on Intel and AMD (docs/decisions.md)
    opt = torch.optim.Adam(params, lr=cfg.lr, fused=True)
    n_e, n_b = train_e[0].shape[0], train_b[0].shape[0]
    m = _batches(n_e, n_b, cfg.batch_size)
    cut_e = [round(k * n_e / m) for k in range(m + 1)]
    cut_b = [round(k * n_b / m) for k in range(m + 1)]
    hist: dict[str, Any] = {"train_loss": [], "train_l2": [], "val_loss": [], "epoch_s": []}
    best, best_epoch, best_state = math.inf, 0, None
    t0, c0 = time.perf_counter(), time.process_time()
    bar = None
    if progress:
        from ..progress import Progress

        bar = Progress(cfg.max_epochs, desc, "epoch", leave=False, early_stop=True)
    epoch = 0
    for epoch in range(1, cfg.max_epochs + 1):
        te = time.perf_counter()
        for net in nets:
            net.train()
        pe = torch.randperm(n_e, generator=gen)
        pb = torch.randperm(n_b, generator=gen)
        se = tuple(t[pe] for t in train_e)
        sb = tuple(t[pb] for t in train_b)
        tot, tot_l2 = 0.0, 0.0
        for k in range(m):
            eb = tuple(t[cut_e[k] : cut_e[k + 1]] for t in se)
            bb = tuple(t[cut_b[k] : cut_b[k + 1]] for t in sb)
            if eb[0].shape[0] == 0 or bb[0].shape[0] == 0:
                continue
            data = loss_fn(eb, bb)
            reg = l2_penalty(nets, cfg.l2) if cfg.l2 > 0 else torch.zeros(())
            opt.zero_grad(set_to_none=True)
            (data + reg).backward()
            opt.step()
            tot += float(data.detach())
            tot_l2 += float(reg.detach())
        for net in nets:
            net.eval()
        with torch.no_grad():
            val = float(loss_fn(val_e, val_b))
        hist["train_loss"].append(tot / m)
        hist["train_l2"].append(tot_l2 / m)
        hist["val_loss"].append(val)
        hist["epoch_s"].append(time.perf_counter() - te)
        if val < best - cfg.min_delta:
            best, best_epoch = val, epoch
            best_state = [copy.deepcopy(net.state_dict()) for net in nets]
        if bar is not None:
            bar.set_postfix(train=f"{tot / m:.4f}", val=f"{val:.4f}", best=best_epoch)
            bar.update(1)
        if epoch - best_epoch >= cfg.patience:
            break
    if bar is not None:
        bar.close()
    if best_state is not None:
        for net, state in zip(nets, best_state):
            net.load_state_dict(state)
    for net in nets:
        net.eval()
    wall = time.perf_counter() - t0
    hist.update(
        best_epoch=best_epoch,
        best_val_loss=best,
        epochs_run=epoch,
        stopped_early=epoch < cfg.max_epochs,
        wall_s=wall,
        cpu_s=time.process_time() - c0,
        batches_per_epoch=m,
        samples_per_s=(n_e + n_b) * epoch / wall if wall > 0 else float("nan"),
    )
    return hist


def _stats(x: np.ndarray) -> dict[str, float]:
    q = np.quantile(x, [0.0, 0.01, 0.05, 0.5, 0.95, 0.99, 1.0])
    return {
        "mean": float(x.mean()), "std": float(x.std()), "min": float(q[0]), "q01": float(q[1]),
        "q05": float(q[2]), "q50": float(q[3]), "q95": float(q[4]), "q99": float(q[5]), "max": float(q[6]),
    }


@dataclasses.dataclass(frozen=True)
class _Data:
    """The checked (s, s′) pairs of both classes, their train / held-out split (index arrays) and
    the normalised tensors x = normalizer(s), x1 = normalizer(s′) the networks see."""

    expert_s: np.ndarray
    expert_s_next: np.ndarray
    baseline_s: np.ndarray
    baseline_s_next: np.ndarray
    tr_e: np.ndarray
    va_e: np.ndarray
    tr_b: np.ndarray
    va_b: np.ndarray
    normalizer: ObsNormalizer
    xe: torch.Tensor
    xe1: torch.Tensor
    xb: torch.Tensor
    xb1: torch.Tensor

    @property
    def dim(self) -> int:
        return self.expert_s.shape[1]


def _prepare_data(expert_s, expert_s_next, baseline_s, baseline_s_next, cfg: IRLConfig,
                  normalizer: ObsNormalizer | None, expert_groups, baseline_groups) -> _Data:
    """Check the arrays, split each class (by episode when groups are given) and normalise."""
    expert_s, expert_s_next = _check_pairs("expert", expert_s, expert_s_next, None)
    dim = expert_s.shape[1]
    baseline_s, baseline_s_next = _check_pairs("baseline", baseline_s, baseline_s_next, dim)
    n_e, n_b = expert_s.shape[0], baseline_s.shape[0]
    if n_e < 4 or n_b < 4:
        raise ValueError(f"train_logreg_irl: need >= 4 samples per class, got {n_e} expert and {n_b} baseline")

    rng = np.random.default_rng(cfg.seed)
    tr_e, va_e = _split(n_e, expert_groups, cfg.val_fraction, rng, "expert")
    tr_b, va_b = _split(n_b, baseline_groups, cfg.val_fraction, rng, "baseline")

    if normalizer is None:
        if cfg.normalizer == "fit":
            normalizer = ObsNormalizer.fit(np.concatenate([expert_s[tr_e], baseline_s[tr_b]]))
        elif cfg.normalizer == "torcs":
            normalizer = ObsNormalizer.torcs()
        else:
            normalizer = ObsNormalizer.identity(dim)
    if normalizer.dim != dim:
        raise ValueError(f"train_logreg_irl: normaliser has {normalizer.dim} features, the data has {dim}")

    def tens(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(normalizer(a))

    return _Data(expert_s, expert_s_next, baseline_s, baseline_s_next, tr_e, va_e, tr_b, va_b, normalizer,
                 tens(expert_s), tens(expert_s_next), tens(baseline_s), tens(baseline_s_next))


def _fit_density_ratio(f_net: nn.Module, d: _Data, cfg: IRLConfig, gen: torch.Generator,
                       progress: bool) -> tuple[dict[str, Any], torch.Tensor, torch.Tensor]:
    """Stage 1: F on expert vs baseline states (eq. 21). Returns its history (with the held-out
    accuracies) and F on all expert and baseline states, which stage 2 holds fixed."""

    def f_loss(eb, bb):
        out = f_net(torch.cat([eb[0], bb[0]]))[:, 0]
        n = eb[0].shape[0]
        return density_ratio_loss(out[:n], out[n:])

    f_hist = _train_stage("LogReg-IRL F(s)", [f_net], f_loss, (d.xe[d.tr_e],), (d.xb[d.tr_b],), (d.xe[d.va_e],),
                          (d.xb[d.va_b],), cfg, gen, progress)
    with torch.no_grad():
        f_net.eval()
        Fe, Fb = f_net(d.xe)[:, 0], f_net(d.xb)[:, 0]
        val_acc_e = float((Fe[d.va_e] > 0).float().mean())
        val_acc_b = float((Fb[d.va_b] < 0).float().mean())
    f_hist.update(val_accuracy_expert=val_acc_e, val_accuracy_baseline=val_acc_b)
    return f_hist, Fe, Fb


def _fit_state_cost_value(q_net: nn.Module, v_net: nn.Module, Fe: torch.Tensor, Fb: torch.Tensor, d: _Data,
                          cfg: IRLConfig, gen: torch.Generator, progress: bool) -> dict[str, Any]:
    """Stage 2: q̃ and Ṽ on expert vs baseline transitions, the eq. 23 logit on the fixed F in the
    eq. 21 loss form. Returns its history."""
    gamma = cfg.gamma

    def qv_logits(b):
        x, x1, F_s = b
        n = x.shape[0]
        v = v_net(torch.cat([x, x1]))[:, 0]
        return transition_logit(F_s, q_net(x)[:, 0], v[:n], v[n:], gamma)

    def qv_loss(eb, bb):
        n = eb[0].shape[0]
        cat = tuple(torch.cat([a, b]) for a, b in zip(eb, bb))
        logit = qv_logits(cat)
        return transition_loss(logit[:n], logit[n:])

    tr_e, va_e, tr_b, va_b = d.tr_e, d.va_e, d.tr_b, d.va_b
    return _train_stage(
        "LogReg-IRL q(s), V(s)",
        [q_net, v_net],
        qv_loss,
        (d.xe[tr_e], d.xe1[tr_e], Fe[tr_e]),
        (d.xb[tr_b], d.xb1[tr_b], Fb[tr_b]),
        (d.xe[va_e], d.xe1[va_e], Fe[va_e]),
        (d.xb[va_b], d.xb1[va_b], Fb[va_b]),
        cfg,
        gen,
        progress,
    )


def _fit_terminal_pricing(model: RewardModel, d: _Data, cfg: IRLConfig) -> tuple[dict[str, Any], TerminalPricing]:
    """The third fit, after the two trained stages: the per-class shaped-reward quantiles on the
    training split, and the episode-end prices ``transition_reward`` takes from them (failure: a
    baseline quantile; success: an expert one)."""
    r_e = model.shaped_reward(d.expert_s[d.tr_e], d.expert_s_next[d.tr_e])
    r_b = model.shaped_reward(d.baseline_s[d.tr_b], d.baseline_s_next[d.tr_b])
    reward_stats = {"expert": _stats(r_e), "baseline": _stats(r_b)}
    terminal = TerminalPricing(
        mode=cfg.terminal_pricing,
        failure_step_reward=float(np.quantile(r_b, cfg.failure_quantile)),
        success_step_reward=None if cfg.success_quantile is None else float(np.quantile(r_e, cfg.success_quantile)),
        source=(
            f"failure: quantile {cfg.failure_quantile} of baseline shaped rewards; success: "
            + ("none" if cfg.success_quantile is None else f"quantile {cfg.success_quantile} of expert shaped rewards")
            + " (training split)"
        ),
    )
    return reward_stats, terminal


def _data_record(d: _Data, expert_groups, baseline_groups) -> dict[str, Any]:
    """history["data"]: counts, how the split was made, the held-out episodes, class means."""
    n_e, n_b = d.expert_s.shape[0], d.baseline_s.shape[0]
    return {
        "obs_dim": d.dim,
        "n_expert": n_e,
        "n_baseline": n_b,
        "n_train_expert": int(d.tr_e.size),
        "n_val_expert": int(d.va_e.size),
        "n_train_baseline": int(d.tr_b.size),
        "n_val_baseline": int(d.va_b.size),
        "split": "groups" if expert_groups is not None or baseline_groups is not None else "random",
        # the held-out groups (episodes), so later analyses can report on data IRL never fit
        **({"holdout_episodes": {
            "expert": sorted(int(g) for g in np.unique(np.asarray(expert_groups).reshape(-1)[d.va_e])),
            "baseline": sorted(int(g) for g in np.unique(np.asarray(baseline_groups).reshape(-1)[d.va_b])),
        }} if expert_groups is not None and baseline_groups is not None else {}),
        "ln_nbar_over_nstar": float(np.log(n_b / n_e)),
        "density_ratio_reported": "eq. 21 per-class-mean optimum, F ≈ ln p*(s)/p̄(s); eq. 20's form is F − ln(N̄/N*)",
        "expert_state_mean": d.expert_s.mean(0).tolist(),
        "baseline_state_mean": d.baseline_s.mean(0).tolist(),
    }


def _model_meta(history: dict[str, Any]) -> dict[str, Any]:
    """The reward model's meta: config, training data, each stage's losses, reward quantiles."""
    return {
        "config": history["config"],
        "config_hash": history["config_hash"],
        "training_data": history["data"],
        "losses": {
            stage: {k: history[stage][k] for k in ("best_epoch", "best_val_loss", "epochs_run", "train_loss", "val_loss")}
            for stage in ("density_ratio", "state_cost_value")
        },
        "reward_stats": history["reward_stats"],
    }


def train_logreg_irl(
    expert_s: np.ndarray,
    expert_s_next: np.ndarray,
    baseline_s: np.ndarray,
    baseline_s_next: np.ndarray,
    config: IRLConfig | None = None,
    *,
    normalizer: ObsNormalizer | None = None,
    progress: bool = True,
    expert_groups: np.ndarray | None = None,
    baseline_groups: np.ndarray | None = None,
) -> tuple[RewardModel, dict[str, Any]]:
    """Train F, then q̃ and Ṽ (F fixed), on expert (η = +1) and baseline (η = −1) pairs, then
    price episode ends from the shaped rewards.

    Args:
      expert_s, expert_s_next: (N*, D) raw states s and next states s′ of the expert data D*.
      baseline_s, baseline_s_next: (N̄, D) the same for the baseline data D̄.
      config: ``IRLConfig`` (default: the paper's architecture and our measured defaults).
      normalizer: input normalisation; default per ``config.normalizer`` ("fit": standardise
        on the pooled training states s of both classes with ``ObsNormalizer.fit``; chosen because
        the algorithm must work on any state vector and SELU expects unit-scale inputs).
      progress: a bar per stage on a terminal, plain lines in a log (comfort_irl.progress).
      expert_groups, baseline_groups: optional (N,) episode ids; the held-out split then takes
        whole episodes (consecutive 20 ms states are nearly equal, so a random split leaks).

    Returns:
      (RewardModel, history). history has "density_ratio" and "state_cost_value" stage records
      (per-epoch train_loss/train_l2/val_loss/epoch_s, best_epoch, epochs_run, stopped_early,
      wall_s, samples_per_s), "data" (counts, split), "reward_stats" (shaped reward quantiles
      per class on the training split), "terminal", "wall_s", "config".
    """
    cfg = config or IRLConfig()
    t_start, c_start = time.perf_counter(), time.process_time()
    d = _prepare_data(expert_s, expert_s_next, baseline_s, baseline_s_next, cfg, normalizer, expert_groups,
                      baseline_groups)
    arch = architecture(d.dim, cfg.hidden, cfg.dropout_in, cfg.dropout_hidden)
    prev_threads = torch.get_num_threads()
    if cfg.torch_threads > 0:
        torch.set_num_threads(cfg.torch_threads)
    try:
        with torch.random.fork_rng(devices=[]):  # seeded init, dropout and shuffles; the caller's RNG untouched
            torch.manual_seed(cfg.seed)
            gen = torch.Generator().manual_seed(cfg.seed + 1)
            nets = build_networks(arch)
            f_net, q_net, v_net = nets["density_ratio_net"], nets["state_cost_net"], nets["state_value_net"]
            if cfg.zero_init_output:
                for net in (q_net, v_net):
                    nn.init.zeros_(net[-1].weight)
            f_hist, Fe, Fb = _fit_density_ratio(f_net, d, cfg, gen, progress)
            qv_hist = _fit_state_cost_value(q_net, v_net, Fe, Fb, d, cfg, gen, progress)
    finally:
        torch.set_num_threads(prev_threads)

    model = RewardModel(f_net, q_net, v_net, gamma=cfg.gamma, normalizer=d.normalizer, architecture=arch)
    reward_stats, terminal = _fit_terminal_pricing(model, d, cfg)
    history: dict[str, Any] = {
        "config": to_dict(cfg),
        "config_hash": config_hash(cfg),
        "data": _data_record(d, expert_groups, baseline_groups),
        "density_ratio": f_hist,
        "state_cost_value": qv_hist,
        "reward_stats": reward_stats,
        "terminal": terminal.to_dict(),
        "torch_threads": cfg.torch_threads or prev_threads,
    }
    history["wall_s"] = time.perf_counter() - t_start
    history["cpu_s"] = time.process_time() - c_start
    model = model.with_terminal(terminal)
    model.meta = _model_meta(history)
    return model, history
