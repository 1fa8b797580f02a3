"""LogReg-IRL against imitation's AIRL, GAIL and behavioural cloning on one run's demonstrations
(issue 16). Prints JSON; writes RUN/peers/results.json, table.csv and comparison.png.

    make peers-env                                   # once: the peers' pinned environment
    .venv/bin/python benchmarks/peers.py --run RUN   # this project's venv

The peers train in their own environment (imitation 1.0.1, SB3 2.2.1, gymnasium 0.29;
``benchmarks/peers/train.py``, one process per method and seed); everything else runs here,
with this project's code, exactly as the controls do:

1. AIRL and GAIL (PPO generators as in imitation's docs) and BC on the run's expert dataset
   (baseline episodes: none of the three can use negative demonstrations), seeds = the controls'.
   Equal budget: the run's DDPG env-step budget (``shaped.ddpg.total_env_steps``) for each online
   learner, documented defaults otherwise, no tuning runs for any method.
2. Each peer's final policy is judged by ``pipeline.shaped.judge`` (the comfort test of the
   shaped stage and the controls: one deterministic course run, by the run's [comfort]).
3. AIRL's and GAIL's learned rewards r(s, s′) drive this project's DDPG
   (``pipeline.shaped.train_and_select``, the controls' trainers, normalisation and oracle-free
   stop; no comfort measure is read before the judgement).
4. LogReg-IRL's rows (the learned reward under both trainers) and the best hand reward per trainer
   (most comfortable, then more finished, then lower median max |a_y|, among kai, tutorial and
   survival) are read from the run's controls cells.

Wall time to a reported policy counts its reward learning (LogReg-IRL's IRL stage; the whole
AIRL/GAIL run) plus the DDPG training up to the selected evaluation; the experts and datasets all
methods share are not counted. "Reward-learning wall time" is the reward's own updates: the IRL
stage, or AIRL's/GAIL's discriminator updates alone (their PPO generator runs are not included).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import io
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "peers"))
import peer_models  # noqa: E402

from comfort_irl.analysis.stats import summarize  # noqa: E402
from comfort_irl.io import atomic_write_text, read_json, write_json  # noqa: E402
from comfort_irl.jobs.cells import TrainJob  # noqa: E402
from comfort_irl.pipeline.config import read_run_config  # noqa: E402
from comfort_irl.pipeline.controls import ControlsConfig  # noqa: E402
from comfort_irl.rollout.comfort import ComfortConfig  # noqa: E402
from comfort_irl.pipeline.shaped import trainer_config  # noqa: E402
from comfort_irl.pipeline.shaped import ShapedConfig, judge  # noqa: E402
from comfort_irl.sim.env import EnvConfig  # noqa: E402

PEERS = ("airl", "gail", "bc")
REWARD_PEERS = ("airl", "gail")
HAND_REWARDS = ("kai", "tutorial", "survival")
PEERS_PYTHON = HERE / "peers" / ".venv" / "bin" / "python"


@dataclasses.dataclass(frozen=True)
class Setup:
    run: Path
    env: EnvConfig
    comfort: ComfortConfig
    shaped: ShapedConfig
    controls: ControlsConfig
    seeds: tuple[int, ...]
    env_steps: int
    trainers: tuple[str, ...]
    workers: int

    @property
    def out(self) -> Path:
        return self.run / "peers"


def load_setup(run: Path, seeds=None, env_steps=None, trainers=None, workers=2) -> Setup:
    # the pipeline's reader: [comfort] as the run has it (an older config.json's stage copies checked and dropped)
    cfg = read_run_config(run / "config.json")
    shaped, controls = cfg.shaped, cfg.controls
    return Setup(run, cfg.env, cfg.comfort, shaped, controls,
                 tuple(seeds or controls.seeds), int(env_steps or shaped.ddpg.total_env_steps),
                 tuple(trainers or controls.trainers), workers)


# --- 1. the peers, in their own environment -------------------------------------------------------
def train_peers(s: Setup, python: Path, log, progress: bool = True) -> dict[str, dict]:
    """Run benchmarks/peers/train.py for every (method, seed) without a record of this budget,
    with cells done of total and the time left (a bar on a terminal, the count on each line)."""
    from comfort_irl.jobs.cells import CellProgress

    models = s.out / "models"
    todo, done = [], {}
    for m in PEERS:
        for seed in s.seeds:
            tag = f"{m}_seed{seed:03d}"
            rec_path = models / f"{tag}.json"
            if rec_path.exists() and read_json(rec_path).get("env_step_budget") == s.env_steps:
                done[tag] = read_json(rec_path)
            else:
                todo.append((m, seed, tag))
    if todo and not python.exists():
        raise SystemExit(f"{python}: the peers' environment is missing; run `make peers-env` first")
    env = {**os.environ, "PYTHONPATH": str(HERE.parent / "src")}

    def one(item):
        m, seed, tag = item
        (s.out / "logs").mkdir(parents=True, exist_ok=True)
        with open(s.out / "logs" / f"{tag}.log", "w") as f:
            cmd = [str(python), str(HERE / "peers" / "train.py"), "--run", str(s.run), "--method", m, "--seed", str(seed),
                   "--out", str(models), "--env-steps", str(s.env_steps)]
            rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env).returncode
        if rc != 0:
            return tag, {"method": m, "seed": seed, "failed": f"train.py exited {rc}; see {s.out / 'logs' / (tag + '.log')}"}
        return tag, read_json(models / f"{tag}.json")

    bar = CellProgress(len(todo) + len(done), len(done), "peers", bar=progress and sys.stderr.isatty())
    try:
        with ThreadPoolExecutor(max(1, s.workers)) as pool:
            for fut in as_completed([pool.submit(one, item) for item in todo]):
                tag, rec = fut.result()
                done[tag] = rec
                bar.finished(f"[peers] {tag}: " + (rec["failed"] if "failed" in rec else
                                                   f"{rec['env_steps']} env steps, {rec['wall_s']:.0f} s"), log)
    finally:
        bar.close()
    return done


def judge_peer_policies(s: Setup, records: dict[str, dict]) -> dict[str, list[dict]]:
    """The comfort test on each peer's final policy."""
    out: dict[str, list[dict]] = {m: [] for m in PEERS}
    for tag, rec in sorted(records.items()):
        m, seed = rec["method"], int(rec["seed"])
        if "failed" in rec:
            out[m].append({"seed": seed, "failed": rec["failed"]})
            continue
        policy = peer_models.PeerModel(s.out / "models" / f"{tag}_policy")
        metrics, _ = judge(policy, s.env, seed, s.comfort.threshold_g, s.comfort.measure, {"id": tag, "seed": seed})
        metrics.update(env_steps_to_policy=rec["env_steps"], wall_to_policy_s=rec["wall_s"],
                       reward_wall_s=rec["reward_wall_s"], reward_env_steps=None)
        out[m].append(metrics)
    return out


# --- 3. their rewards under this project's DDPG ---------------------------------------------------
def _digest(stem: Path) -> str:
    h = hashlib.sha256()
    for suffix in (".safetensors", ".json"):
        h.update(stem.with_suffix(suffix).read_bytes())
    return h.hexdigest()[:16]


def reward_scales_for(s: Setup, stems: dict[str, Path]) -> dict[str, dict[str, float]]:
    """Each peer reward's factor under the controls' normalisation, on the run's dataset transitions."""
    from comfort_irl.pipeline.rewards import build_reward, dataset_transitions, reward_scales

    ref = dataset_transitions(s.run, s.env.frames, s.env.frame_encoding)
    zero = np.zeros(len(ref["s"]), dtype=bool)
    learned = build_reward("learned", s.run, s.shaped.ddpg.gamma, 1.0, s.env.frames, s.env.frame_encoding)
    values = {"learned": learned.fn(ref["s"], ref["s_next"], zero, zero)}
    for tag, stem in stems.items():
        values[tag] = peer_models.PeerModel(stem).reward(ref["s"], ref["s_next"], zero, zero)
    return reward_scales(values, s.controls.normalisation)


def ddpg_cell(job: TrainJob) -> dict[str, Any]:
    """One (peer reward, trainer, seed): train, select with no comfort measure, judge, write."""
    import torch

    from comfort_irl.layout import RunLayout
    from comfort_irl.pipeline.rewards import TrainingReward
    from comfort_irl.pipeline.shaped import train_and_select

    torch.set_num_threads(1)
    out, tag, seed = Path(job.out), job.tag, job.seed
    model = peer_models.PeerModel(job.reward_model)
    reward = TrainingReward(job.reward, "kai", model.reward, job.scale, job.env.frames, job.env.frame_encoding)
    policy, rec = train_and_select(job.env, job.ddpg, reward, seed=seed, patience=job.patience,
                                   checkpoint=RunLayout.checkpoint(out, tag))
    metrics, traj = judge(policy, job.env, seed, job.threshold_g, job.measure, {"id": tag, "seed": seed})
    metrics.update(reward=job.reward, trainer=job.trainer, reward_scale=job.scale, **rec)
    policy.save(RunLayout.policy(out, tag), extra_meta={"reward": job.reward, "evaluation": metrics})
    write_json(job.record, {"cell_key": job.key, "metrics": metrics})
    return metrics


def run_ddpg_on_peer_rewards(s: Setup, records: dict[str, dict], log, progress: bool = True) -> tuple[dict[str, list[dict]], dict]:
    """Each peer reward under this project's DDPG: the one cell runner (``jobs.cells.run_jobs``)
    on typed cells whose reward is the peer's model file (its digest in the key)."""
    from comfort_irl.jobs.cells import run_jobs

    stems = {tag: s.out / "models" / f"{tag}_reward" for tag, rec in records.items()
             if rec.get("method") in REWARD_PEERS and "failed" not in rec}
    scales = reward_scales_for(s, stems) if stems else {}
    out = s.out / "ddpg"
    out.mkdir(parents=True, exist_ok=True)
    jobs, peer_of = [], {}
    for trainer in s.trainers:
        ddpg = trainer_config(trainer, s.shaped.ddpg, s.shaped.plain_action_scale)
        for tag, stem in sorted(stems.items()):
            m, seed = records[tag]["method"], int(records[tag]["seed"])
            job = TrainJob(reward=m, scale=scales[tag]["scale"], ddpg=ddpg, env=s.env, seed=seed, patience=s.shaped.stop_patience,
                           threshold_g=s.comfort.threshold_g, measure=s.comfort.measure, model_digest=_digest(stem),
                           out=str(out), tag=f"{m}_{trainer}_seed{seed:03d}", run=str(s.run), trainer=trainer,
                           stage="peers-ddpg", reward_model=str(stem))
            jobs.append(job)
            peer_of[job.tag] = records[tag]
    done = run_jobs(jobs, ddpg_cell, s.workers, log=log, progress=progress)
    cells: dict[str, list[dict]] = {}
    for job in sorted(jobs, key=lambda j: j.tag):
        peer, mm = peer_of[job.tag], done[job.tag]
        mm = {**mm, "env_steps_to_policy": mm["selected_env_steps"], "reward_env_steps": peer["env_steps"],
              "wall_to_policy_s": peer["wall_s"] + mm["selected_wall_s"], "reward_wall_s": peer["reward_wall_s"]}
        cells.setdefault(f"{job.reward}+ddpg/{job.trainer}", []).append(mm)
    return cells, {k: v for k, v in scales.items()}


# --- 4. LogReg-IRL and the hand rewards, from the run's controls ------------------------------------
def controls_cells(s: Setup) -> dict[str, list[dict]]:
    irl_wall = float(read_json(s.run / "irl" / "history.json")["wall_s"])
    out = {}
    for trainer in s.trainers:
        for reward in ("learned", *HAND_REWARDS):
            cells = []
            for seed in s.controls.seeds:
                p = s.run / "controls" / f"{reward}_{trainer}_seed{seed:03d}.json"
                if not p.exists():
                    continue
                mm = dict(read_json(p)["metrics"])
                learn = irl_wall if reward == "learned" else 0.0
                mm.update(env_steps_to_policy=mm["selected_env_steps"], wall_to_policy_s=learn + mm["selected_wall_s"],
                          reward_wall_s=irl_wall if reward == "learned" else None, reward_env_steps=0 if reward == "learned" else None)
                cells.append(mm)
            if cells:
                out[f"{reward}/{trainer}"] = cells
    return out


def best_hand(cells: dict[str, list[dict]], trainer: str) -> str | None:
    cand = [k for k in (f"{r}/{trainer}" for r in HAND_REWARDS) if k in cells]

    def key(k):
        c = cells[k]
        return (-sum(m["comfortable"] for m in c), -sum(m["success"] for m in c), float(np.median([m["max_lat_acc_g"] for m in c])))

    return min(cand, key=key) if cand else None


def summarize_method(cells: list[dict]) -> dict[str, Any]:
    ok = [m for m in cells if "failed" not in m]
    out: dict[str, Any] = {"n": len(cells), "failed_runs": len(cells) - len(ok),
                           "finished": sum(bool(m["success"]) for m in ok), "comfortable": sum(bool(m["comfortable"]) for m in ok)}
    for k in ("max_lat_acc_g", "max_lat_acc_proxy_g", "env_steps_to_policy", "wall_to_policy_s", "reward_wall_s",
              "reward_env_steps"):
        v = [m.get(k) for m in ok]
        out[k] = summarize([float(x) for x in v]) if v and all(x is not None and np.isfinite(x) for x in v) else None
    return out


LABELS = {"learned": "LogReg-IRL reward + DDPG", "airl": "AIRL (PPO generator)", "gail": "GAIL (PPO generator)",
          "bc": "BC", "airl+ddpg": "AIRL reward + DDPG", "gail+ddpg": "GAIL reward + DDPG"}


def rows(s: Setup, ctrl: dict, peers: dict, ddpg: dict) -> list[dict[str, Any]]:
    out = []
    for trainer in s.trainers:
        for k in (f"learned/{trainer}", best_hand(ctrl, trainer)):
            if k and k in ctrl:
                r, t = k.split("/")
                label = LABELS["learned"] if r == "learned" else f"best hand reward ({r}) + DDPG"
                out.append({"method": label, "key": k, "trainer": t, "source": "run controls", **summarize_method(ctrl[k])})
    for m in PEERS:
        if peers.get(m):
            out.append({"method": LABELS[m], "key": m, "trainer": "-", "source": "imitation 1.0.1", **summarize_method(peers[m])})
    for trainer in s.trainers:
        for m in REWARD_PEERS:
            k = f"{m}+ddpg/{trainer}"
            if k in ddpg:
                out.append({"method": LABELS[f"{m}+ddpg"], "key": k, "trainer": trainer, "source": "imitation reward, this DDPG",
                            **summarize_method(ddpg[k])})
    return out


def _ci(sm, d=3):
    return "–" if not sm else f"{sm['median']:.{d}f} ({sm['ci95'][0]:.{d}f}–{sm['ci95'][1]:.{d}f})"


def table_csv(rs: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["method", "trainer", "n", "failed_runs", "finished", "comfortable", "median_max_lat_acc_g", "ci95_lo", "ci95_hi",
                "median_max_lat_acc_proxy_g", "proxy_ci95_lo", "proxy_ci95_hi", "median_env_steps_to_policy",
                "median_wall_to_policy_s", "median_reward_wall_s"])
    for r in rs:
        a, p = r["max_lat_acc_g"], r["max_lat_acc_proxy_g"]
        med = lambda x: "" if not x else f"{x['median']:.6g}"  # noqa: E731
        w.writerow([r["method"], r["trainer"], r["n"], r["failed_runs"], r["finished"], r["comfortable"], med(a),
                    a and f"{a['ci95'][0]:.6g}", a and f"{a['ci95'][1]:.6g}", med(p), p and f"{p['ci95'][0]:.6g}",
                    p and f"{p['ci95'][1]:.6g}", med(r["env_steps_to_policy"]), med(r["wall_to_policy_s"]), med(r["reward_wall_s"])])
    return buf.getvalue()


def figure(all_cells: dict[str, list[dict]], rs: list[dict], path: Path, threshold_g: float, floor_g: float | None) -> Path:
    from comfort_irl.rollout.figures import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 0.45 * len(rs) + 1.5))
    for i, r in enumerate(rs):
        c = [m for m in all_cells[r["key"]] if "failed" not in m]
        y = np.full(len(c), len(rs) - 1 - i, dtype=float) + np.linspace(-0.15, 0.15, len(c))
        x = np.array([m["max_lat_acc_g"] for m in c])
        fin = np.array([bool(m["success"]) for m in c])
        ax.scatter(x[fin], y[fin], color="tab:blue", s=22, zorder=3)
        ax.scatter(x[~fin], y[~fin], color="tab:grey", marker="x", s=22, zorder=3)
        if r["max_lat_acc_g"]:
            lo, hi = r["max_lat_acc_g"]["ci95"]
            ax.plot([lo, hi], [len(rs) - 1 - i] * 2, color="k", lw=3, alpha=0.35)
    ax.axvline(threshold_g, color="red", ls="--", lw=0.8)
    if floor_g:
        ax.axvline(floor_g, color="grey", ls=":", lw=0.8)
    ax.set_yticks(range(len(rs)), [f"{r['method']}" + (f" [{r['trainer']}]" if r["trainer"] != "-" else "") for r in rs][::-1],
                  fontsize=8)
    ax.set_xlabel("max |a_y| physical over the course run [g] (dots: finished; x: left the road; bar: 95 % CI of the median)")
    ax.set_title(f"Comfort test per seed (red: {threshold_g:g} g threshold" + (f"; grey: {floor_g:.3f} g floor)" if floor_g else ")"))
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", required=True, type=Path)
    p.add_argument("--seeds", type=int, nargs="*", help="default: the run's controls seeds")
    p.add_argument("--env-steps", type=int, help="env-step budget of AIRL/GAIL (default: the run's DDPG budget)")
    p.add_argument("--trainers", nargs="*", help="DDPG trainers for the peers' rewards (default: the controls')")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--no-progress", action="store_true", help="no bars: one line per finished cell (with its count) for logs")
    p.add_argument("--peers-python", type=Path, default=PEERS_PYTHON)
    a = p.parse_args(argv)
    log = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
    t0 = time.perf_counter()
    s = load_setup(a.run, a.seeds, a.env_steps, a.trainers, a.workers)
    s.out.mkdir(parents=True, exist_ok=True)
    records = train_peers(s, a.peers_python, log, progress=not a.no_progress)
    t_train = time.perf_counter() - t0
    peers = judge_peer_policies(s, records)
    ddpg, scales = run_ddpg_on_peer_rewards(s, records, log, progress=not a.no_progress)
    t_ddpg = time.perf_counter() - t0 - t_train
    ctrl = controls_cells(s)
    all_cells = {**ctrl, **peers, **ddpg}
    rs = rows(s, ctrl, peers, ddpg)
    res_path = s.run / "results.json"
    floor = read_json(res_path).get("course", {}).get("centripetal_floor_g") if res_path.exists() else None
    fig = figure(all_cells, rs, s.out / "comparison.png", s.comfort.threshold_g, floor)
    atomic_write_text(s.out / "table.csv", table_csv(rs))
    any_rec = next((r for r in records.values() if "versions" in r), {})
    result = {
        "run": str(s.run), "seeds": list(s.seeds), "env_step_budget": s.env_steps, "trainers": list(s.trainers),
        "threshold_g": s.comfort.threshold_g, "measure": s.comfort.measure, "centripetal_floor_g": floor,
        "rows": rs, "peer_settings": {m: next((r["settings"] for r in records.values() if r.get("method") == m and "settings" in r), None)
                                      for m in PEERS},
        "action_scale": any_rec.get("action_scale"), "versions": any_rec.get("versions"),
        "reward_scales": scales, "cells": all_cells,
        "wall_s": {"peers_training": round(t_train, 1), "ddpg_on_peer_rewards": round(t_ddpg, 1),
                   "total": round(time.perf_counter() - t0, 1)},
        "figure": str(fig.relative_to(s.run)), "table": "peers/table.csv",
    }
    write_json(s.out / "results.json", result)
    print(json.dumps({k: v for k, v in result.items() if k != "cells"}, indent=1, default=float))


if __name__ == "__main__":
    main()
