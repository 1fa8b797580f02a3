"""Train one peer (AIRL, GAIL or BC from imitation 1.0.1) on a run's expert dataset; export it.

Runs in the peers' environment (``make peers-env``); ``benchmarks/peers.py`` calls it once per
(method, seed) and judges what it writes with this project's comfort test.

    benchmarks/peers/.venv/bin/python benchmarks/peers/train.py --run RUN --method airl --seed 100 --out RUN/peers/models

Settings are those of imitation's documentation examples (AIRL and GAIL with a PPO generator,
8 envs, ``RunningNorm`` reward-net inputs; BC with its default policy for one epoch), with two
changes the comparison needs, the same for every method: the reward nets see states only
(``use_action=False``: AIRL's state-only reward g(s) + γh(s′) − h(s), so that the learned rewards
can be handed to this project's DDPG, whose rewards are r(s, s′)), and the env is seen through
``peer_env.PeerView``. The budget is ``--env-steps`` env steps of the generator (imitation
trains whole rounds of n_steps × n_envs; the steps actually taken are recorded).

Writes OUT/METHOD_seedNNN_policy.{safetensors,json}, for AIRL/GAIL also ..._reward.*, and
OUT/METHOD_seedNNN.json (wall times, env steps, settings). Prints that record as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import peer_env  # noqa: E402
import peer_models  # noqa: E402

METHODS = ("airl", "gail", "bc")
# imitation 1.0.1 docs, algorithms/airl.rst and gail.rst (PPO and trainer settings as given there)
PPO_SETTINGS = {
    "airl": dict(batch_size=64, ent_coef=0.0, learning_rate=0.0005, gamma=0.95, clip_range=0.1, vf_coef=0.1, n_epochs=5),
    "gail": dict(batch_size=64, ent_coef=0.0, learning_rate=0.0004, gamma=0.95, n_epochs=5),
}
TRAINER_SETTINGS = {
    "airl": dict(demo_batch_size=2048, gen_replay_buffer_capacity=512, n_disc_updates_per_round=16),
    "gail": dict(demo_batch_size=1024, gen_replay_buffer_capacity=512, n_disc_updates_per_round=8),
}
N_ENVS = 8
BC_EPOCHS = 1  # imitation docs, algorithms/bc.rst


def sequential_layers(seq: torch.nn.Module, prefix: str) -> list[dict]:
    """The layer list ``peer_models`` applies, read off an nn.Sequential (RunningNorm, Linear, activations)."""
    children = list(seq.named_children())
    layers: list[dict] = []
    for i, (name, mod) in enumerate(children):
        if hasattr(mod, "running_mean"):
            layers.append({"norm": f"{prefix}{name}", "eps": float(mod.eps)})
        elif isinstance(mod, torch.nn.Linear):
            nxt = children[i + 1][1] if i + 1 < len(children) else None
            act = "relu" if isinstance(nxt, torch.nn.ReLU) else "tanh" if isinstance(nxt, torch.nn.Tanh) else None
            layers.append({"linear": f"{prefix}{name}", "act": act})
        elif not isinstance(mod, (torch.nn.ReLU, torch.nn.Tanh, torch.nn.Flatten, torch.nn.Identity)) \
                and type(mod).__name__ != "SqueezeLayer":
            raise TypeError(f"{prefix}{name}: cannot export a {type(mod).__name__} layer")
    return layers


def export_policy(policy, stem: Path, meta: dict, cfg) -> None:
    """SB3 ActorCriticPolicy → policy MLP + action_net (deterministic mean action)."""
    net = policy.mlp_extractor.policy_net
    layers = sequential_layers(net, "mlp_extractor.policy_net.")
    if not layers:  # no hidden layers
        raise TypeError("policy has no policy MLP to export")
    layers.append({"linear": "action_net", "act": None})
    sd = policy.state_dict()
    keep = {k: v for k, v in sd.items() if k.startswith(("mlp_extractor.policy_net.", "action_net."))}
    norm = peer_env.state_normalizer(cfg)
    peer_models.save(stem, keep, {"kind": "policy", "layers": layers, "obs_offset": norm.offset.tolist(),
                                  "obs_scale": norm.scale.tolist(), **meta})


def export_reward(net, stem: Path, method: str, meta: dict, cfg) -> None:
    """imitation BasicRewardNet / BasicShapedRewardNet → layers (+ potential), inputs, output map."""
    base = getattr(net, "base", net)
    inputs = [k for k, used in (("state", base.use_state), ("action", base.use_action),
                                ("next_state", base.use_next_state), ("done", base.use_done)) if used]
    if "action" in inputs:
        raise TypeError("a reward net that reads actions cannot be handed to DDPG's r(s, s') interface")
    sd = net.state_dict()
    names = {id(m): n for n, m in net.named_modules()}  # the state_dict prefix of a submodule

    def layers(seq):
        return sequential_layers(seq, names[id(seq)] + ".")

    rec = {"kind": "reward", "layers": layers(base.mlp), "inputs": inputs, "output": "gail" if method == "gail" else "airl"}
    if base is not net:  # BasicShapedRewardNet: g(s) + γ (1 - done) h(s') - h(s)
        rec["potential_layers"] = layers(net.potential._potential_net)
        rec["discount"] = float(net.discount_factor)
    norm = peer_env.state_normalizer(cfg)
    peer_models.save(stem, sd, {**rec, "obs_offset": norm.offset.tolist(), "obs_scale": norm.scale.tolist(), **meta})


def build(method: str, run: str | Path, seed: int, action_scale: float, n_envs: int = N_ENVS):
    """(trainer, venv) for ``method`` on the run's env and expert dataset."""
    from imitation.data import rollout
    from imitation.data.wrappers import RolloutInfoWrapper
    from imitation.util.util import make_vec_env

    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    cfg = peer_env.run_env_config(run)
    demos = peer_env.expert_trajectories(run, action_scale)
    if method == "bc":
        from imitation.algorithms import bc

        env = peer_env.make_env(cfg, action_scale)
        trainer = bc.BC(observation_space=env.observation_space, action_space=env.action_space,
                        demonstrations=rollout.flatten_trajectories(demos), rng=rng)
        return trainer, None
    from imitation.algorithms.adversarial.airl import AIRL
    from imitation.algorithms.adversarial.gail import GAIL
    from imitation.rewards.reward_nets import BasicRewardNet, BasicShapedRewardNet
    from imitation.util.networks import RunningNorm
    from stable_baselines3 import PPO
    from stable_baselines3.ppo import MlpPolicy

    venv = make_vec_env(peer_env.ENV_ID, rng=rng, n_envs=n_envs, env_make_kwargs={"cfg": cfg},
                        max_episode_steps=cfg.max_episode_steps,
                        post_wrappers=[lambda e, _: RolloutInfoWrapper(peer_env.PeerView(e, action_scale))])
    learner = PPO(env=venv, policy=MlpPolicy, seed=seed, **PPO_SETTINGS[method])
    net_cls = BasicShapedRewardNet if method == "airl" else BasicRewardNet
    reward_net = net_cls(observation_space=venv.observation_space, action_space=venv.action_space,
                         normalize_input_layer=RunningNorm, use_action=False)
    algo = AIRL if method == "airl" else GAIL
    trainer = algo(demonstrations=demos, venv=venv, gen_algo=learner, reward_net=reward_net,
                   allow_variable_horizon=True, **TRAINER_SETTINGS[method])
    return trainer, venv


def train(method: str, run: str | Path, seed: int, out: str | Path, env_steps: int,
          action_scale: float = peer_env.DEFAULT_ACTION_SCALE, n_envs: int = N_ENVS, bc_epochs: int = BC_EPOCHS) -> dict:
    if method not in METHODS:
        raise ValueError(f"method {method!r}: expected one of {list(METHODS)}")
    torch.set_num_threads(1)
    out = Path(out)
    tag = f"{method}_seed{seed:03d}"
    t0 = time.perf_counter()
    trainer, venv = build(method, run, seed, action_scale, n_envs)
    reward_wall = 0.0
    if method == "bc":
        trainer.train(n_epochs=bc_epochs, progress_bar=False)
        reward_wall = None
        steps, policy = 0, trainer.policy
        settings = {"n_epochs": bc_epochs, "policy": type(policy).__name__}
    else:
        train_disc = trainer.train_disc

        def timed(*a, **k):  # the discriminator (= reward) updates alone
            nonlocal reward_wall
            t = time.perf_counter()
            try:
                return train_disc(*a, **k)
            finally:
                reward_wall += time.perf_counter() - t

        trainer.train_disc = timed
        trainer.train(env_steps)
        steps, policy = int(trainer.gen_algo.num_timesteps), trainer.gen_algo.policy
        settings = {"ppo": PPO_SETTINGS[method], "trainer": TRAINER_SETTINGS[method], "n_envs": n_envs,
                    "gen_train_timesteps": int(trainer.gen_train_timesteps), "reward_net_use_action": False}
        venv.close()
    wall = time.perf_counter() - t0
    meta = {"method": method, "seed": seed, "action_scale": action_scale, "name": tag}
    cfg = peer_env.run_env_config(run)
    export_policy(policy, out / f"{tag}_policy", meta, cfg)
    if method != "bc":
        export_reward(trainer._reward_net if method == "gail" else trainer.reward_train, out / f"{tag}_reward", method, meta, cfg)
    import imitation
    import stable_baselines3

    rec = {"method": method, "seed": seed, "env_steps": steps, "env_step_budget": env_steps, "wall_s": round(wall, 2),
           "reward_wall_s": None if reward_wall is None else round(reward_wall, 2), "action_scale": action_scale,
           "settings": settings, "versions": {"imitation": imitation.__version__, "stable_baselines3": stable_baselines3.__version__,
                                              "gymnasium": peer_env.gym.__version__, "torch": torch.__version__}}
    text = json.dumps(rec, indent=1)
    peer_models._atomic_write(out / f"{tag}.json", lambda p: Path(p).write_text(text))
    return rec


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", required=True)
    p.add_argument("--method", required=True, choices=METHODS)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--env-steps", type=int, default=120_000)
    p.add_argument("--action-scale", type=float, default=peer_env.DEFAULT_ACTION_SCALE)
    p.add_argument("--n-envs", type=int, default=N_ENVS)
    a = p.parse_args(argv)
    print(json.dumps(train(a.method, a.run, a.seed, a.out, a.env_steps, a.action_scale, a.n_envs)))


if __name__ == "__main__":
    main()
