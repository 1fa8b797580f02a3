"""``comfort-irl drive`` (the built-in simulator with its lane keeper, figures written) and
``comfort-irl serve`` (the built-in simulator as an SCR server on UDP, 127.0.0.1 by default)."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from .command import error
from .options import Command, nonnegative_int, out_dir, port, positive_float, positive_int, track


def _drive_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=out_dir, default="runs/drive", help="output folder (default runs/drive)")
    p.add_argument("--track", type=track, default="zcourse", help="track name or track TOML file (default zcourse)")


def _drive(args: argparse.Namespace) -> int:
    from ..rollout.comfort import ComfortConfig
    from ..sim.demo import run_demo
    from ..sim.env import EnvConfig
    from ..sim.track import load_track

    env = EnvConfig(track=args.track)
    need = math.ceil(1.5 * load_track(args.track).length_m / (env.target_speed_kmh / 3.6) / env.control_dt)
    env = EnvConfig(track=args.track, max_episode_steps=max(env.max_episode_steps, need))  # long courses
    # the [comfort] default: drive has no run, so no configured criterion
    print(json.dumps(run_demo(Path(args.out), env, threshold_g=ComfortConfig().threshold_g), indent=2, default=str))
    return 0


def _serve_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--track", type=track, default="zcourse", help="track name or track TOML file (default zcourse)")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=port, default=3001, help="base UDP port; car i listens on port + i")
    p.add_argument("--num-cars", type=positive_int, default=1)
    p.add_argument("--target-speed", type=positive_float, default=None, help="target speed of the built-in env [km/h] (episode start speed)")
    p.add_argument("--max-steps", type=positive_int, default=None, help="stop after this many control steps per car (default: run until killed)")
    p.add_argument("--reply-timeout", type=positive_float, default=None,
                   help="seconds the server waits for a client's reply before stepping with the last controls "
                        "(default 0.01 as TORCS's scr_server; use ~1 when a learning client pauses for updates)")
    p.add_argument("--client-timeout", type=positive_float, default=None, help="seconds of silence after which a car is parked (default 5)")
    p.add_argument("--seed", type=nonnegative_int, default=None, help="seed of the episode starts (car i uses seed + i)")


def _serve(args: argparse.Namespace) -> int:
    import logging

    from ..scr.server import serve
    from ..sim.env import EnvConfig

    if args.port and args.port + args.num_cars - 1 > 65535:
        return error(f"argument --port/--num-cars: car i listens on port + i, so port + num-cars - 1 must be "
                     f"<= 65535; got --port {args.port} with --num-cars {args.num_cars}")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    kwargs = {"track": args.track, "port": args.port, "host": args.host, "num_cars": args.num_cars}
    for arg, key in (("max_steps", "max_steps"), ("reply_timeout", "reply_timeout_s"),
                     ("client_timeout", "client_timeout_s"), ("seed", "seed")):
        if getattr(args, arg) is not None:
            kwargs[key] = getattr(args, arg)
    if args.target_speed is not None:
        kwargs["env_config"] = EnvConfig(track=args.track, target_speed_kmh=args.target_speed)
    serve(**kwargs)
    return 0


COMMANDS = (
    Command("drive", "drive a course with the built-in lane-keeping controller; write figures", _drive_arguments, _drive),
    Command("serve", "serve the built-in simulator over the SCR protocol (UDP)", _serve_arguments, _serve),
)
