"""Does the learned reward price comfort? A check that needs no RL (issue 22).

Before any policy is trained on it, the learned per-step cost c(x, x′) = −r(x, x′) (eq. 24 plus
the model's constant step offset; ``RewardModel.transition_reward`` of a non-terminal step) should
rise with what makes a ride uncomfortable. This module rank-correlates (Spearman, average ranks for
ties) that cost, and the state cost q̃(x) alone, with three per-transition targets:

* ``lat_acc_g``: |a_y| physical after the step [g];
* ``lat_acc_proxy_g``: |a_y| proxy Δ speedY/Δt after the step [g];
* ``steer_rate_s``: |a_t − a_{t−1}| / control_dt of the applied steering [lock fraction / s]; the
  first transition of an episode has no previous steering and is left out of this target;
* ``oracle_cost``: the oracle control's per-step cost −r_oracle (``sim.episode.oracle_scalar``:
  its price on the physical |a_y| less its progress term): does the learned cost order the
  transitions as a reward that asks for comfort does?

Transition t is the step from observation t to t+1 (``Trajectory``). Terminal transitions are left
out everywhere: their pricing is a separate term (``TerminalPricing``), not what q̃ and Ṽ learned.

The groups: the expert and baseline episodes the IRL stage held out of training (the model's own
record; without one the analysis config's seeded split, which ``split_source`` says is not IRL's),
apart and pooled, and the states each controls policy visits when re-driven exactly as it was
judged (``shaped.judge``: one car, the cell's seed, no steering noise), one group per trainer ×
reward. A run without the controls stage gets the dataset groups only, and says so.

Intervals are percentile bootstraps over whole episodes when a group has at least
``MIN_EPISODES`` of them, else over non-overlapping blocks of ``BLOCK`` consecutive transitions
(1 s at 20 ms): consecutive states are nearly equal, so resampling single transitions would give
intervals far too narrow.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Mapping, Sequence

import numpy as np

from .stats import percentile_interval

__all__ = ["TARGETS", "COSTS", "N_BOOT", "BLOCK", "MIN_EPISODES", "CheckGroup", "average_ranks", "spearman",
           "spearman_check", "transition_targets", "group_from_trajectories", "dataset_groups", "controls_groups",
           "reward_check", "plot_reward_check", "run_reward_check"]

TARGETS = {"lat_acc_g": "|a_y| physical", "lat_acc_proxy_g": "|a_y| proxy", "steer_rate_s": "steering rate",
           "oracle_cost": "the oracle's cost"}
COSTS = {"cost": "−r(x, x′)", "state_cost": "q̃(x)"}
N_BOOT = 1000
BLOCK = 50  # transitions per resampling block when a group has too few episodes (1 s at 20 ms)
MIN_EPISODES = 5  # fewer episodes than this: resample blocks instead of episodes
FIGURE = "figures/reward_check.png"


# ---------------------------------------------------------------------------------------- statistics
class _Ranks:
    """Average ranks of one sample under any integer resampling weights, without re-sorting: the
    rank of x_i in a resample with multiplicities w is Σ_{x_j < x_i} w_j + (Σ_{x_j = x_i} w_j + 1)/2,
    which is the average rank of its tie group there (w ≡ 1: the ordinary average ranks)."""

    def __init__(self, x: np.ndarray) -> None:
        self.group, self.size = np.zeros(0, dtype=np.int64), 0
        if x.size == 0:
            return
        order = np.argsort(x, kind="stable")
        xs = x[order]
        tie = np.cumsum(np.r_[True, xs[1:] != xs[:-1]]) - 1
        self.group = np.empty(x.size, dtype=np.int64)
        self.group[order] = tie
        self.size = int(tie[-1]) + 1

    def __call__(self, w: np.ndarray) -> np.ndarray:
        gw = np.bincount(self.group, weights=w, minlength=self.size)
        below = np.cumsum(gw) - gw
        return below[self.group] + (gw[self.group] + 1.0) / 2.0


def average_ranks(x: Sequence[float]) -> np.ndarray:
    """Ranks 1..n of ``x``, ties given the mean of the ranks they span (float64)."""
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    return _Ranks(a)(np.ones(a.size))


def _weighted_pearson(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> float:
    """Pearson correlation of a and b with a[i], b[i] counted w[i] times, from raw moments (exact
    on ranks of samples up to a few thousand, so identical rankings give exactly ±1); NaN when
    either is constant. Sums, not BLAS dot products: a BLAS call on a busy machine can wait
    milliseconds for its threads, and the bootstrap makes thousands."""
    wa, wb = w * a, w * b
    W, Sa, Sb = w.sum(), wa.sum(), wb.sum()
    cov = W * (wa * b).sum() - Sa * Sb
    va = W * (wa * a).sum() - Sa * Sa
    vb = W * (wb * b).sum() - Sb * Sb
    if not (va > 0 and vb > 0):
        return float("nan")
    return float(np.clip(cov / np.sqrt(va * vb), -1.0, 1.0))


def spearman(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman's ρ of x and y (Pearson correlation of their average ranks); NaN if either is constant."""
    a, b = (np.asarray(v, dtype=np.float64).reshape(-1) for v in (x, y))
    if a.shape != b.shape:
        raise ValueError(f"spearman: x has {a.size} values, y {b.size}")
    w = np.ones(a.size)
    return _weighted_pearson(_Ranks(a)(w), _Ranks(b)(w), w)


def _units(episodes: np.ndarray | None, n: int, block: int, min_episodes: int) -> tuple[np.ndarray, str]:
    """Resampling unit of each row, 0..k−1, and what the units are."""
    if episodes is not None:
        ep = np.unique(episodes, return_inverse=True)[1].reshape(-1)
        if ep.max(initial=-1) + 1 >= min_episodes:
            return ep, "episodes"
    else:
        ep = np.zeros(n, dtype=np.int64)
    # position of each row within its episode, counted in the rows' order
    pos = np.empty(n, dtype=np.int64)
    for e in np.unique(ep):
        idx = np.flatnonzero(ep == e)
        pos[idx] = np.arange(idx.size)
    units = np.unique(np.stack([ep, pos // max(1, int(block))]), axis=1, return_inverse=True)[1].reshape(-1)
    return units, f"blocks of {block} transitions" if block > 1 else "transitions"


def spearman_check(cost: Sequence[float], targets: Mapping[str, Sequence[float]], *, episodes: Sequence[int] | None = None,
                   n_boot: int = N_BOOT, seed: int = 0, confidence: float = 0.95, block: int = BLOCK,
                   min_episodes: int = MIN_EPISODES) -> dict[str, dict[str, Any]]:
    """Spearman's ρ of ``cost`` with each target, and a seeded percentile-bootstrap interval.

    cost, targets[k], episodes: (N,) per transition. A pair with a non-finite cost or target
    value is left out of that target (so a target may use fewer transitions, e.g. the steering
    rate's first step). Resampling is by whole episodes when ``episodes`` names at least
    ``min_episodes`` of them, otherwise by non-overlapping blocks of ``block`` consecutive
    transitions of an episode (``block=1``: single transitions); one draw of the units per
    resample is shared by all targets. A resample on which ρ is undefined (a constant side) is
    left out of the interval.

    Returns ``{target: {"rho", "ci95": [lo, hi], "n", "units", "resampled"}}``: n the transitions
    used, units how many resampling units they form, resampled what those units are; NaN where
    undefined (fewer than 3 transitions, or a constant side).
    """
    c = np.asarray(cost, dtype=np.float64).reshape(-1)
    n = c.size
    tg = {k: np.asarray(v, dtype=np.float64).reshape(-1) for k, v in targets.items()}
    for k, v in tg.items():
        if v.size != n:
            raise ValueError(f"spearman_check: target {k!r} has {v.size} values for {n} costs")
    ep = None if episodes is None else np.asarray(episodes).reshape(-1)
    if ep is not None and ep.size != n:
        raise ValueError(f"spearman_check: episodes has {ep.size} entries for {n} costs")
    if n_boot < 1:
        raise ValueError(f"spearman_check: n_boot must be >= 1, got {n_boot}")
    units, kind = _units(ep, n, block, min_episodes)
    k_units = int(units.max(initial=-1)) + 1
    prepared = {}
    for k, v in tg.items():
        m = np.isfinite(c) & np.isfinite(v)
        prepared[k] = (m, _Ranks(c[m]), _Ranks(v[m]))
    boot = {k: np.full(n_boot, np.nan) for k in tg}
    rng = np.random.default_rng(seed)
    if k_units:
        for b in range(n_boot):
            w_all = np.bincount(rng.integers(0, k_units, size=k_units), minlength=k_units).astype(np.float64)[units]
            for k, (m, rc, rt) in prepared.items():
                w = w_all[m]
                if np.count_nonzero(w) >= 3:
                    boot[k][b] = _weighted_pearson(rc(w), rt(w), w)
    out = {}
    for k, (m, rc, rt) in prepared.items():
        n_k = int(m.sum())
        w = np.ones(n_k)
        rho = _weighted_pearson(rc(w), rt(w), w) if n_k >= 3 else float("nan")
        lo, hi = percentile_interval(boot[k], confidence) if n_k >= 3 else (float("nan"), float("nan"))
        out[k] = {"rho": rho, "ci95": [lo, hi], "n": n_k, "units": int(np.unique(units[m]).size), "resampled": kind}
    return out


# ---------------------------------------------------------------------------------------- inputs
@dataclasses.dataclass(frozen=True)
class CheckGroup:
    """The non-terminal transitions of one group: both costs and the targets per transition.

    name: how the report names the group; source: "dataset" or "controls"; cost (N,) −r(x, x′);
    state_cost (N,) q̃(x); targets: ``TARGETS`` key → (N,); episodes (N,) the episode (dataset
    id, or the controls cell's seed) of each transition; info: JSON-ready extras for results.json;
    trajectories: a controls group's re-driven (seed, ``Trajectory``) runs, kept so that the course
    map (``course_map.py``) draws their lines without driving the policies again.
    """

    name: str
    source: str
    cost: np.ndarray
    state_cost: np.ndarray
    targets: dict[str, np.ndarray]
    episodes: np.ndarray
    info: dict[str, Any] = dataclasses.field(default_factory=dict)
    trajectories: tuple[tuple[int, Any], ...] = dataclasses.field(default=(), repr=False, compare=False)

    @property
    def num_episodes(self) -> int:
        return int(np.unique(self.episodes).size)


def transition_targets(traj: Any, control_dt: float) -> dict[str, np.ndarray]:
    """The targets (``TARGETS``) of each of a trajectory's T transitions, (T,) float64; the steering
    rate of the first transition is NaN (no steering before it is recorded)."""
    from ..sim.episode import oracle_reward
    from ..sim.frames import current_frame

    steer = np.asarray(traj.actions, dtype=np.float64)[:, 0]
    rate = np.r_[np.nan, np.abs(np.diff(steer)) / float(control_dt)]
    lat = np.asarray(traj.lat_acc_g, dtype=np.float64)
    # the oracle reads the sensors after the step (speedX, angle) and the step's physical a_y
    oracle = -oracle_reward(current_frame(np.asarray(traj.observations)[1:]), lat)[0]
    return {"lat_acc_g": np.abs(lat), "lat_acc_proxy_g": np.abs(np.asarray(traj.lat_acc_proxy_g, dtype=np.float64)),
            "steer_rate_s": rate, "oracle_cost": oracle}


def _states(observations: np.ndarray, model: Any, frames: int, encoding: str) -> np.ndarray:
    """The states the reward model takes for one episode's observations: as recorded if they are
    already K-frame states, else stacked into them (``sim.frames.stack_episode``)."""
    from ..io import ArtifactError
    from ..sim.frames import stack_episode

    obs = np.asarray(observations, dtype=np.float32)
    x = obs if obs.shape[1] == model.obs_dim else stack_episode(obs, frames, encoding)
    if x.shape[1] != model.obs_dim:
        raise ArtifactError(f"reward check: the reward model takes {model.obs_dim} values per state; {frames} frame(s) "
                            f"of the recorded {obs.shape[1]} sensors give {x.shape[1]} (env.frames of the run's config)")
    return x


def group_from_trajectories(name: str, source: str, model: Any, episodes: Sequence[tuple[int, Any]], *, control_dt: float,
                            frames: int = 1, encoding: str = "stack", info: Mapping[str, Any] | None = None) -> CheckGroup:
    """A ``CheckGroup`` from (episode id, ``Trajectory``) pairs: costs of every non-terminal transition."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("cost", "state_cost", "episodes", *TARGETS)}
    for eid, traj in episodes:
        x = _states(traj.observations, model, frames, encoding)
        keep = ~np.asarray(traj.terminated, dtype=bool)
        s, s_next = x[:-1][keep], x[1:][keep]
        parts["cost"].append(-np.asarray(model.transition_reward(s, s_next, np.zeros(len(s), bool)), dtype=np.float64))
        parts["state_cost"].append(np.asarray(model.state_cost(s), dtype=np.float64).reshape(-1))
        parts["episodes"].append(np.full(len(s), int(eid), dtype=np.int64))
        for k, v in transition_targets(traj, control_dt).items():
            parts[k].append(v[keep])
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in parts.items()}
    return CheckGroup(name, source, cat["cost"], cat["state_cost"], {k: cat[k] for k in TARGETS},
                      cat["episodes"].astype(np.int64), dict(info or {}))


def dataset_groups(run: str | Path, model: Any, *, control_dt: float, frames: int = 1, encoding: str = "stack",
                   holdout_fraction: float = 0.2, seed: int = 0) -> tuple[list[CheckGroup], str]:
    """The held-out expert and baseline episodes as groups (each class, then both pooled), and
    where the split came from (``classifier.heldout_episodes``)."""
    from ..data.loader import read_episodes
    from .classifier import heldout_episodes

    eps = {cls: read_episodes(run, cls) for cls in ("expert", "baseline")}
    ids = SimpleNamespace(**{f"{cls}_episode": np.array([e for e, _ in eps[cls]], dtype=np.int64) for cls in eps})
    held, source = heldout_episodes(model, ids, holdout_fraction=holdout_fraction, seed=seed)
    kw = {"control_dt": control_dt, "frames": frames, "encoding": encoding}
    chosen = {cls: [(e, t) for e, t in eps[cls] if e in held[cls]] for cls in eps}
    groups = [group_from_trajectories(f"{cls}, held out", "dataset", model, chosen[cls], info={"class": cls}, **kw)
              for cls in eps if chosen[cls]]
    if len(groups) == 2:  # pooled: episode ids made distinct across the two classes
        off = int(max(e for e, _ in chosen["expert"])) + 1
        both = chosen["expert"] + [(e + off, t) for e, t in chosen["baseline"]]
        groups.append(group_from_trajectories("expert + baseline, held out", "dataset", model, both,
                                              info={"class": "both"}, **kw))
    return groups, source


def _policy_stem(run: Path, tag: str, seed: int) -> Path | None:
    """Where a controls cell's policy is: its own file, or the shaped stage's seed it was copied from."""
    from ..io import read_json

    own = run / "controls" / f"policy_{tag}"
    if own.with_suffix(".json").exists():
        return own
    rec, shaped = run / "controls" / f"{tag}.json", run / "shaped" / f"seed{seed:03d}.json"
    if rec.exists() and shaped.exists() and read_json(rec).get("cell_key") == read_json(shaped).get("cell_key"):
        stem = run / "shaped" / f"policy_seed{seed:03d}"
        return stem if stem.with_suffix(".json").exists() else None
    return None


def controls_groups(run: str | Path, model: Any, env_config: Any, *, frames: int = 1,
                    encoding: str = "stack") -> tuple[list[CheckGroup], str]:
    """One group per controls condition (trainer × reward): every cell's policy re-driven as
    ``shaped.judge`` drove it (one car, the cell's seed, no noise). Returns the groups and a
    sentence on what was done (or why nothing was)."""
    from ..agents.policy import Policy
    from ..io import read_json
    from ..rollout import rollout_course

    run = Path(run)
    summary = run / "controls" / "summary.json"
    if not summary.exists():
        return [], "no controls in this run (controls/summary.json is missing): the check ran on the datasets only"
    if getattr(env_config, "simulator", "builtin") != "builtin":
        return [], (f"the controls' policies were not re-driven (simulator {env_config.simulator}, not the built-in one): "
                    "the check ran on the datasets only")
    groups, missing, redriven, reproduced = [], [], 0, 0
    for row in read_json(summary)["conditions"]:
        trainer, reward = row["trainer"], row["reward"]
        eps, seeds = [], []
        for cell in row["seeds"]:
            s = int(cell["seed"])
            tag = f"{reward}_{trainer}_seed{s:03d}"
            stem = _policy_stem(run, tag, s)
            if stem is None:
                missing.append(tag)
                continue
            traj = rollout_course(Policy.load(stem), env_config, num_cars=1, seed=s, steer_noise=0.0,
                                  meta={"id": tag, "seed": s})[0]
            redriven += 1
            reproduced += bool(float(np.max(np.abs(traj.lat_acc_g))) == cell.get("max_lat_acc_g"))
            eps.append((s, traj))
            seeds.append(s)
        if eps:
            group = group_from_trajectories(f"{trainer} × {reward}", "controls", model, eps,
                                            control_dt=env_config.control_dt, frames=frames, encoding=encoding,
                                            info={"trainer": trainer, "reward": reward, "seeds": seeds})
            groups.append(dataclasses.replace(group, trajectories=tuple(eps)))
    note = (f"{redriven} controls policies re-driven deterministically (one car, the cell's seed, no steering noise); "
            f"{reproduced} of them reproduced the judged run's max |a_y| exactly")
    if missing:
        note += f"; {len(missing)} without a saved policy left out ({', '.join(missing[:5])}{', …' if len(missing) > 5 else ''})"
    return groups, note


# ---------------------------------------------------------------------------------------- the check
def reward_check(run: str | Path, model: Any, env_config: Any, *, holdout_fraction: float = 0.2, seed: int = 0,
                 n_boot: int = N_BOOT, controls: bool = True) -> tuple[dict[str, Any], list[CheckGroup]]:
    """results.json's ``reward_check`` entry for a run, and the groups it was computed on.

    env_config: the run's ``EnvConfig`` (control_dt, frames, frame_encoding; the controls are
    re-driven on it). holdout_fraction, seed: the analysis config's split rule when the IRL split
    is not recorded; seed also seeds the bootstrap. controls=False skips re-driving the controls.
    """
    frames, encoding = int(getattr(env_config, "frames", 1)), str(getattr(env_config, "frame_encoding", "stack"))
    groups, split_source = dataset_groups(run, model, control_dt=env_config.control_dt, frames=frames, encoding=encoding,
                                          holdout_fraction=holdout_fraction, seed=seed)
    if controls:
        more, controls_note = controls_groups(run, model, env_config, frames=frames, encoding=encoding)
        groups += more
    else:
        controls_note = "the controls were not re-driven (controls=False): the check ran on the datasets only"
    rows = []
    for g in groups:
        row = {"name": g.name, "source": g.source, **g.info, "episodes": g.num_episodes, "transitions": int(g.cost.size)}
        for key in COSTS:
            row[key] = spearman_check(getattr(g, key), g.targets, episodes=g.episodes, n_boot=n_boot, seed=seed)
        rows.append(row)
    entry = {
        "groups": rows,
        "costs": dict(COSTS),
        "targets": dict(TARGETS),
        "split_source": split_source,
        "controls": controls_note,
        "n_boot": int(n_boot),
        "seed": int(seed),
        "note": ("Spearman's ρ (average ranks for ties) of the learned per-step cost −r(x, x′) of non-terminal "
                 "transitions (eq. 24 plus the constant step offset; terminal pricing left out), and of the state cost "
                 "q̃(x) alone, with |a_y| physical and proxy after the step and the applied steering rate "
                 "|a_t − a_{t−1}|/Δt (the first step of an episode left out of it). ρ > 0: the reward charges more "
                 f"where the ride is less comfortable. 95 % percentile-bootstrap intervals ({n_boot} resamples, seed "
                 f"{seed}) over whole episodes when a group has at least {MIN_EPISODES}, else over blocks of {BLOCK} "
                 f"consecutive transitions. The pooled held-out group mixes the classes: a reward that only tells "
                 "baseline-like from expert-like states ranks rough driving higher there too; the per-class and "
                 f"controls groups show the pricing within one kind of driving. Held-out episodes: {split_source}. "
                 f"Controls: {controls_note}."),
    }
    return entry, groups


def _rho_text(r: float | None) -> str:
    return f"ρ = {r:+.2f}" if r is not None and np.isfinite(r) else "ρ undefined"


def plot_reward_check(groups: Sequence[CheckGroup], entry: Mapping[str, Any], path: str | Path, *, max_points: int = 4000,
                      seed: int = 0) -> Path:
    """The learned cost against |a_y| physical: the held-out expert and baseline transitions and
    each controls condition's visited states (at most ``max_points`` drawn per group), ρ in the
    legend."""
    from ..rollout.figures import pyplot, save_figure

    plt = pyplot()
    rho = {r["name"]: r["cost"]["lat_acc_g"]["rho"] for r in entry["groups"]}
    fig, ax = plt.subplots(figsize=(8.5, 5.5))
    rng = np.random.default_rng(seed)
    style = {"expert, held out": dict(color="tab:blue", s=6, alpha=0.35, zorder=2),
             "baseline, held out": dict(color="tab:orange", s=6, alpha=0.35, zorder=2)}
    colours = iter(["tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:gray", "tab:olive", "tab:cyan"] * 4)
    for g in groups:
        if g.name not in style and g.source != "controls":
            continue  # the pooled held-out group is the two above together (its ρ is in the title)
        idx = np.arange(g.cost.size)
        if idx.size > max_points:
            idx = np.sort(rng.choice(idx, size=max_points, replace=False))
        label = f"{g.name} ({_rho_text(rho.get(g.name))})"
        kw = style.get(g.name) or dict(color=next(colours), s=8, alpha=0.6, linewidths=0.7, zorder=3,
                                       marker="+" if g.info.get("trainer") == "plain" else "x")
        ax.scatter(g.targets["lat_acc_g"][idx], g.cost[idx], label=label, **kw)
    ax.set_xlabel("|a_y| physical after the step [g]")
    ax.set_ylabel("learned per-step cost −r(x, x′)")
    pooled = rho.get("expert + baseline, held out")
    ax.set_title("Does the learned reward price lateral acceleration? (non-terminal transitions)"
                 + (f"\nheld-out expert and baseline pooled: {_rho_text(pooled)}" if pooled is not None else ""), fontsize=10)
    ax.legend(loc="best", fontsize=7, markerscale=2)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def run_reward_check(run: str | Path, model: Any, cfg: Any) -> tuple[dict[str, Any], str, list[CheckGroup]]:
    """The analyse stage's call: the entry (``reward_check``) with a PipelineConfig's settings, the
    figure, written to ``RUN/figures/reward_check.png`` (returned relative to the run), and the
    groups (the controls' with their re-driven runs, which the course map draws)."""
    entry, groups = reward_check(run, model, cfg.env, holdout_fraction=cfg.analysis.holdout_fraction,
                                 seed=cfg.analysis.seed)
    plot_reward_check(groups, entry, Path(run) / FIGURE, seed=cfg.analysis.seed)
    return entry, FIGURE, groups
