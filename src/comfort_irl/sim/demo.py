"""Demo: drive the Z course with the built-in lane keeper and plot what the paper plots.

``run_demo(out_dir)`` writes ``lat_acc.png`` (lateral acceleration against distance raced, both
measures, with the comfort threshold line and the v^2/R floor of the arcs) and ``path.png`` (the
top-down path on the track) and returns a summary dictionary.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .controller import LaneKeepingParams, lane_keeping_steer
from .env import EnvConfig, make_env

__all__ = ["run_demo", "drive_episode"]


def drive_episode(cfg: EnvConfig | None = None, seed: int = 0, policy=None) -> dict[str, np.ndarray]:
    """One episode of ``policy(obs) -> steer`` in the registered env; per-step arrays, the
    31 observations after each step included (``obs``). The default policy is
    ``lane_keeping_steer`` told the course's half width (trackPos is relative to it)."""
    env = make_env(cfg)
    if policy is None:
        params = LaneKeepingParams(half_width_m=env.unwrapped.track.half_width_m)
        policy = lambda o: lane_keeping_steer(o, params)  # noqa: E731
    obs, info = env.reset(seed=seed)
    rows: dict[str, list] = {"distRaced": [], "lat_acc_g": [], "lat_acc_proxy_g": [], "x": [info["x"]],
                             "y": [info["y"]], "reward": [], "speedX": [], "obs": []}
    success = False
    terminated = truncated = False
    while not (terminated or truncated):
        steer = np.atleast_1d(policy(obs)).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(steer)
        for k in ("distRaced", "lat_acc_g", "lat_acc_proxy_g", "x", "y"):
            rows[k].append(info[k])
        rows["reward"].append(reward)
        rows["speedX"].append(float(obs[3]))
        rows["obs"].append(np.asarray(obs, dtype=float))
        success = bool(info["success"])
    env.close()
    out = {k: np.asarray(v, dtype=float) for k, v in rows.items()}
    out["success"] = np.array(success)
    return out


def run_demo(out_dir: str | Path, cfg: EnvConfig | None = None, *, threshold_g: float, seed: int = 0) -> dict[str, Any]:
    """Drive the course with ``lane_keeping_steer`` and write the two figures into ``out_dir``.
    ``threshold_g``: the comfort threshold drawn and judged [g], the caller's (sim sits below the
    layer that defines [comfort], ``rollout.ComfortConfig``)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from .render import plot_track_path
    from .track import load_track

    cfg = cfg or EnvConfig()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ep = drive_episode(cfg, seed=seed)
    track = load_track(cfg.track)
    floor_g = track.centripetal_floor_g(cfg.target_speed_kmh)

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(ep["distRaced"], ep["lat_acc_g"], label="physical a_y = dv_y/dt + v_x r")
    ax.plot(ep["distRaced"], ep["lat_acc_proxy_g"], label="proxy Δ speedY / Δt", alpha=0.8)
    for sign in (1, -1):
        ax.axhline(sign * threshold_g, color="r", ls="--", lw=1, label=f"comfort threshold {threshold_g} g" if sign > 0 else None)
    if floor_g:
        ax.axhline(floor_g, color="0.5", ls=":", lw=1, label=f"v²/R of the arcs at {cfg.target_speed_kmh:g} km/h = {floor_g:.3f} g")
    ax.set_xlabel("distRaced [m]")
    ax.set_ylabel("lateral acceleration [g]")
    ax.set_title(f"{track.name}: built-in lane keeper at {cfg.target_speed_kmh:g} km/h")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    lat_png = out_dir / "lat_acc.png"
    fig.savefig(lat_png, dpi=120)
    plt.close(fig)
    path_png = plot_track_path(track, {"lane keeper": (ep["x"], ep["y"])}, out_dir / "path.png")
    return {
        "track": track.name,
        "success": bool(ep["success"]),
        "steps": int(len(ep["reward"])),
        "dist_raced_m": float(ep["distRaced"][-1]),
        "max_abs_lat_acc_g": float(np.max(np.abs(ep["lat_acc_g"]))),
        "max_abs_lat_acc_proxy_g": float(np.max(np.abs(ep["lat_acc_proxy_g"]))),
        "arc_floor_g": float(floor_g),
        "threshold_g": float(threshold_g),
        "comfortable": bool(np.max(np.abs(ep["lat_acc_g"])) < threshold_g),
        "figures": {"lat_acc": str(lat_png), "path": str(path_png)},
    }
