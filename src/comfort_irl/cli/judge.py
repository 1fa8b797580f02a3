"""``comfort-irl judge --policy PATH``: drive a saved policy down a course and judge its comfort
(``rollout.judge_policy``: every comfort measure, the ISO 2631-1 band, a figure per seed)."""

from __future__ import annotations

import argparse
import json
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from .options import Command, out_dir, seed_list, simulator, track
from .torcs_session import torcs_port


def _unit_fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = -1.0
    if not 0 <= v <= 1:
        raise argparse.ArgumentTypeError(f"expected a steering-noise half-width in [0, 1], got {text!r}")
    return v


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", required=True, help="a saved policy: the stem of POLICY.json + POLICY.safetensors "
                                                   "(e.g. RUN/shaped/policy_seed100)")
    p.add_argument("--track", type=track, default="zcourse", help="track name or track TOML file (default zcourse)")
    p.add_argument("--simulator", type=simulator, default="builtin",
                   help="builtin (default), scr://HOST:PORT (an SCR server you run) or torcs[:PORT] (the command starts a "
                        "single-car TORCS race on the course, 127.0.0.1:PORT, default 3001; build it first: comfort-irl torcs build)")
    p.add_argument("--torcs-dir", default=None, help="local TORCS dir for --simulator torcs (default: comfort-irl torcs build's)")
    p.add_argument("--dynamics", choices=("nominal", "torcs"), default=None,
                   help="the built-in simulator's set-up (EnvConfig.dynamics; default: the policy's run's, else nominal)")
    p.add_argument("--seeds", type=seed_list, default=[0], help="comma-separated rollout seeds (default 0)")
    p.add_argument("--steer-noise", type=_unit_fraction, default=0.0,
                   help="half-width of uniform noise on the policy's steering (default 0: deterministic)")
    p.add_argument("--frames", type=int, default=None,
                   help="env.frames of the state (default: the policy's run's, RUN/config.json, else what the policy reads)")
    p.add_argument("--frame-encoding", choices=("stack", "delta"), default=None,
                   help="env.frame_encoding (default: the policy's run's, else stack)")
    p.add_argument("--out", type=out_dir, default=None, help="folder for judge.json and the figures (default: none written)")


def _run(args: argparse.Namespace) -> int:
    import dataclasses
    import math

    from ..agents.policy import Policy
    from ..rollout import ComfortConfig, judge_policy
    from ..sim.env import EnvConfig
    from ..sim.track import load_track

    stem = Path(args.policy).with_suffix("") if args.policy.endswith((".json", ".safetensors")) else Path(args.policy)
    if not stem.with_suffix(".json").is_file():
        raise FileNotFoundError(f"{stem}.json: no saved policy there (expected POLICY.json + POLICY.safetensors, "
                                f"e.g. RUN/shaped/policy_seed100)")
    policy = Policy.load(stem)
    run_env = _run_env(stem)
    frames = args.frames or run_env.get("frames") or max(1, policy.normalizer.dim // 31)
    encoding = args.frame_encoding or run_env.get("frame_encoding") or "stack"
    dynamics = args.dynamics or run_env.get("dynamics") or "nominal"
    port = torcs_port(args.simulator)
    address = args.simulator if port is None else f"scr://127.0.0.1:{port}"
    env = EnvConfig(track=args.track, simulator=address, frames=frames, frame_encoding=encoding, dynamics=dynamics)
    need = math.ceil(1.5 * load_track(args.track).length_m / (env.target_speed_kmh / 3.6) / env.control_dt)
    env = dataclasses.replace(env, max_episode_steps=max(env.max_episode_steps, need))  # long courses
    with _torcs_race(args, port):
        res = judge_policy(policy, env, seeds=args.seeds, steer_noise=args.steer_noise, comfort=ComfortConfig(), out=args.out)
    keys = ("seed", "success", "comfortable", "max_lat_acc_g", "max_lat_acc_proxy_g", "distance_m")
    print(json.dumps({"policy": str(stem), "track": args.track, "simulator": args.simulator, "dynamics": dynamics,
                      "comfortable": res["comfortable"], "finished": res["finished"],
                      "n": res["n"], "runs": [{**{k: r[k] for k in keys}, "iso2631_band": r["measures"].get("iso2631_band")}
                                              for r in res["runs"]],
                      **({"out": str(Path(args.out) / "judge.json")} if args.out else {})}, indent=2))
    return 0


@contextmanager
def _torcs_race(args: argparse.Namespace, port: int | None) -> Iterator[None]:
    """With --simulator torcs[:PORT], one single-car TORCS race on the course for the judge's runs
    (its output under --out/torcs, else a temporary folder), stopped when they end."""
    if port is None:
        yield
        return
    import tempfile

    from ..torcs.install import TorcsError, load_install
    from ..torcs.race import course_server
    from .torcs_session import REPLY_TIMEOUT_MS

    try:
        inst = load_install(args.torcs_dir)
    except (TorcsError, FileNotFoundError) as exc:
        raise TorcsError(f"--simulator torcs: {exc}") from None
    with tempfile.TemporaryDirectory(prefix="comfort-irl-judge-") as tmp:
        race_dir = Path(args.out) / "torcs" if args.out else Path(tmp)
        with course_server(inst, args.track, race_dir, port=port, reply_timeout_ms=REPLY_TIMEOUT_MS):
            yield


def _run_env(stem: Path) -> dict:
    """The ``env`` section of the run a policy was saved in (RUN/STAGE/policy_TAG), if any."""
    config = stem.parent.parent / "config.json"
    if not config.is_file():
        return {}
    return dict(json.loads(config.read_text()).get("env") or {})


COMMANDS = (Command("judge", "drive a saved policy and judge its comfort (every measure, the ISO 2631-1 band, figures)",
                    _arguments, _run),)
