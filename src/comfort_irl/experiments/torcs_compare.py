"""Built-in simulator against real TORCS 1.3.7 (``comfort-irl torcs compare``).

The drive: each expert of a run (RUN/experts/expert_XX) drives the course once per noise level
(the paper's ±0.01 expert and ±0.2 baseline steering noise, uniform) with the same rollout seed
in both simulators (``rollout_course``: the same noise sequence per control step), in the
built-in env and through ``SCRClientEnv`` on TORCS (our comfort_scr robot, the exported course,
rolling start to 80 km/h at the line, reply timeout 1 s). Per trajectory: finished, distance,
max |a_y| proxy and physical (after the 1 s start transient), and the RMS difference of the
lateral position (trackPos × half width) along distRaced over the distance both drove.

The shaped drive (``--shaped``): each reported policy of the shaped stage (RUN/shaped/policy_TAG)
drives its deterministic course run as the stage judged it (no noise, rollout seed = its training
seed) in both simulators, judged by the run's comfort test: the comfortable counts built-in
(driven again, beside the count the stage reported) and in TORCS.

The TORCS run: a run reproduced on TORCS (``comfort-irl reproduce --simulator scr://...``)
carries Table III, the datasets, the shaped stage and the controls from TORCS data in its
results.json; ``--torcs-run`` copies those numbers beside the drive, so that the report of RUN
shows them beside its own (``analysis.sections.torcs_blocks``).

Everything goes to ``RUN/torcs/``: compare.json (written atomically), the races' output under
race/; the overlay figure to ``RUN/figures/torcs_vs_builtin.png``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..analysis.sections import TORCS_COMPARE
from ..io import ArtifactError, read_json, write_json
from ..sim.observation import IDX_TRACK_POS, IDX_Z

__all__ = ["COMPARE_JSON", "FIGURE", "NOISE", "trajectory_metrics", "lateral_rms", "summarize_drive", "drive_experts",
           "plot_overlay", "torcs_run_entry", "run_compare", "expert_stems", "shaped_stems", "drive_shaped",
           "summarize_shaped"]

COMPARE_JSON = TORCS_COMPARE  # the file the report's section reads
FIGURE = "figures/torcs_vs_builtin.png"
NOISE = {"expert": 0.01, "baseline": 0.2}  # the paper's steering noise per class
SIMS = ("builtin", "torcs")
INDICES = ("accuracy", "recall", "precision", "specificity", "f_score")  # Table III as the report shows it
REPLY_TIMEOUT_MS = 1000.0


def trajectory_metrics(t) -> dict[str, Any]:
    """finished, distance, steps, max |a_y| proxy and physical after the 1 s start transient."""
    from ..rollout.comfort import max_abs_after

    dt = float(t.meta.get("control_dt_s", 0.02))
    return {"finished": bool(t.success), "distance_m": round(float(t.dist_raced[-1]), 2), "steps": int(t.num_steps),
            "max_abs_ay_proxy_g": _r4(max_abs_after(t.lat_acc_proxy_g, dt)),
            "max_abs_ay_physical_g": _r4(max_abs_after(t.lat_acc_g, dt))}


def _r4(x: float) -> float | None:
    """Rounded to 4 digits; None for NaN (no a_y where no track geometry, no distance both covered)."""
    return None if x is None or not math.isfinite(x) else round(float(x), 4)


def lateral_rms(a, b, half_width: float) -> float:
    """RMS of the lateral-position difference [m] on a 0.5 m grid of the distRaced both covered
    (NaN when they share less than 1 m)."""
    da, ya = np.asarray(a.dist_raced), np.asarray(a.observations)[1:, IDX_TRACK_POS] * half_width
    db, yb = np.asarray(b.dist_raced), np.asarray(b.observations)[1:, IDX_TRACK_POS] * half_width
    lo, hi = max(da[0], db[0], 0.0), min(da[-1], db[-1])
    if hi - lo < 1.0:
        return float("nan")
    grid = np.arange(lo, hi, 0.5)
    return float(np.sqrt(np.mean((np.interp(grid, da, ya) - np.interp(grid, db, yb)) ** 2)))


def _nanmedian(values: Sequence[float]) -> float | None:
    v = np.asarray(values, dtype=float)
    return None if not np.isfinite(v).any() else round(float(np.nanmedian(v)), 4)


def summarize_drive(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per class: n, finished per simulator, median distance and max |a_y| (physical, proxy) per
    simulator, median RMS lateral difference (None where no value is finite)."""
    out: dict[str, Any] = {}
    for cls in NOISE:
        sel = [r for r in rows if r["class"] == cls]
        if not sel:
            continue
        med = {key: {s: _nanmedian([r[s][key] for r in sel]) for s in SIMS}
               for key in ("distance_m", "max_abs_ay_proxy_g", "max_abs_ay_physical_g")}
        out[cls] = {"n": len(sel), "finished": {s: sum(bool(r[s]["finished"]) for r in sel) for s in SIMS},
                    "median_distance_m": med["distance_m"], "median_max_abs_ay_proxy_g": med["max_abs_ay_proxy_g"],
                    "median_max_abs_ay_physical_g": med["max_abs_ay_physical_g"],
                    "median_rms_lateral_diff_m": _nanmedian([r["rms_lateral_diff_m"] for r in sel])}
    return out


class _ZShifted:
    """A policy that reads z − shift (the benchmark's diagnostic ``--policy-z-shift`` only)."""

    def __init__(self, policy, shift: float) -> None:
        self.policy, self.shift = policy, shift

    def __call__(self, obs):
        o = np.array(obs, dtype=np.float32, copy=True)
        o[..., IDX_Z] -= self.shift
        return self.policy(o)


def expert_stems(run: Path, count: int) -> list[Path]:
    """The first ``count`` RUN/experts/expert_XX stems; an error naming the folder if there are none."""
    stems = sorted(p.with_suffix("") for p in (run / "experts").glob("expert_*.safetensors"))[:count]
    if not stems:
        raise ArtifactError(f"{run / 'experts'}: no expert_*.safetensors (train the experts first: "
                            f"`comfort-irl train-experts --out {run}`)")
    return stems


def drive_experts(stems: Sequence[Path], env_config, install, race_dir: Path, *, port: int, seed: int = 0,
                  policy_z_shift: float = 0.0, log: Callable[[str], None] = lambda line: None
                  ) -> tuple[list[dict[str, Any]], dict[tuple[str, str], tuple[Any, Any]]]:
    """Drive every expert at both noise levels in the built-in env and in TORCS (one single-car
    race on ``port``, output under ``race_dir``); expert k uses rollout seed ``seed + k`` in both.
    Returns the per-trajectory rows and the trajectory pairs by (expert, class)."""
    from ..agents.policy import Policy
    from ..rollout import rollout_course
    from ..sim.track import load_track
    from ..torcs.race import course_server

    half = load_track(env_config.track).half_width_m
    builtin_cfg = dataclasses.replace(env_config, simulator="builtin")
    torcs_cfg = dataclasses.replace(env_config, simulator=f"scr://127.0.0.1:{port}")
    rows, pairs = [], {}
    with course_server(install, env_config.track, race_dir, port=port, reply_timeout_ms=REPLY_TIMEOUT_MS):
        for k, stem in enumerate(stems):
            policy = Policy.load(stem)
            torcs_policy = policy if not policy_z_shift else _ZShifted(policy, policy_z_shift)
            for cls, w in NOISE.items():
                s = seed + k
                tb = rollout_course(policy, builtin_cfg, seed=s, steer_noise=w)[0]
                tt = rollout_course(torcs_policy, torcs_cfg, seed=s, steer_noise=w)[0]
                pairs[(stem.name, cls)] = (tb, tt)
                rows.append({"expert": stem.name, "class": cls, "noise": w, "seed": s, "builtin": trajectory_metrics(tb),
                             "torcs": trajectory_metrics(tt), "rms_lateral_diff_m": _r4(lateral_rms(tb, tt, half))})
                log(f"{stem.name} {cls}: built-in {rows[-1]['builtin']['distance_m']} m, "
                    f"TORCS {rows[-1]['torcs']['distance_m']} m")
    return rows, pairs


def shaped_stems(run: Path) -> list[Path]:
    """The shaped stage's reported policies (RUN/shaped/policy_TAG stems, in tag order)."""
    stems = sorted(p.with_suffix("") for p in (run / "shaped").glob("policy_*.safetensors"))
    if not stems:
        raise ArtifactError(f"{run / 'shaped'}: no policy_*.safetensors (run the shaped stage first: "
                            f"`comfort-irl train-shaped --run {run}`)")
    return stems


def drive_shaped(stems: Sequence[Path], env_config, comfort, install, race_dir: Path, *, port: int,
                 log: Callable[[str], None] = lambda line: None) -> list[dict[str, Any]]:
    """Each policy's deterministic course run, as the shaped stage judged it (no noise, rollout
    seed = the seed it was trained with, from its saved evaluation), in the built-in env and in
    TORCS (one single-car race on ``port``), each judged by ``comfort``. One row per policy, with
    the evaluation the stage reported beside."""
    from ..agents.policy import Policy
    from ..pipeline.shaped import judge
    from ..sim.track import load_track
    from ..torcs.race import course_server

    half = load_track(env_config.track).half_width_m
    cfgs = {"builtin": dataclasses.replace(env_config, simulator="builtin"),
            "torcs": dataclasses.replace(env_config, simulator=f"scr://127.0.0.1:{port}")}
    rows = []
    with course_server(install, env_config.track, race_dir, port=port, reply_timeout_ms=REPLY_TIMEOUT_MS):
        for stem in stems:
            reported = read_json(stem.with_suffix(".json")).get("evaluation") or {}
            if "seed" not in reported:
                raise ArtifactError(f"{stem.with_suffix('.json')}: no evaluation.seed (a policy saved by the shaped stage "
                                    "was expected)")
            policy, seed = Policy.load(stem), int(reported["seed"])
            row: dict[str, Any] = {"policy": stem.name, "seed": seed,
                                   "reported": {k: reported.get(k) for k in ("success", "comfortable", "max_lat_acc_g")}}
            trajs = {}
            for sim, cfg in cfgs.items():  # the stage's own judgement, on each simulator
                m, trajs[sim] = judge(policy, cfg, seed, comfort.threshold_g, comfort.measure, {"id": stem.name, "seed": seed})
                row[sim] = {k: m[k] for k in ("success", "comfortable", "max_lat_acc_g", "distance_m")}
            row["rms_lateral_diff_m"] = _r4(lateral_rms(trajs["builtin"], trajs["torcs"], half))
            rows.append(row)
            log(f"{stem.name}: built-in {'comfortable' if row['builtin']['comfortable'] else 'not comfortable'} "
                f"({row['builtin']['max_lat_acc_g']:.3f} g), TORCS "
                f"{'comfortable' if row['torcs']['comfortable'] else 'not comfortable'} "
                f"({row['torcs']['max_lat_acc_g']:.3f} g, {row['torcs']['distance_m']:.0f} m)")
    return rows


def summarize_shaped(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Counts (finished, comfortable) as reported and per simulator, the median max |a_y| per
    simulator, the median RMS lateral difference, and how many policies' verdicts differ."""
    def med(vals):
        return _nanmedian([v for v in vals if v is not None])

    out: dict[str, Any] = {"n": len(rows)}
    for src in ("reported", *SIMS):
        out[src] = {"finished": sum(bool(r[src].get("success")) for r in rows),
                    "comfortable": sum(bool(r[src].get("comfortable")) for r in rows),
                    "median_max_lat_acc_g": med([r[src].get("max_lat_acc_g") for r in rows])}
    out["verdicts_differ"] = sum(bool(r["builtin"]["comfortable"]) != bool(r["torcs"]["comfortable"]) for r in rows)
    out["median_rms_lateral_diff_m"] = _nanmedian([r["rms_lateral_diff_m"] for r in rows])
    return out


def plot_overlay(pairs: Mapping[tuple[str, str], tuple[Any, Any]], expert: str, half_width: float, track: str,
                 path: Path) -> Path:
    """Lateral position along distRaced of one expert's runs, both noise levels, both simulators."""
    from ..rollout.figures import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for ax, cls in zip(axes, NOISE):
        tb, tt = pairs[(expert, cls)]
        for t, label, style in ((tb, "built-in", "-"), (tt, "TORCS 1.3.7", "--")):
            ax.plot(t.dist_raced, np.asarray(t.observations)[1:, IDX_TRACK_POS] * half_width, style, label=label)
        ax.axhline(half_width, color="k", lw=0.5), ax.axhline(-half_width, color="k", lw=0.5)
        ax.set_ylabel(f"lateral position [m]\n{cls} (noise {NOISE[cls]})")
        ax.legend(loc="upper right")
    axes[-1].set_xlabel("distRaced [m]")
    fig.suptitle(f"{expert}, same noise seed: built-in vs TORCS on {track}")
    return save_figure(fig, path)


def _split_entry(c: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {k: c[k] for k in ("matrix", "n") if k in c}
    for conv in ("indices_paper_convention", "indices_textbook"):
        if conv in c:
            out[conv] = {k: c[conv][k] for k in INDICES if k in c[conv]}
    return out


def _summary_entry(sm: Mapping[str, Any]) -> dict[str, Any]:
    return {k: sm[k] for k in ("success_rate", "comfort_rate", "max_lat_acc_g", "max_lat_acc_proxy_g") if k in sm}


def torcs_run_entry(trun: Path, course: Mapping[str, Any]) -> dict[str, Any]:
    """The TORCS run's numbers the report sets beside the built-in run's: Table III (training
    and held-out data, both conventions where present), transitions per class, the shaped
    stage's summary and seeds, the controls' conditions; its path, profile and config digest.
    ``course`` (track, length_m, target_speed_kmh) is RUN's: a TORCS run of another course is refused."""
    path = trun / "results.json"
    if not path.exists():
        raise ArtifactError(f"{path}: no results.json in the TORCS run (run `comfort-irl reproduce --simulator "
                            f"scr://127.0.0.1:PORT --out {trun}` against `comfort-irl torcs serve` first)")
    r = read_json(path)
    tc = r.get("course") or {}
    for key in ("track", "length_m", "target_speed_kmh"):
        if key not in tc:
            if key == "track":
                raise ArtifactError(f"{path}: course.track missing (expected the run's course, {course['track']!r})")
            continue
        a, b = tc[key], course[key]
        same = a == b if isinstance(a, str) else abs(float(a) - float(b)) <= 1e-6 * max(1.0, abs(float(b)))
        if not same:
            raise ArtifactError(f"{path}: course.{key} is {a!r}, the built-in run's is {b!r}; compare runs of one course")
    try:
        clf = r["classifier"]
        ds = r["datasets"]
        table3 = {split: _split_entry(clf[split]) for split in ("train", "heldout") if clf.get(split)}
        datasets = {c: {"episodes": ds[c]["episodes"], "transitions": ds[c]["transitions"],
                        **({"comfort_rate": ds[c]["comfort_rate"]} if "comfort_rate" in ds[c] else {})}
                    for c in ("expert", "baseline")}
        sh = r["shaped"]
        shaped = {"summary": _summary_entry(sh["summary"]),
                  "seeds": [{k: s.get(k) for k in ("seed", "success", "comfortable", "max_lat_acc_g", "max_lat_acc_proxy_g")}
                            for s in sh.get("seeds", [])]}
        controls = [{"trainer": c["trainer"], "reward": c["reward"], "n": c["n"], "summary": _summary_entry(c["summary"])}
                    for c in (r.get("controls") or {}).get("conditions", [])]
    except (KeyError, TypeError) as exc:
        raise ArtifactError(f"{path}: field {exc} missing (expected classifier.train, datasets.expert/baseline, "
                            f"shaped.summary and controls.conditions as comfort-irl analyse writes them)") from exc
    if "train" not in table3:
        raise ArtifactError(f"{path}: classifier.train missing (Table III on the training data)")
    simulator = _config_simulator(trun)
    if simulator == "builtin":
        raise ArtifactError(f"{trun / 'config.json'}: env.simulator is 'builtin': --torcs-run expects a run reproduced "
                            f"on TORCS (env.simulator scr://HOST:PORT)")
    return {"path": str(trun), "config_hash": r.get("config_hash"), "profile": r.get("profile"),
            "simulator": simulator, "created": r.get("created"), "course": dict(tc),
            "table3": table3, "datasets": datasets, "shaped": shaped, **({"controls": controls} if controls else {})}


def _config_simulator(run: Path) -> str | None:
    cfg = run / "config.json"
    if not cfg.exists():
        return None
    return (read_json(cfg).get("env") or {}).get("simulator")


def run_compare(run_dir: str | Path, *, torcs_run: str | Path | None = None, local_dir: str | Path | None = None,
                torcs_src: str | Path | None = None, experts: int = 10, port: int = 3601, seed: int = 0,
                drive: bool = True, shaped: bool = False, log: Callable[[str], None] = lambda line: None) -> dict[str, Any]:
    """Drive (unless ``drive`` is False: the existing drive part of compare.json is kept; with
    ``shaped`` the shaped stage's policies too, else their existing part is kept), copy
    the TORCS run's numbers (``torcs_run``; else the existing ones are kept), write
    RUN/torcs/compare.json and, after a drive, RUN/figures/torcs_vs_builtin.png. Returns compare.json's content."""
    from ..sim.track import load_track
    from ..pipeline.config import load_run_config

    run = Path(run_dir)
    if not drive and not shaped and torcs_run is None:
        raise ValueError("--no-drive: nothing to do without --torcs-run TRUN (the TORCS run whose numbers to add) or --shaped")
    if experts < 1:
        raise ValueError(f"argument --experts: expected a positive number, got {experts}")
    if seed < 0:
        raise ValueError(f"argument --seed: expected a number >= 0, got {seed}")
    run_cfg = load_run_config(run)
    env_cfg = run_cfg.env
    track = load_track(env_cfg.track)
    course = {"track": track.name, "length_m": float(track.length_m), "target_speed_kmh": env_cfg.target_speed_kmh}
    out_path = run / COMPARE_JSON
    old = read_json(out_path) if out_path.exists() else {}
    entry = torcs_run_entry(Path(torcs_run), course) if torcs_run is not None else old.get("torcs_run")
    # what to drive is checked before any TORCS is looked for
    stems = expert_stems(run, experts) if drive else []
    policies = shaped_stems(run) if shaped else []
    inst = None
    if drive or shaped:
        from ..torcs.install import TorcsError, build_robot, load_install

        try:
            inst = load_install(local_dir)
        except (TorcsError, FileNotFoundError):
            inst = build_robot(local_dir, torcs_src)
    if drive:
        rows, pairs = drive_experts(stems, env_cfg, inst, run / "torcs" / "race", port=port, seed=seed, log=log)
        plot_overlay(pairs, stems[0].name, track.half_width_m, track.name, run / FIGURE)
        drive_part = {"experts": len(stems), "seed": seed, "noise": dict(NOISE), "reply_timeout_ms": REPLY_TIMEOUT_MS,
                      "overlay_expert": stems[0].name, "figure": FIGURE, "summary": summarize_drive(rows),
                      "trajectories": rows}
    else:
        drive_part = old.get("drive")
    if shaped:
        rows = drive_shaped(policies, env_cfg, run_cfg.comfort, inst, run / "torcs" / "race_shaped", port=port,
                            log=log)
        shaped_part = {"trainer": run_cfg.shaped.trainer, "comfort": {"threshold_g": run_cfg.comfort.threshold_g,
                                                                       "measure": run_cfg.comfort.measure},
                       "reply_timeout_ms": REPLY_TIMEOUT_MS, "summary": summarize_shaped(rows), "policies": rows}
    else:
        shaped_part = old.get("shaped")
    result = {"schema": "comfort-irl torcs compare 1", "run": str(run), "course": course,
              "drive": drive_part, "shaped": shaped_part, "torcs_run": entry}
    write_json(out_path, result)
    return result
