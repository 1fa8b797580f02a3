"""The report's sections on what other commands measured, when their results exist: the
controls (comfort-irl controls), the transfer to other courses (comfort-irl transfer), a sweep
(comfort-irl sweep), the comparison with other methods (benchmarks/peers.py) and the built-in
simulator against TORCS (comfort-irl torcs compare: ``torcs_section``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from .render import MEASURE_LABELS, MEASURES_NOTE, Block, _ci, _diff, _median, _pct, _table

__all__ = ["controls_blocks", "reward_check_blocks", "transfer_blocks", "sweep_blocks", "peers_blocks", "PEERS_RESULTS", "torcs_blocks",
           "TORCS_COMPARE"]


def profiles_blocks(profiles: list[Mapping[str, Any]]) -> list[Block]:
    """The first table when two runs are compared: each profile's learned reward beside every
    control, per trainer (comfortable of n seeds, median max |a_y| physical with its interval,
    one-sided Fisher p that the learned reward is comfortable more often)."""
    b: list[Block] = [("h2", "Both profiles: the learned reward beside every control")]
    b.append(("p", " ".join(
        f"**{p['profile']}** (`{p['run']}`): {p['frames']} frame(s)"
        + (f" ({p.get('frame_encoding')})" if p["frames"] > 1 else "")
        + f", baseline noise {p['baseline_noise']}, seeds {p['seeds'][0]}–{p['seeds'][-1]} ({len(p['seeds'])})."
        for p in profiles)))
    keys = list(dict.fromkeys((c["trainer"], c["reward"]) for p in profiles for c in p["conditions"]))
    rows = []
    for trainer, reward in keys:
        row = [trainer, reward]
        for p in profiles:
            c = next((c for c in p["conditions"] if (c["trainer"], c["reward"]) == (trainer, reward)), None)
            if c is None:
                row += ["–", "–", "–"]
                continue
            pv = c.get("comfort_p_learned_better")
            row += [f"{c['comfortable']}/{c['n']}", _ci(c.get("max_lat_acc_g")), "–" if pv is None else f"{pv:.3g}"]
        rows.append(row)
    head = ["trainer", "reward"]
    for p in profiles:
        head += [f"{p['profile']}: comfortable", f"{p['profile']}: max |a_y| physical [g]", f"{p['profile']}: Fisher p"]
    b.append(_table(head, rows))
    return b


LOWER_BOUNDS = ("survival", "permuted")  # conditions that carry no comfort information
HAND_CONTROLS = ("kai", "tutorial")


def grid_verdict(rb: Mapping[str, Any]) -> list[str]:
    """The 2 x 2 grid's verdict for the report's first screen: one sentence per (bound, stop) cell
    with every condition's count, then how many of the cells meet each part of the research goal
    (learned ≥ 9/10; survival and permuted ≤ 3/10 with p < 0.01; learned at least as often as kai
    and tutorial) and the share of the survival-to-oracle gap in median max |a_y| the learned
    reward closes."""
    cells: dict[tuple[float, str], dict[str, Mapping[str, Any]]] = {}
    for r in rb["rows"]:
        cells.setdefault((r["bound"], r["stop"]), {})[r["reward"]] = r
    out, met = [], {"learned": 0, "lower": 0, "hand": 0}

    def med(r):
        return r["summary"]["max_lat_acc_g"]["median"]

    for (bound, stop), by in cells.items():
        lr = by.get("learned")
        if lr is None:
            continue
        parts = [f"{name} {by[name]['comfortable']}/{by[name]['n']} ({med(by[name]):.3f} g"
                 + (f", p = {by[name]['comfort_p_learned_better']:.2g}" if by[name].get("comfort_p_learned_better") is not None
                    else "") + ")" for name in by if name != "learned"]
        text = (f"**±{bound:g}, {stop}**: learned {lr['comfortable']}/{lr['n']} comfortable ({med(lr):.3f} g); "
                + "; ".join(parts) + ".")
        low = [by[n] for n in LOWER_BOUNDS if n in by]
        hand = [by[n] for n in HAND_CONTROLS if n in by]
        met["learned"] += lr["comfortable"] >= 0.9 * lr["n"]
        met["lower"] += bool(low) and all(r["comfortable"] <= 0.3 * r["n"] and r["comfort_p_learned_better"] < 0.01 for r in low)
        met["hand"] += bool(hand) and all(lr["comfortable"] >= r["comfortable"] for r in hand)
        if "oracle" in by and "survival" in by and med(by["survival"]) != med(by["oracle"]):
            share = (med(by["survival"]) - med(lr)) / (med(by["survival"]) - med(by["oracle"]))
            text += (f" The learned reward closes {share:.0%} of the survival-to-oracle gap in median max |a_y| "
                     f"({med(lr) / med(by['oracle']):.2g}× the oracle's).")
        out.append(text)
    n = len(out)
    if n:
        out.append(f"Of the {n} cells, the learned reward is comfortable in ≥ 9 of 10 seeds in {met['learned']}; the "
                   f"rewards without comfort information (survival, permuted) stay at ≤ 3 of 10 with p < 0.01 in "
                   f"{met['lower']}; the learned reward is comfortable at least as often as kai and tutorial in {met['hand']}.")
    return out


def robustness_blocks(rb: Mapping[str, Any]) -> list[Block]:
    """The 2 x 2 grid (actor bound x stop rule) of the learned reward and its control, plain trainer."""
    b: list[Block] = [("h2", f"Robust or tuned? The {rb.get('trainer', 'plain')} trainer's bound and stop rule")]
    controls = ", ".join(f"`{c}`" for c in rb.get("controls") or [rb["control"]])
    b.append(("p", f"The learned reward and its controls ({controls}) under the {rb.get('trainer', 'plain')} trainer, seeds "
                   f"{rb['seeds'][0]}–{rb['seeds'][-1]} ({len(rb['seeds'])}), at each actor bound (fraction of the steering "
                   "lock) with the oracle-free first-finish stop and with the whole step budget (the best finished "
                   "evaluation by the training reward's return). Fisher p: one-sided, the learned reward comfortable more "
                   "often than the control." + (f" {rb['note'][0].upper()}{rb['note'][1:]}." if rb.get("note") else "")))
    rows = []
    for r in rb["rows"]:
        sm = r["summary"]
        rows.append([f"±{r['bound']:g}", r["stop"], r["reward"], f"{r['finished']}/{r['n']}", f"{r['comfortable']}/{r['n']}",
                     _ci(sm.get("max_lat_acc_g")), _ci(sm.get("max_lat_acc_proxy_g"), 4),
                     "–" if r.get("comfort_p_learned_better") is None else f"{r['comfort_p_learned_better']:.3g}",
                     f"{sm['selected_env_steps']['median']:,.0f}"])
    b.append(_table(["bound", "stop", "reward", "finished", "comfortable", "max |a_y| physical [g]", "max |a_y| proxy [g]",
                     "Fisher p", "env steps to the reported policy"], rows))
    return b


def controls_blocks(c: Mapping[str, Any], course: Mapping[str, Any], figures: Mapping[str, str], *,
                    verdict: bool = True) -> list[Block]:
    """The first section: what the controls say about whether the learned reward carries the result
    (``verdict=False``: without the verdict's sentences, when the report opens with them)."""
    b: list[Block] = [("h2", "Is it the learned reward? What the controls show")]
    if verdict:
        b.extend(("p", v) for v in c.get("verdict", []))
    else:
        b.append(("p", "The verdict at the top of this report is read from the table below."))
    stop = ("the whole step budget" if c["stop_patience"] < 0 else "the first evaluation that finishes the course"
            if c["stop_patience"] == 0 else f"{c['stop_patience']} evaluations after the first that finishes")
    b.append(("p", f"Every condition is trained with the same seeds, settings and oracle-free stop ({stop}; the policy "
                   f"reported is the finished evaluation with the highest return under its own training reward; no comfort "
                   f"measure is read before the final judgement). Rewards are normalised `{c['normalisation']}` "
                   f"(pipeline/rewards.py). Medians over seeds with 95 % bootstrap intervals; the last columns give the "
                   f"difference of the median to the learned reward's under the same trainer. Threshold "
                   f"{c['comfort_threshold_g']} g ({c['measure']}); the course's centripetal floor is "
                   f"{course.get('centripetal_floor_g', float('nan')):.3f} g."))
    rows = []
    for r in c["conditions"]:
        sm, vs = r["summary"], r.get("vs_learned", {})
        rows.append([r["trainer"], r["reward"], f"{round(sm['success_rate'] * r['n'])}/{r['n']}",
                     f"{round(sm['comfort_rate'] * r['n'])}/{r['n']}", _ci(sm.get("max_lat_acc_g")),
                     _ci(sm.get("max_lat_acc_proxy_g"), 4), _ci(sm.get("max_lat_jerk_g_s"), 2),
                     _diff(vs.get("max_lat_acc_g")), _diff(vs.get("max_lat_jerk_g_s"), 2),
                     f"{sm['selected_env_steps']['median']:,.0f}" if "selected_env_steps" in sm else "–",
                     f"{sm['train_wall_s']['median']:.0f}"])
    b.append(_table(["trainer", "reward", "finished", "comfortable", "max |a_y| physical [g]", "max |a_y| proxy [g]",
                     "max lateral jerk [g/s]", "Δ max |a_y| vs learned [g]", "Δ jerk vs learned [g/s]",
                     "env steps to the reported policy", "training wall time [s]"], rows))
    b.append(("p", "Max lateral jerk is the largest one-step difference of the physical a_y divided by the 20 ms "
                   "control step, unfiltered: a steering step shows as one large value. A run that left the road "
                   "early has a low max |a_y| because it never reached the arcs: read the finished column first. "
                   "Why each setting: docs/decisions.md."))
    if any(r["summary"].get("measures") for r in c["conditions"]):
        b.append(("p", "**The same conditions by the comfort measures** (medians over seeds; per-seed values and "
                       "intervals in results.json)"))
        keys = ("rms_lat_acc_g", "iso2631_wd_rms_m_s2", "rms_lat_jerk_g_s", "max_lat_jerk_g_s", "time_above_0p1g_frac",
                "time_above_threshold_frac", "rms_steer_rate_deg_s", "max_steer_rate_deg_s")
        b.append(_table(["trainer", "reward"] + [MEASURE_LABELS[k] for k in keys] + ["ISO 2631-1 band of the median"],
                        [[r["trainer"], r["reward"]] + [_median(r["summary"].get("measures"), k) for k in keys]
                         + [(r["summary"].get("measures") or {}).get("iso2631_band_of_median")] for r in c["conditions"]]))
        b.append(("p", MEASURES_NOTE))
    if "controls_overlay" in figures:
        b.append(("img", figures["controls_overlay"], "Physical lateral acceleration of one seed per condition and trainer"))
    return b


def _rho(d: Mapping[str, Any] | None) -> str:
    """'+0.42 [+0.31, +0.50], n 1,234' from a ``reward_check.spearman_check`` entry; '–' if undefined."""
    if not d or d.get("rho") is None:
        return "–" if not d else f"undefined, n {d.get('n', 0):,}"
    lo, hi = d["ci95"]
    ci = f" [{lo:+.2f}, {hi:+.2f}]" if lo is not None and hi is not None else ""
    return f"{d['rho']:+.2f}{ci}, n {d['n']:,}"


def reward_check_blocks(rc: Mapping[str, Any], figures: Mapping[str, str]) -> list[Block]:
    """The reward check that needs no RL (``analysis/reward_check.py``): one row per group and cost."""
    targets = rc.get("targets") or {"lat_acc_g": "|a_y| physical", "lat_acc_proxy_g": "|a_y| proxy",
                                    "steer_rate_s": "steering rate"}  # a run written before the oracle's target
    costs = rc.get("costs") or {"cost": "−r(x, x′)", "state_cost": "q̃(x)"}
    b: list[Block] = [("h2", "Does the learned reward price comfort? A check without RL")]
    if rc.get("note"):
        b.append(("p", rc["note"]))
    rows = [[g["name"], costs.get(k, k), g["episodes"]] + [_rho(g[k].get(t)) for t in targets]
            for g in rc["groups"] for k in costs if g.get(k)]
    b.append(_table(["group", "cost", "episodes"] + [f"ρ with {v} [95 % CI], n" for v in targets.values()], rows))
    if "reward_check" in figures:
        b.append(("img", figures["reward_check"], "The learned per-step cost against |a_y| physical: held-out expert and "
                                                   "baseline transitions and the controls' visited states"))
    return b


def transfer_blocks(t: Mapping[str, Any]) -> list[Block]:
    """``comfort-irl transfer``: the reward learned on one course, trained on others."""
    b: list[Block] = [("h2", f"Transfer: the reward learned on `{t['trained_on']}` on other courses")]
    b.append(("p", f"Per course, the {t.get('trainer', 'constrained')} trainer's DDPG with the reward model learned on `{t['trained_on']}` (no new IRL) "
                   f"and the `{t['control']}` control, {len(t['seeds'])} seeds each, same settings, oracle-free stop and "
                   f"comfort test ({t['comfort_threshold_g']} g, {t['measure']}). Medians with 95 % bootstrap intervals; "
                   f"the floor ratio is max physical |a_y| over the course's centripetal floor v²/R_min at "
                   f"{t['target_speed_kmh']:g} km/h, over finished runs only."))
    rows = []
    for c in t["courses"]:
        for r in c["conditions"]:
            sm, n = r["summary"], r["n"]
            ms = sm.get("measures", {})
            rows.append([c["track"] + (" (trained on)" if c.get("trained_on") else ""), f"{c['centripetal_floor_g']:.3f}",
                         r["reward"], f"{round(sm['success_rate'] * n)}/{n}", f"{round(sm['comfort_rate'] * n)}/{n}",
                         _ci(sm.get("max_lat_acc_g")), _ci(sm.get("max_lat_acc_proxy_g"), 4), _ci(r.get("floor_ratio"), 2),
                         _ci(ms.get("rms_lat_acc_g")), _ci(ms.get("iso2631_wd_rms_m_s2")),
                         ms.get("iso2631_band_of_median", "–"), _ci(ms.get("rms_lat_jerk_g_s"), 3),
                         _ci(ms.get("max_steer_rate_deg_s"), 1)])
    b.append(_table(["course", "floor [g]", "reward", "finished", "comfortable", "max |a_y| physical [g]",
                     "max |a_y| proxy [g]", "÷ floor", "RMS a_y [g]", "ISO 2631-1 W_d RMS [m/s²]", "band of the median",
                     "RMS lateral jerk, filtered [g/s]", "max steering rate [°/s]"], rows))
    b.append(("p", "What the reward model sees on each course, driven once by the lane keeper, against the training "
                   "course's expert states (where it learned what comfortable is): share of steps with a range finder "
                   "outside the central 99 % of that finder's expert readings, readings above (sees farther) and below "
                   "(sees nearer) it, the largest normalised |finder| there against the experts' 99th percentile, and the "
                   "learned reward's per-step median there and on the experts' states. A finished run far below the "
                   "floor (÷ floor < 1) cut the bends inside the road rather than following them."))
    b.append(_table(["course", "steps outside", "readings above", "readings below", "max |z| course / experts' 99 %",
                     "learned reward median course / experts"],
                    [[c["track"], _pct(s["steps_outside_frac"]), _pct(s["readings_above_frac"]),
                      _pct(s["readings_below_frac"]), f"{s['max_abs_z_course']:.2f} / {s['abs_z_experts_quantile']:.2f}",
                      f"{s['learned_reward_median_course']:.4f} / {s['learned_reward_median_experts']:.4f}"]
                     for c in t["courses"] for s in [c["sensors"]]]))
    return b


def sweep_blocks(sw: Mapping[str, Any], figures: Mapping[str, str]) -> list[Block]:
    """The sweep's section (``comfort-irl sweep``): one row per grid point, one figure per axis."""
    from .sweep import sweep_rows

    g = sw["grid"]
    head, rows = sweep_rows(sw)
    out: list[Block] = [("h2", f"Sweep `{g['name']}`"),
                        ("p", f"{sw.get('points_run', len(sw['points']))} points of the grid "
                              f"({' × '.join(f'{a} {len(v)}' for a, v in g['axes'].items())}), "
                              f"seeds {', '.join(map(str, g['seeds']))}. " + sw.get("note", "")
                              + " Every cell: `sweep/results.csv`."),
                        ("table", head, rows)]
    for axis in g["axes"]:
        if f"sweep:{axis}" in figures:
            out.append(("img", figures[f"sweep:{axis}"], f"Sweep over {axis}"))
    return out


PEERS_RESULTS = "peers/results.json"  # written by benchmarks/peers.py (issue 16)


def peers_blocks(run_dir: str | Path) -> list[Block]:
    """"Compared with other methods": the table of ``RUN/peers/results.json`` if it exists, else nothing."""
    path = Path(run_dir) / PEERS_RESULTS
    if not path.exists():
        return []
    p = json.loads(path.read_text())
    v = p.get("versions") or {}
    b: list[Block] = [("h2", "Compared with other methods")]
    b.append(("p", f"LogReg-IRL beside imitation {v.get('imitation', '?')}'s AIRL, GAIL and behavioural cloning "
                   f"(Stable-Baselines3 {v.get('stable_baselines3', '?')}, gymnasium {v.get('gymnasium', '?')}, in their own "
                   f"pinned environment) on this run's expert dataset, seeds {', '.join(map(str, p['seeds']))}, judged by the "
                   f"same comfort test ({p['threshold_g']} g, {p['measure']}). AIRL and GAIL train PPO generators with the "
                   f"settings of imitation's documentation for {p['env_step_budget']:,} env steps (this run's DDPG budget); "
                   f"their reward nets see states only, and those rewards also train this project's DDPG under the controls' "
                   f"trainers, normalisation and oracle-free stop. Every peer steers within ±{p.get('action_scale')} of the "
                   f"lock and reads the same normalised sensors. Wall time to the reported policy includes its reward "
                   f"learning; reward-learning wall time is the reward's updates alone. `python benchmarks/peers.py --run RUN` "
                   f"wrote this (benchmarks/peers/; docs/decisions.md, \"Peers\")."))
    rows = []
    for r in p["rows"]:
        n = r["n"]
        steps, wall, rw = (r.get(k) for k in ("env_steps_to_policy", "wall_to_policy_s", "reward_wall_s"))
        rows.append([r["method"], r["trainer"], f"{r['finished']}/{n}", f"{r['comfortable']}/{n}",
                     _ci(r.get("max_lat_acc_g")), _ci(r.get("max_lat_acc_proxy_g"), 4),
                     f"{steps['median']:,.0f}" if steps else "–", f"{wall['median']:.0f}" if wall else "–",
                     f"{rw['median']:.1f}" if rw else "–"])
    b.append(_table(["method", "trainer", "finished", "comfortable", "max |a_y| physical [g]", "max |a_y| proxy [g]",
                     "env steps to the reported policy", "wall time to it [s]", "reward-learning wall time [s]"], rows))
    if p.get("figure"):
        b.append(("img", p["figure"], "Max |a_y| physical per seed and method (benchmarks/peers.py)"))
    return b


TORCS_COMPARE = "torcs/compare.json"  # written by comfort-irl torcs compare (issue 15)


def torcs_blocks(run_dir: str | Path, results: Mapping[str, Any]) -> list[Block]:
    """"Built-in vs TORCS": ``RUN/torcs/compare.json`` beside this run's ``results``, else nothing."""
    from .torcs_section import torcs_compare_blocks

    path = Path(run_dir) / TORCS_COMPARE
    if not path.exists():
        return []
    return torcs_compare_blocks(json.loads(path.read_text()), results)
