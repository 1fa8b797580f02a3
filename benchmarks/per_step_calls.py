"""Per-call cost of the two small network calls of every shaped-stage env step and course run, the
way the code makes them (direct kernel calls) against the same networks' ``nn.Module`` calls;
prints one JSON object.

  * ``transition_reward``: the learned reward on a 4-row batch (the shaped stage's 4 cars), on
    the paper's IRL networks (31-24-12-6-1, SELU, dropout; random weights: the cost does not depend
    on them);
  * ``policy``: a one-row call of the shaped stage's actor (64x64 ReLU, mirror, ±0.05).

Rounds alternate between the two ways in one process; the ratio reported is the median of the
per-round ratios. The outputs of both ways are compared bit for bit.

  python benchmarks/per_step_calls.py --rounds 7
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def _time(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--calls", type=int, default=2000, help="calls per round and way")
    args = ap.parse_args()

    import numpy as np
    import torch

    from comfort_irl.agents.networks import Actor
    from comfort_irl.agents.policy import Policy
    from comfort_irl.irl import RewardModel
    from comfort_irl.irl.networks import architecture, build_networks
    from comfort_irl.pipeline.shaped import ShapedConfig
    from comfort_irl.rollout import ObsNormalizer
    from comfort_irl.sim.observation import mirror_map

    torch.set_num_threads(1)
    torch.manual_seed(0)
    arch = architecture(31)
    nets = build_networks(arch)
    norm = ObsNormalizer.torcs()
    model = RewardModel(*(nets[k] for k in ("density_ratio_net", "state_cost_net", "state_value_net")), gamma=0.99,
                        normalizer=norm, architecture=arch)
    cfg = ShapedConfig().ddpg
    perm, sign = mirror_map()
    actor = Actor(31, 1, tuple(cfg.hidden_sizes), cfg.activation, action_scale=cfg.action_scale, mirror=(perm, sign, (-1.0,)))
    policy = Policy(actor, norm)

    rng = np.random.default_rng(0)
    s = (rng.standard_normal((4, 31)) * 10).astype(np.float32)
    s2, term = s + 0.1, np.zeros(4, bool)
    obs = rng.standard_normal(31) * 10

    def reward_modules():
        with torch.inference_mode():
            x, x2 = (torch.from_numpy(norm(a)) for a in (s, s2))
            v = model.state_value_net(torch.cat([x, x2]))[:, 0]
            q = model.state_cost_net(x)[:, 0]
            r = -(q + model.gamma * v[4:] - v[:4])
        return r.numpy() + np.float32(model.step_offset)

    def policy_modules():
        x = torch.from_numpy(norm(obs.reshape(1, -1)))
        with torch.no_grad():
            out = actor.net(x)
            pre = 0.5 * (out + actor.mirror_act_sign * actor.net(actor.mirror_obs(x)))
            return (actor.action_scale * torch.tanh(pre)).numpy()[0]

    pairs = {"transition_reward": (reward_modules, lambda: model.transition_reward(s, s2, term)),
             "policy": (policy_modules, lambda: policy(obs))}
    out: dict = {"rounds": args.rounds, "calls": args.calls}
    for name, (modules, direct) in pairs.items():
        same = bool(np.array_equal(modules(), direct()))
        _time(modules, 200), _time(direct, 200)
        mod_us, dir_us = [], []
        for _ in range(args.rounds):
            mod_us.append(_time(modules, args.calls))
            dir_us.append(_time(direct, args.calls))
        out[name] = {"same_bits": same, "module_calls_us": round(statistics.median(mod_us), 1),
                     "direct_us": round(statistics.median(dir_us), 1),
                     "ratio_modules_over_direct": round(statistics.median(m / d for m, d in zip(mod_us, dir_us)), 2)}
    import os

    out["load"] = os.getloadavg()[0]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
