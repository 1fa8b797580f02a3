"""Train Stable-Baselines3's TD3 on a run's learned reward, then judge its comfort.

    python examples/sb3_td3_judged.py --run RUN [--steps 20000] [--seeds 0,1,2] [--out runs/td3_judged]

The learned reward r(s, s') of RUN/irl/reward_model reaches TD3 through ``ShapedRewardWrapper``
(the env's own reward is replaced); ``judge_policy`` then drives TD3's deterministic policy down
the course and applies the same comfort test and measures as the pipeline's stages. Both run on
RUN's env settings (its config.json: course, state, simulator set-up), else ``EnvConfig()``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import gymnasium as gym

from comfort_irl.irl import RewardModel, ShapedRewardWrapper
from comfort_irl.layout import RunLayout
from comfort_irl.pipeline.config import load_run_config
from comfort_irl.rollout import judge_policy
from comfort_irl.sim import ENV_ID, EnvConfig


def train_and_judge(run: str, steps: int, seeds: tuple[int, ...], out: str | None = None, seed: int = 0) -> dict:
    from stable_baselines3 import TD3

    env_config = load_run_config(run).env if (Path(run) / "config.json").exists() else EnvConfig()
    model = RewardModel.load(RunLayout(run).require_reward_model())
    env = ShapedRewardWrapper(gym.make(ENV_ID, cfg=env_config, max_episode_steps=env_config.max_episode_steps), model)
    td3 = TD3("MlpPolicy", env, seed=seed, learning_starts=min(1000, steps // 2), verbose=0)
    td3.learn(total_timesteps=steps)
    return judge_policy(td3, env_config, seeds=seeds, out=out)  # TD3's deterministic predict drives


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", required=True, help="a run directory with a trained reward model")
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--seeds", default="0", help="comma-separated judging seeds")
    ap.add_argument("--out", default=None, help="folder for judge.json and figures")
    a = ap.parse_args()
    res = train_and_judge(a.run, a.steps, tuple(int(s) for s in a.seeds.split(",")), a.out)
    print(json.dumps({k: res[k] for k in ("comfortable", "finished", "n", "median_max_lat_acc_g")}, indent=2))


if __name__ == "__main__":
    main()
