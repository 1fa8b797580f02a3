"""Benchmark of the SCR bridge over loopback; prints one JSON object.

Control steps per second for ONE client driving our SCR server (``python -m
comfort_irl.scr.server``, a separate process, as TORCS would be):

  * ``raw``: a bare client written with the codec (parse state, format controls, UDP);
  * ``env``: ``SCRClientEnv`` (the full Gymnasium step: controller, reward, a_y estimate);
  * ``builtin_env``: the built-in ``ZCourseEnv`` in this process, for scale.

Each mode drives whole episodes (lane keeper, restart between episodes) for ``--steps``
control steps. The reply timeout of the server is 1 s, so no step is ever taken without the
client's controls: the figure is the protocol's round trip, not TORCS's 10 ms pacing.

Usage: .venv/bin/python benchmarks/scr.py [--steps 3000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import time

import numpy as np


def bench_raw(port: int, steps: int) -> float:
    from comfort_irl.scr import codec
    from comfort_irl.scr.codec import CarControl
    from comfort_irl.sim import lane_keeping_steer

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(10.0)
    addr = ("127.0.0.1", port)

    def identify():
        sock.sendto(codec.format_init(), addr)
        while codec.server_event(sock.recv(65536)) != "identified":
            pass
        return codec.parse_state(sock.recv(65536))

    state = identify()
    t0 = time.perf_counter()
    done = 0
    while done < steps:
        obs = state.observation()
        ctrl = CarControl(accel=0.2, gear=int(obs[1]) or 1, steer=float(lane_keeping_steer(obs)))
        sock.sendto(codec.format_control(ctrl), addr)
        msg = sock.recv(65536)
        done += 1
        event = codec.server_event(msg)
        if event is not None:  # the race is over (the final state came just before)
            state = identify()
            continue
        state = codec.parse_state(msg)
        if abs(state.trackPos) > 1:
            sock.sendto(codec.format_control(CarControl(meta=1)), addr)
            while codec.server_event(sock.recv(65536)) not in ("restart", "shutdown"):
                pass
            state = identify()
    dt = time.perf_counter() - t0
    sock.sendto(codec.format_control(CarControl(meta=1)), addr)
    sock.close()
    return steps / dt


def bench_env(make, steps: int) -> float:
    from comfort_irl.sim import lane_keeping_steer

    env = make()
    obs, _ = env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        obs, _, te, tr, _ = env.step(np.array([lane_keeping_steer(obs)], dtype=np.float32))
        if te or tr:
            obs, _ = env.reset()
    dt = time.perf_counter() - t0
    env.close()
    return steps / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=3, help="runs per mode; best and median are reported")
    args = ap.parse_args()

    from comfort_irl.scr.client_env import make_scr_env
    from comfort_irl.scr.connection import free_udp_port
    from comfort_irl.sim import EnvConfig, make_env

    cfg = EnvConfig()
    port = free_udp_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "comfort_irl.scr.server", "--port", str(port), "--reply-timeout", "1.0",
         "--client-timeout", "60"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        uri = f"scr://127.0.0.1:{port}"
        # the first identification waits for the server process to start (kernel compile)
        warm = make_scr_env(uri, cfg, connect_timeout_s=120.0)
        warm.reset()
        warm.close()
        raw, env = [], []
        for _ in range(args.repeats):
            raw.append(bench_raw(port, args.steps))
            env.append(bench_env(lambda: make_scr_env(uri, cfg, connect_timeout_s=30.0), args.steps))
    finally:
        server.terminate()
        server.wait(10)
    builtin = [bench_env(lambda: make_env(cfg), args.steps) for _ in range(args.repeats)]

    def summary(xs):
        return {"best": round(max(xs), 1), "median": round(float(np.median(xs)), 1)}

    print(json.dumps({
        "benchmark": "scr_loopback_one_client",
        "steps": args.steps,
        "repeats": args.repeats,
        "control_steps_per_s": {"raw": summary(raw), "env": summary(env), "builtin_env": summary(builtin)},
        "server": "python -m comfort_irl.scr.server (separate process), reply timeout 1 s",
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "note": "shared 2-core machine: lower bounds",
    }, indent=2))


if __name__ == "__main__":
    main()
