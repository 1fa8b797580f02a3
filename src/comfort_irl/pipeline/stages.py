"""The five stages of the paper as functions of a run directory, and the chain that joins them.

    train-experts → generate → irl → train-shaped → controls → analyse

Each ``run_*`` reads what the stages before it wrote under ``RUN/`` and writes its own
outputs atomically; ``pipeline_stages`` wraps them as ``manifest.Stage`` objects whose keys
hash each stage's configuration (plus the environment it drives, simulator included), so
``reproduce`` skips what is complete and re-runs what a changed setting touches.

Layout of a run::

    RUN/config.json            resolved PipelineConfig
    RUN/manifest.json          stage keys, status, outputs (size, mtime, sha256 per file), wall times
    RUN/experts/               expert_XX.safetensors + .json, attempts.json, curves, checkpoints
    RUN/datasets/              Minari datasets (expert, baseline), trajectories.csv, summary.json
    RUN/figures/               Figs. 5, 6, 8 and the overlay
    RUN/irl/                   reward_model.safetensors + .json, history.json, loss_curves.png
    RUN/shaped/                policy_seedNNN.*, seedNNN.json, fig7_seedNNN.png, summary.json
    RUN/controls/              REWARD_TRAINER_seedNNN.json + policies, permuted/ reward model, summary.json
    RUN/results.json, report.md, report.html
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import time
from pathlib import Path
from typing import Any, Callable


from ..analysis.sections import PEERS_RESULTS, TORCS_COMPARE
from ..config import config_hash, to_dict
from ..io import ArtifactError, read_json, write_json
from ..layout import CONTROLS_DIR, REWARD_MODEL, SHAPED_DIR, TRANSFER_DIR, RunLayout
from ..sim.track import centripetal_floor_g, load_track  # re-exported: the one implementation is sim.track's
from .config import PipelineConfig, key_data, load_run_config
from ..jobs.manifest import Manifest, Stage, run_stages

__all__ = [
    "run_experts",
    "run_generate",
    "run_irl",
    "run_shaped",
    "run_analyse",
    "pipeline_stages",
    "reproduce",
    "STAGE_NAMES",
    "centripetal_floor_g",
    "course_entry",
]

STAGE_NAMES = ("train-experts", "generate", "irl", "train-shaped", "controls", "grid", "analyse")


def _rel(run: Path, paths) -> list[str]:
    """Paths relative to the run directory, whether given absolute or relative to the cwd."""
    out = []
    for p in paths:
        p = Path(p)
        try:
            out.append(str(p.relative_to(run)))
        except ValueError:
            out.append(str(p))
    return out


def run_experts(run_dir: Path, cfg: PipelineConfig, progress: bool = True, executor: Any = None) -> tuple[list[str], dict[str, Any]]:
    from .experts import ExpertNoise, train_experts

    summary = train_experts(run_dir, cfg.experts, comfort=cfg.comfort, progress=progress, executor=executor,
                            noise=ExpertNoise.of(cfg.generate))  # the noisy runs drive with the datasets' expert noise
    # each expert's JSON sidecar too: generate reads it (acceptance flag, normalisation)
    outputs = [f"experts/expert_{m['index']:02d}.{ext}" for m in summary["accepted"] for ext in ("safetensors", "json")]
    outputs.append("experts/summary.json")
    return outputs, {k: summary[k] for k in ("count", "attempts", "k_target", "cap_hit", "wall_s", "acceptance") if k in summary}


def run_generate(run_dir: Path, cfg: PipelineConfig, progress: bool = True) -> tuple[list[str], dict[str, Any]]:
    from ..data.generate import generate_trajectories

    summary = generate_trajectories(run_dir, cfg.generate, cfg.env, comfort=cfg.comfort, progress=progress)
    return list(summary["outputs"]), {"totals": summary.get("totals", {})}


def run_irl(run_dir: Path, cfg: PipelineConfig, progress: bool = True) -> tuple[list[str], dict[str, Any]]:
    """Stage 3: LogReg-IRL on the run's datasets → ``RUN/irl/reward_model``."""
    from ..data.loader import load_irl_arrays
    from ..irl import train_logreg_irl
    from ..irl.plots import plot_loss_curves

    arrays = load_irl_arrays(run_dir, cfg.env.frames, cfg.env.frame_encoding)
    model, history = train_logreg_irl(
        arrays.expert_s, arrays.expert_s_next, arrays.baseline_s, arrays.baseline_s_next, cfg.irl,
        progress=progress, expert_groups=arrays.expert_episode, baseline_groups=arrays.baseline_episode,
    )
    stem = RunLayout(run_dir).reward_model
    out = stem.parent
    model.save(stem)
    write_json(out / "history.json", history)
    plot_loss_curves(history, out / "loss_curves.png")
    write_irl_curves(history, out / "tb")
    summary = {
        "transitions": {"expert": arrays.num_expert, "baseline": arrays.num_baseline},
        "wall_s": history.get("wall_s"),
        "best_epochs": {k: history[k].get("best_epoch") for k in ("density_ratio", "state_cost_value") if k in history},
    }
    return [f"{REWARD_MODEL}.safetensors", f"{REWARD_MODEL}.json", f"{Path(REWARD_MODEL).parent}/history.json"], summary


def write_irl_curves(history: dict[str, Any], folder: Path) -> bool:
    """The IRL stage's per-epoch train and held-out losses of F(s) and of q̃/Ṽ as TensorBoard
    event files in ``folder`` (when tensorboard is installed); True if written."""
    from ..io import CurveWriter

    tb = CurveWriter(folder)
    for net in ("density_ratio", "state_cost_value"):
        h = history.get(net) or {}
        for key in ("train_loss", "val_loss", "train_l2"):
            for epoch, v in enumerate(h.get(key) or []):
                tb.scalar(f"{net}/{key}", v, epoch + 1)
    written = tb.enabled
    tb.close()
    return written


def run_shaped(run_dir: Path, cfg: PipelineConfig, progress: bool = True, executor: Any = None) -> tuple[list[str], dict[str, Any]]:
    from .shaped import run_train_shaped

    res = run_train_shaped(run_dir, cfg.shaped, cfg.env, comfort=cfg.comfort, progress=progress, executor=executor)
    outs = ["shaped/summary.json"] + [f"shaped/seed{s:03d}.json" for s in cfg.shaped.seeds]
    sm = res["summary"]
    return outs, {"median_max_lat_acc_g": sm["max_lat_acc_g"]["median"],
                  "median_max_lat_acc_proxy_g": sm["max_lat_acc_proxy_g"]["median"],
                  "comfort_rate": sm["comfort_rate"], "success_rate": sm["success_rate"]}


def run_controls_stage(run_dir: Path, cfg: PipelineConfig, progress: bool = True,
                       executor: Any = None) -> tuple[list[str], dict[str, Any]]:
    """The controls: every reward condition under both trainers, the shaped stage's seeds and stop."""
    from ..analysis.figures import plot_controls_overlay
    from .controls import controls_tag, on_simulator, run_controls

    run = Path(run_dir)
    res = run_controls(run, cfg.controls, cfg.shaped, cfg.env, cfg.irl, comfort=cfg.comfort, progress=progress,
                       executor=executor)
    seed = cfg.controls.seeds[0]  # one seed per condition in the overlay
    traces = {t: {r: read_json(RunLayout.cell(run / CONTROLS_DIR, controls_tag(r, t, seed)))["trajectory"]
                  for r in on_simulator(cfg.controls, cfg.env).rewards}
              for t in cfg.controls.trainers}
    fig = plot_controls_overlay(traces, run / "figures" / "controls_overlay.png", threshold_g=cfg.comfort.threshold_g,
                                floor_g=centripetal_floor_g(cfg.env.track, cfg.env.target_speed_kmh), seed=seed)
    return ["controls/summary.json", _rel(run, [fig])[0]], {"verdict": res["verdict"]}


def run_grid_stage(run_dir: Path, cfg: PipelineConfig, progress: bool = True,
                   executor: Any = None) -> tuple[list[str], dict[str, Any]]:
    """The 2 x 2 grid (actor bound x stop) of the learned reward and every control (``pipeline.grid``)."""
    from .grid import run_grid

    res = run_grid(run_dir, cfg.grid, cfg.shaped, cfg.controls, cfg.env, comfort=cfg.comfort, progress=progress,
                   executor=executor)
    if res is None:
        return [], {"grid": "none (grid.bounds is empty)"}
    return ["robustness/summary.json"], {"cells": {f"±{r['bound']:g} {r['stop']} {r['reward']}": f"{r['comfortable']}/{r['n']}"
                                                   for r in res["rows"]}}


def _confusion_entry(res: dict[str, Any]) -> dict[str, Any]:
    return {"matrix": res["confusion_matrix"], "indices_textbook": res["indices"]["textbook"],
            "indices_paper_convention": res["indices"]["paper_convention"], "n": res.get("n")}


def _finite(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite(v) for v in x]
    return x


def _machines(manifest: Manifest) -> list[dict[str, Any]]:
    """The machines (CPU, numerics mode, library versions) and commits the run's stages were made
    on, each with its stages; this process's for the analyses. Stages recorded before machines were
    recorded count as "unknown"."""
    from .. import numerics, provenance

    by: dict[str, dict[str, Any]] = {}
    for name in STAGE_NAMES:
        e = manifest.entry(name)
        if name == "analyse":
            m = {**numerics.machine(), "code": provenance.code_version()}
        elif e is None or e.get("status") != "complete":
            continue
        else:
            m = e.get("machine") or {"cpu_model": "unknown", "mode": "unknown", "portable": False, "versions": {}}
            m = {**m, "code": e.get("code")}  # None: recorded before stages recorded their commit
        key = json.dumps(m, sort_keys=True)
        by.setdefault(key, {**m, "stages": []})["stages"].append(name)
    return list(by.values())


def run_analyse(run_dir: Path, cfg: PipelineConfig, progress: bool = True) -> tuple[list[str], dict[str, Any]]:
    """Stage 5: Tables II–III, Fig. 8, the report. Reads every earlier stage's outputs."""
    from ..analysis.classifier import PAPER_TABLE_II, classifier_indices, evaluate_density_ratio_classifier
    from ..analysis.course_map import run_course_map
    from ..analysis.figures import OVERLAY_FIGURE, plot_datasets_overlay
    from ..analysis.gradients import plot_gradient_histograms, state_cost_gradients
    from ..analysis.report import write_report
    from ..analysis.reward_check import run_reward_check
    from ..data.loader import load_irl_arrays
    from ..irl import RewardModel
    from ..sim.frames import current_frame

    run = Path(run_dir)
    model = RewardModel.load(RunLayout(run).reward_model)
    arrays = load_irl_arrays(run, cfg.env.frames, cfg.env.frame_encoding)
    clf = evaluate_density_ratio_classifier(model, arrays, None, holdout_fraction=cfg.analysis.holdout_fraction, seed=cfg.analysis.seed)
    paper_idx = classifier_indices(PAPER_TABLE_II)
    classifier = {
        "train": _confusion_entry(clf["train"]),
        "heldout": _confusion_entry(clf["holdout"]),
        "paper": {"matrix": PAPER_TABLE_II.tolist(), "indices_textbook": paper_idx["textbook"],
                  "indices_paper_convention": paper_idx["paper_convention"]},
        "note": ("F(s) is reported as trained with eq. 21's per-class means, whose optimum is ln p*(s)/p̄(s) itself; "
                 f"a state is classified expert when F(s) > 0. Held-out episodes: {clf['split_source']}."),
    }

    grads = state_cost_gradients(model, arrays.s, frame_encoding=cfg.env.frame_encoding)
    # Fig. 8 shows the present frame's 31 sensors (the older frames' rows are in the table)
    fig8 = plot_gradient_histograms(current_frame(grads["gradients"]), run / "figures" / "fig8_gradients.png")
    comp = {r["sensor"]: r for r in grads["paper_comparison"]["sensors"]}
    sensors = []
    for r in grads["table"]:
        c = comp.get(r["sensor"])
        sensors.append({"name": r["sensor"], "mean": r["mean"], "median": r["median"], "share_positive": r["share_positive"],
                        "mean_abs": r["mean_abs"], "paper_sign": c["paper_sign"] if c else "",
                        "agrees": ("yes" if c["agrees"] else "no") if c else ""})
    pc = grads["paper_comparison"]
    gradients = {"sensors": sensors,
                 "agreement": {"agree": pc["num_agree"], "total": pc["num_compared"], "disagree": pc["disagree"]},
                 "note": "∂q̃(s)/∂s with respect to the raw sensors of every frame of the state (networks in evaluation mode), over every state s of both "
                         "datasets; ranked by mean |gradient| × the sensor's standard deviation (its effect on q̃ over the data). "
                         + pc["summary"] + "."}
    reward_check, reward_check_fig, check_groups = run_reward_check(run, model, cfg)  # does the reward price comfort? (no RL)

    experts = read_json(run / "experts" / "summary.json")
    ds = read_json(run / "datasets" / "summary.json")["totals"]
    datasets = {c: {"episodes": ds["episodes"][c], "transitions": ds["transitions"][c],
                    "comfort_rate": ds["comfort_satisfied_rate"][c], "success_rate": ds["success_rate"][c],
                    **({"max_lat_acc_g_median": ds[f"max_abs_lat_acc_g_{c}"]["median"]} if f"max_abs_lat_acc_g_{c}" in ds else {}),
                    **({"measures": ds["measures"][c]} if ds.get("measures", {}).get(c) else {})}
                for c in ("expert", "baseline")}
    datasets["premise"] = ds.get("premise")
    shaped = read_json(run / SHAPED_DIR / "summary.json")
    controls_path = run / CONTROLS_DIR / "summary.json"
    controls = read_json(controls_path) if controls_path.exists() else None
    # the report's first figure: the controls' lines as the reward check re-drove them (no second drive)
    course_map = run_course_map(run, cfg.env, check_groups, controls=controls, shaped_seeds=shaped["seeds"],
                                threshold_g=cfg.comfort.threshold_g, control=cfg.analysis.map_control)
    plot_datasets_overlay(run, cfg.comfort.threshold_g)  # experts in front of the baselines' band
    transfer_path = run / TRANSFER_DIR / "summary.json"
    transfer = read_json(transfer_path) if transfer_path.exists() else None

    robustness_path = run / "robustness" / "summary.json"
    robustness = read_json(robustness_path) if robustness_path.exists() else None
    sweep_path = run / "sweep" / "summary.json"
    sweep = _sweep_entry(read_json(sweep_path)) if sweep_path.exists() else None

    manifest = Manifest.open(run)
    timings = {name: (manifest.entry(name) or {}).get("wall_s") for name in STAGE_NAMES if name != "analyse"}
    machines = _machines(manifest)
    results = {
        "schema_version": 1,
        "profile": cfg.profile,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "config_hash": config_hash(key_data(cfg)),  # with the stages' former comfort copies, as before
        "course": course_entry(cfg),
        "experts": {"k_target": experts["k_target"], "count": experts["count"], "attempts": experts["attempts"],
                    "cap_hit": experts.get("cap_hit", False), "wall_s": experts.get("wall_s"),
                    # how the experts were accepted: noisy runs with the expert noise (0: the noise-free run alone)
                    "noisy_runs": (experts.get("acceptance") or {}).get("noisy_runs", 0),
                    **({"noise": experts["acceptance"]["noise"]} if experts.get("acceptance") else {}),
                    "accepted": [{"id": f"expert_{m['index']:02d}", "seed": m.get("seed"), "max_lat_acc_g": m["max_abs_lat_acc_g"],
                                  "max_lat_acc_proxy_g": m["max_abs_lat_acc_proxy_g"], "distance_m": m.get("distance_m"),
                                  "time_s": m.get("time_s"), **({"measures": m["measures"]} if m.get("measures") else {})}
                                 for m in experts["accepted"]]},
        "datasets": datasets,
        "classifier": classifier,
        "gradients": gradients,
        "reward_check": reward_check,
        **({"course_map": course_map} if course_map else {}),
        "shaped": {"seeds": shaped["seeds"], "summary": shaped["summary"], "note": shaped.get("note", "")},
        **({"controls": _controls_entry(controls)} if controls else {}),
        **({"profiles": profiles_entry(run, cfg, controls)} if controls and cfg.analysis.compare_run else {}),
        **({"transfer": transfer} if transfer else {}),
        **({"robustness": robustness} if robustness else {}),
        **({"sweep": sweep} if sweep else {}),
        "timings": timings,
        "machines": machines,
    }
    results = _finite(results)
    figures = {}
    for name, rel in (("fig5_expert", "figures/fig5_expert_example.png"), ("fig6_baseline", "figures/fig6_baseline_example.png"),
                      ("trajectories_overlay", OVERLAY_FIGURE), ("fig8_gradients", "figures/fig8_gradients.png"),
                      ("controls_overlay", "figures/controls_overlay.png"), ("reward_check", reward_check_fig),
                      ("course_map", course_map["figure"] if course_map else "")):
        if rel and (run / rel).is_file():
            figures[name] = rel
    for axis, rel in (sweep or {}).get("figures", {}).items():
        if (run / rel).exists():
            figures[f"sweep:{axis}"] = rel
    for s in cfg.shaped.seeds:
        rel = f"shaped/fig7_seed{s:03d}.png"
        if (run / rel).exists():
            figures[f"fig7_seed{s:03d}"] = rel
    write_report(run, results, figures)
    outputs = ["results.json", "report.md", "report.html", _rel(run, [fig8])[0], reward_check_fig, OVERLAY_FIGURE]
    return outputs + ([course_map["figure"]] if course_map else []), {"report": "report.md"}


def profiles_entry(run: Path, cfg: PipelineConfig, controls: dict[str, Any]) -> list[dict[str, Any]]:
    """This run's controls beside those of ``analysis.compare_run`` (its results.json): per run the
    profile, state, baseline noise, seeds and per (trainer, reward) the comfortable count, median
    max |a_y| with its interval and the one-sided Fisher p against the learned reward."""
    other = Path(cfg.analysis.compare_run)
    if not other.is_absolute() and not other.exists():
        other = run / other
    res_path = other / "results.json"
    if not res_path.exists():
        raise ArtifactError(f"analysis.compare_run = {cfg.analysis.compare_run!r}: {res_path} not found (run "
                            f"`comfort-irl reproduce` there first, or leave analysis.compare_run empty)")
    them = read_json(res_path)
    if not them.get("controls"):
        raise ArtifactError(f"analysis.compare_run: {res_path} has no controls table (run `comfort-irl controls` there)")
    other_cfg = load_run_config(other)

    def entry(name, c, conf, path):
        g = conf.generate
        noise = (f"±{g.baseline_noise:g} {g.noise_distribution}, " +
                 ("white" if g.baseline_noise_process == "white" else f"{g.baseline_noise_process} T = {g.baseline_noise_time_s:g} s"))
        rows = [{"trainer": r["trainer"], "reward": r["reward"], "n": r["n"],
                 "comfortable": round(r["summary"]["comfort_rate"] * r["n"]), "finished": round(r["summary"]["success_rate"] * r["n"]),
                 "max_lat_acc_g": r["summary"]["max_lat_acc_g"], "max_lat_acc_proxy_g": r["summary"]["max_lat_acc_proxy_g"],
                 "comfort_p_learned_better": r.get("comfort_p_learned_better")} for r in c["conditions"]]
        return {"profile": name, "run": str(path), "frames": conf.env.frames, "frame_encoding": conf.env.frame_encoding,
                "baseline_noise": noise, "seeds": list(conf.controls.seeds), "stop_patience": c["stop_patience"],
                "conditions": rows}

    return [entry(cfg.profile, controls, cfg, "."), entry(them["profile"], them["controls"], other_cfg, other)]


def course_entry(cfg: PipelineConfig) -> dict[str, Any]:
    """results.json's ``course``: the course by its track name (the TOML's ``name``), with
    ``env.track`` as configured (a name or a file path) beside it, and its geometry and floor."""
    track = load_track(cfg.env.track)
    return {"track": track.name, "track_setting": cfg.env.track, "length_m": float(track.length_m),
            "width_m": track.width_m, "min_radius_m": track.min_radius_m,
            "target_speed_kmh": cfg.env.target_speed_kmh,
            "centripetal_floor_g": track.centripetal_floor_g(cfg.env.target_speed_kmh),
            "comfort_threshold_g": cfg.comfort.threshold_g}


def _controls_entry(c: dict[str, Any]) -> dict[str, Any]:
    """The controls summary as results.json carries it (per-seed rows kept, trajectories left in RUN/controls)."""
    return {k: c[k] for k in ("conditions", "normalisation", "stop_patience", "comfort_threshold_g", "measure", "verdict")}


def _sweep_entry(sw: dict[str, Any]) -> dict[str, Any]:
    """The sweep summary as results.json carries it (the per-cell rows stay in RUN/sweep/results.csv)."""
    return {k: sw[k] for k in ("grid", "points", "points_run", "figures", "note", "comfort_threshold_g", "wall_s") if k in sw}


JOB_STAGES = ("train-experts", "train-shaped", "controls", "grid")  # the stages that take an executor
STAGE_FUNCTIONS: dict[str, Callable[[Path, PipelineConfig, bool], tuple[list[str], dict[str, Any]]]] = {
    "train-experts": run_experts,
    "generate": run_generate,
    "irl": run_irl,
    "train-shaped": run_shaped,
    "controls": run_controls_stage,
    "grid": run_grid_stage,
    "analyse": run_analyse,
}


def pipeline_stages(cfg: PipelineConfig, *, progress: bool = True, only: tuple[str, ...] = STAGE_NAMES,
                    run_dir: str | Path | None = None, executor: Any = None) -> list[Stage]:
    """The stages as ``manifest.Stage`` objects; each key covers the stage's own section plus the
    environment it runs on (``env.simulator`` included). With ``run_dir``, the analyse key also
    covers the optional inputs the report reads when present (``_report_inputs``). The stages of
    independent jobs (experts, shaped seeds, controls) run them on ``executor`` (None: local
    processes); where they ran is in no key, so a run started on one executor finishes on another.
    [comfort] is in the keys of the stages that apply it through ``key_data``, under the field
    names of the stage copies it once had, so the keys of older runs stay as they were."""
    from .experts import ExpertNoise

    data = key_data(cfg)
    common = {"env": data["env"], "numerics": data["numerics"]}  # numerics: other code paths, other bits
    # the noisy runs' noise is the generate stage's expert noise: in the experts' key when they drive with it
    noisy = {"expert_noise": to_dict(ExpertNoise.of(cfg.generate))} if cfg.experts.noisy_runs else {}
    sections = {
        "train-experts": {"experts": data["experts"], **noisy, **common},
        "generate": {"generate": data["generate"], **common},
        "irl": {"irl": data["irl"], "numerics": common["numerics"]},
        "train-shaped": {"shaped": data["shaped"], **common},
        "controls": {"controls": data["controls"], "shaped": data["shaped"], "irl": data["irl"], **common},
        "grid": {"grid": data["grid"], "controls": data["controls"], "shaped": data["shaped"], **common},
        "analyse": {"analysis": data["analysis"], "numerics": common["numerics"], **_report_inputs(run_dir)},
    }
    deps = {"train-experts": (), "generate": ("train-experts",), "irl": ("generate",), "train-shaped": ("irl",),
            "controls": ("train-shaped",), "grid": ("controls",),  # the grid reads the permuted model controls train
            "analyse": ("train-experts", "generate", "irl", "train-shaped", "controls", "grid")}  # it reads experts/summary.json too
    def call(name: str) -> Callable[[Path], tuple[list[str], dict[str, Any]]]:
        f = STAGE_FUNCTIONS[name]
        if name in JOB_STAGES and executor is not None:
            return lambda run: f(run, cfg, progress, executor=executor)
        return lambda run: f(run, cfg, progress)

    stages = [Stage(name, sections[name], call(name), deps[name]) for name in STAGE_NAMES]
    return [s for s in stages if s.name in only]


# Files other commands write that the report reads when they exist: comfort-irl transfer's and
# comfort-irl sweep's summaries, benchmarks/peers.py's results and comfort-irl torcs compare's
# comparison. Their digests are part of the analyse key, so `comfort-irl analyse` re-renders the
# report after any of them has run.
REPORT_INPUTS = {"transfer": "transfer/summary.json", "robustness": "robustness/summary.json", "peers_results": PEERS_RESULTS,
                 "sweep": "sweep/summary.json", "torcs_compare": TORCS_COMPARE}


def _report_inputs(run_dir: str | Path | None) -> dict[str, str]:
    import hashlib

    if run_dir is None:
        return {}
    paths = {k: Path(run_dir) / rel for k, rel in REPORT_INPUTS.items()}
    return {k: hashlib.sha256(p.read_bytes()).hexdigest()[:16] for k, p in paths.items() if p.exists()}


def refresh_report(run_dir: str | Path, cfg: PipelineConfig) -> bool:
    """The analyse stage of a run again after one of its REPORT_INPUTS changed, when that stage
    had completed (the new key makes it rerun); False, and nothing run, when it had not."""
    run = Path(run_dir)
    if (Manifest.open(run).entry("analyse") or {}).get("status") != "complete":
        return False
    run_stages(run, pipeline_stages(cfg, progress=False, run_dir=run), targets=["analyse"], log=lambda line: None)
    return True


def reproduce(run_dir: str | Path, cfg: PipelineConfig, *, progress: bool = True, log: Callable[[str], None] = print,
              executor: Any = None) -> dict[str, Any]:
    """Run the whole chain into ``run_dir``, skipping stages already complete; returns per-stage
    report (skipped or not, wall time, summary) and writes ``RUN/timings.json``."""
    from .config import save_run_config

    run = Path(run_dir)
    run.mkdir(parents=True, exist_ok=True)
    save_run_config(run, cfg)
    t0 = time.perf_counter()
    report = run_stages(run, pipeline_stages(cfg, progress=progress, run_dir=run, executor=executor), log=log)
    total = time.perf_counter() - t0
    write_json(run / "timings.json", {"total_wall_s": total, "stages": {k: v["wall_s"] for k, v in report.items()},
                                      "skipped": [k for k, v in report.items() if v["skipped"]]})
    return {"stages": report, "total_wall_s": total}
