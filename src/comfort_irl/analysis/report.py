"""The run report: ``results.json`` (validated against the shipped schema), ``report.md`` and
``report.html`` (figures embedded), every number of the paper beside ours.

The report is built once as a list of blocks (headings, paragraphs, tables, figures) and
rendered twice, to Markdown and to self-contained HTML, so the two never disagree.
"""

from __future__ import annotations

import base64
import html
import json
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..io import atomic_write_text, write_json

__all__ = ["PAPER", "MEASURE_LABELS", "load_schema", "validate_results", "paper_comparison", "build_blocks", "peers_blocks",
           "write_report"]

PAPER: dict[str, Any] = {
    "experts_k": 10,
    "expert_training_episodes": 7000,
    "comfort_threshold_g": 0.3,
    "expert_noise": 0.01,
    "baseline_noise": 0.2,
    "transitions": 275012,
    "table2": [[80131, 444], [52474, 141963]],  # rows predicted expert/baseline, columns true expert/baseline
    "table3": {
        "accuracy": 0.8076,
        "recall": 0.6043,
        "precision": 0.9945,
        "specificity": 0.7301,
        "f_score": 0.7518,
        "false_baseline_rate": 0.2700,
        "false_expert_rate": 0.0055,
    },
    "shaped_max_lat_acc_g": 0.01,  # Fig. 7, read by the authors' code as the proxy Δ speedY/Δt
    "gradient_positive": ["speedZ", "track10"],
    "gradient_negative": ["track9", *[f"track{i}" for i in range(11, 20)]],
}


def load_schema() -> dict[str, Any]:
    return json.loads(resources.files("comfort_irl.analysis").joinpath("results_schema.json").read_text())


def validate_results(results: Mapping[str, Any]) -> None:
    """Raise ``jsonschema.ValidationError`` (with the failing path) if ``results`` does not fit."""
    import jsonschema

    jsonschema.validate(instance=json.loads(json.dumps(results)), schema=load_schema())


def _fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:,.0f}"
    if isinstance(v, int):
        return f"{v:,}"
    return str(v)


def _pct(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.2f} %"


MEASURE_LABELS = {  # the comfort measures of rollout/measures.py, as the report names them
    "max_lat_acc_g": "max |a_y| physical [g]",
    "rms_lat_acc_g": "RMS a_y physical [g]",
    "max_lat_acc_proxy_g": "max |a_y| proxy [g]",
    "rms_lat_acc_proxy_g": "RMS a_y proxy [g]",
    "rms_lat_jerk_g_s": "RMS lateral jerk, filtered [g/s]",
    "max_lat_jerk_g_s": "max lateral jerk, filtered [g/s]",
    "iso2631_wd_rms_m_s2": "ISO 2631-1 W_d RMS [m/s²]",
    "time_above_0p1g_frac": "time with |a_y| ≥ 0.1 g",
    "time_above_threshold_frac": "time with |a_y| ≥ threshold",
    "rms_steer_rate_deg_s": "RMS steering rate [°/s]",
    "max_steer_rate_deg_s": "max steering rate [°/s]",
}
MEASURES_NOTE = (
    "Comfort measures (`rollout/measures.py`; choices and sources in docs/decisions.md): lateral jerk from the "
    "physical a_y after a 0.1 s centred moving average (the controls table's max jerk is the unfiltered one-step "
    "difference); the ISO 2631-1 W_d-weighted RMS of the lateral acceleration (band limiting 0.4–100 Hz, a-v "
    "transition at 2 Hz): its high-pass removes the quasi-static arcs, so it reads the sway a passenger feels, not "
    "the centripetal floor, and its band is the Annex C comfort reaction whose lower limit is the greatest at or "
    "below the value (< 0.315 m/s² not uncomfortable); time shares count control steps with |a_y| physical at or "
    "above 0.1 g and the threshold; the steering rate is the road-wheel angle's (command × 21°, rate-limited as "
    "the simulator does).")


def _share(v: float | None) -> str:
    return "–" if v is None else f"{100 * v:.1f} %"


def _wd(m: Mapping[str, Any] | None) -> str:
    """W_d RMS of one run with its comfort band, e.g. '0.052 (not uncomfortable)'."""
    if not m or m.get("iso2631_wd_rms_m_s2") is None:
        return "–"
    return f"{m['iso2631_wd_rms_m_s2']:.3f} ({m.get('iso2631_band')})"


def _median(sm: Mapping[str, Any] | None, key: str, digits: int = 3) -> str:
    """The median of one measure in a measures summary, '–' if absent."""
    v = (sm or {}).get(key)
    if not v:
        return "–"
    if key.startswith("time_above"):
        return _share(v["median"])
    return f"{v['median']:.{digits}g}"


def _measure_row(label: str, v: Mapping[str, Any], share: bool) -> list[Any]:
    """measure, median, min, max, CI of a measure's summary; a time share in per cent."""
    if share:
        return [label, _share(v["median"]), _share(v["min"]), _share(v["max"]),
                f"{_share(v['ci95'][0])}–{_share(v['ci95'][1])}"]
    return [label, v["median"], v["min"], v["max"], f"{v['ci95'][0]:.4g}–{v['ci95'][1]:.4g}"]


def paper_comparison(results: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Rows ``{quantity, paper, ours, note}``: every number the paper reports, beside ours."""
    rows: list[dict[str, Any]] = []
    ex = results.get("experts", {})
    rows.append({"quantity": "accepted expert models K", "paper": PAPER["experts_k"], "ours": ex.get("count"),
                 "note": f"{ex.get('attempts')} DDPG attempts (paper: {PAPER['expert_training_episodes']} episodes of TORCS)"})
    ds = results.get("datasets", {})
    n_tr = None
    if "expert" in ds and "baseline" in ds:
        n_tr = int(ds["expert"].get("transitions", 0)) + int(ds["baseline"].get("transitions", 0))
    rows.append({"quantity": "transitions (expert + baseline)", "paper": PAPER["transitions"], "ours": n_tr, "note": ""})
    course = results.get("course", {})
    rows.append({"quantity": "comfort threshold [g]", "paper": PAPER["comfort_threshold_g"], "ours": course.get("comfort_threshold_g"), "note": ""})
    clf = results.get("classifier", {}).get("train")
    if clf:
        ours = clf.get("indices_paper_convention", {})
        for name, value in PAPER["table3"].items():
            rows.append({"quantity": f"Table III {name.replace('_', ' ')} (paper's convention, training data)",
                         "paper": _pct(value), "ours": _pct(ours.get(name)), "note": ""})
    sh = results.get("shaped", {}).get("summary")
    if sh:
        px = sh["max_lat_acc_proxy_g"]
        ph = sh["max_lat_acc_g"]
        rows.append({"quantity": "shaped policy max |a_y|, proxy Δ speedY/Δt [g] (the paper's measure)",
                     "paper": PAPER["shaped_max_lat_acc_g"], "ours": round(px["median"], 4),
                     "note": f"median over {px['n']} seeds, range {px['min']:.4f}–{px['max']:.4f}, 95 % CI {px['ci95'][0]:.4f}–{px['ci95'][1]:.4f}"})
        pa = sh.get("max_lat_acc_proxy_after_start_g")
        if pa:
            rows.append({"quantity": "… the same after the first second (diagnostic: the flying start's hand-over left out)",
                         "paper": None, "ours": round(pa["median"], 4),
                         "note": f"range {pa['min']:.4f}–{pa['max']:.4f}; equal to the whole run's when the car's start "
                                 f"(steering 0, then the policy's first action) is not where the maximum is"})
        rows.append({"quantity": "shaped policy max |a_y|, physical v̇_y + v_x·ψ̇ [g]",
                     "paper": None, "ours": round(ph["median"], 4),
                     "note": f"course's centripetal floor {course.get('centripetal_floor_g', float('nan')):.3f} g; range {ph['min']:.4f}–{ph['max']:.4f}"})
        rows.append({"quantity": "shaped policies finishing the course within the threshold",
                     "paper": "1 of 1", "ours": _pct(sh.get("comfort_rate")), "note": ""})
    gr = results.get("gradients", {})
    if gr.get("agreement"):
        ag = gr["agreement"]
        rows.append({"quantity": "Fig. 8 gradient signs agreeing with the paper's reading",
                     "paper": "speedZ, track10 > 0; track9, track11–19 < 0", "ours": f"{ag.get('agree', '?')} of {ag.get('total', '?')}",
                     "note": ", ".join(ag.get("disagree", [])) and "disagree: " + ", ".join(ag.get("disagree", []))})
    return rows


Block = tuple  # ("h1"|"h2"|"p", text) | ("table", headers, rows) | ("img", path, caption)


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> Block:
    return ("table", list(headers), [[_fmt(c) for c in r] for r in rows])


def _course_geometry(course: Mapping[str, Any]) -> str:
    """'600 m, 12 m wide, tightest arc R = 500 m' from results.json's course entry (older
    results carry only the length)."""
    parts = [f"{course['length_m']:.0f} m"]
    if course.get("width_m") is not None:
        parts.append(f"{course['width_m']:g} m wide")
    if "min_radius_m" in course:
        r = course["min_radius_m"]
        parts.append("no arcs" if r is None else f"tightest arc R = {r:g} m")
    return ", ".join(parts)


def build_blocks(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[Block]:
    """The report's content. ``figures`` maps a figure name to its path relative to the run."""
    b: list[Block] = []
    course = results["course"]
    b.append(("h1", f"comfort-irl reproduction — profile `{results['profile']}`"))
    b.append(("p", (
        f"Course `{course['track']}` ({_course_geometry(course)}) at a target speed of {course['target_speed_kmh']:.0f} km/h. "
        f"A car that follows the road needs at least **{course['centripetal_floor_g']:.3f} g** of centripetal (physical) lateral "
        f"acceleration in the arcs (v²/R of the tightest): that floor stands beside every physical result below. Comfort threshold "
        f"{course['comfort_threshold_g']} g. Created {results.get('created', '')}."
    )))
    if results.get("controls"):
        b.extend(_controls_blocks(results["controls"], course, figures))
    b.append(("h2", "The paper's numbers beside ours"))
    b.append(_table(["quantity", "paper", "ours", "note"],
                    [[r["quantity"], r["paper"], r["ours"], r.get("note", "")] for r in results["paper_comparison"]]))

    ex = results["experts"]
    b.append(("h2", "1. Expert policies (DDPG, hand-written reward)"))
    b.append(("p", f"{ex['count']} of {ex['k_target']} wanted experts accepted after {ex['attempts']} attempts"
               + (" (attempt cap reached)." if ex.get("cap_hit") else ".")))
    if ex["accepted"]:
        b.append(_table(["expert", "seed", "max |a_y| physical [g]", "max |a_y| proxy [g]", "ISO 2631-1 W_d RMS [m/s²]",
                         "RMS lateral jerk [g/s]", "distance [m]", "time [s]"],
                        [[e["id"], e.get("seed"), e["max_lat_acc_g"], e["max_lat_acc_proxy_g"], _wd(e.get("measures")),
                          (e.get("measures") or {}).get("rms_lat_jerk_g_s"), e.get("distance_m"), e.get("time_s")]
                         for e in ex["accepted"]]))

    ds = results["datasets"]
    b.append(("h2", "2. Expert and baseline trajectories (Minari datasets)"))
    b.append(_table(["class", "episodes", "transitions", "share satisfying the comfort condition"],
                    [[c, ds[c]["episodes"], ds[c]["transitions"], _pct(ds[c].get("comfort_rate"))] for c in ("expert", "baseline")]))
    b.append(("p", "The paper's premise is that expert trajectories satisfy the comfort condition and baseline ones do not; "
                   "the last column says how often that holds here."))
    if all(ds[c].get("measures") for c in ("expert", "baseline")):
        me, mb = ds["expert"]["measures"], ds["baseline"]["measures"]
        b.append(("p", "**Comfort measures per class** (median over the class's episodes)"))
        b.append(_table(["measure", "expert", "baseline"],
                        [[label, _median(me, k, 4), _median(mb, k, 4)] for k, label in MEASURE_LABELS.items() if k in me or k in mb]
                        + [["ISO 2631-1 comfort band of the median", me.get("iso2631_band_of_median"), mb.get("iso2631_band_of_median")]]))
    for name, cap in (("fig5_expert", "Fig. 5 — lateral acceleration in an expert trajectory"),
                      ("fig6_baseline", "Fig. 6 — lateral acceleration in a baseline trajectory"),
                      ("trajectories_overlay", "All trajectories")):
        if name in figures:
            b.append(("img", figures[name], cap))

    clf = results["classifier"]
    b.append(("h2", "3. F(s) as a classifier of expert vs baseline states (Tables II–III)"))
    if clf.get("note"):
        b.append(("p", clf["note"]))
    for split in ("train", "heldout", "paper"):
        c = clf.get(split)
        if not c:
            continue
        m = c["matrix"]
        title = {"train": "training data", "heldout": "held-out split", "paper": "the paper's Table II"}[split]
        b.append(("p", f"**Confusion matrix, {title}** (rows predicted, columns true)"))
        b.append(_table(["", "true expert", "true baseline", "sum"],
                        [["pred. expert", m[0][0], m[0][1], m[0][0] + m[0][1]],
                         ["pred. baseline", m[1][0], m[1][1], m[1][0] + m[1][1]],
                         ["sum", m[0][0] + m[1][0], m[0][1] + m[1][1], sum(map(sum, m))]]))
        names = sorted(set(c["indices_textbook"]) | set(c["indices_paper_convention"]))
        b.append(_table(["index", "textbook definition", "paper's Table III convention"],
                        [[n.replace("_", " "), _pct(c["indices_textbook"].get(n)), _pct(c["indices_paper_convention"].get(n))] for n in names]))

    gr = results["gradients"]
    b.append(("h2", "4. Gradient of the state cost ∂q̃(s)/∂s per sensor (Fig. 8)"))
    if gr.get("note"):
        b.append(("p", gr["note"]))
    b.append(_table(["rank", "sensor", "mean", "median", "share positive", "paper's reading", "agrees"],
                    [[i + 1, s["name"], s["mean"], s["median"], _pct(s["share_positive"]), s.get("paper_sign", ""), s.get("agrees", "")]
                     for i, s in enumerate(gr["sensors"])]))
    if "fig8_gradients" in figures:
        b.append(("img", figures["fig8_gradients"], "Fig. 8 — histograms of ∂q̃(s)/∂s per sensor"))

    sh = results["shaped"]
    b.append(("h2", "5. DDPG trained on the learned shaped reward only (Fig. 7)"))
    if sh.get("note"):
        b.append(("p", sh["note"]))
    b.append(_table(["seed", "finished", "max |a_y| physical [g]", "max |a_y| proxy [g]", "proxy after the first 1 s [g]",
                     "ISO 2631-1 W_d RMS [m/s²] (band)", "RMS lateral jerk [g/s]", "time with |a_y| ≥ 0.1 g",
                     "distance [m]", "comfortable"],
                    [[s["seed"], s["success"], s["max_lat_acc_g"], s["max_lat_acc_proxy_g"],
                      s.get("max_lat_acc_proxy_after_start_g"), _wd(s.get("measures")),
                      (s.get("measures") or {}).get("rms_lat_jerk_g_s"), _share((s.get("measures") or {}).get("time_above_0p1g_frac")),
                      s["distance_m"], s.get("comfortable")]
                     for s in sh["seeds"]]))
    sm = sh["summary"]
    ms = sm.get("measures", {})
    b.append(_table(["measure", "median", "min", "max", "95 % CI of the median"],
                    [[k, sm[k]["median"], sm[k]["min"], sm[k]["max"], f"{sm[k]['ci95'][0]:.4f}–{sm[k]['ci95'][1]:.4f}"]
                     for k in ("max_lat_acc_g", "max_lat_acc_proxy_g", "max_lat_acc_proxy_after_start_g") if k in sm]
                    + [_measure_row(label, ms[k], k.startswith("time_above")) for k, label in MEASURE_LABELS.items()
                       if k in ms and k not in ("max_lat_acc_g", "max_lat_acc_proxy_g")]))
    if ms:
        b.append(("p", f"ISO 2631-1 comfort band of the median W_d RMS: **{ms.get('iso2631_band_of_median')}**."
                   + ("" if results.get("controls") else " " + MEASURES_NOTE)))  # else stated under the controls
    for name, rel in figures.items():
        if name.startswith("fig7"):
            b.append(("img", rel, f"Fig. 7 — lateral acceleration of the shaped-reward policy ({name[5:] or 'all seeds'})"))

    if results.get("transfer"):
        b.extend(_transfer_blocks(results["transfer"]))
    if results.get("sweep"):
        b.extend(_sweep_blocks(results["sweep"], figures))

    b.append(("h2", "Timings"))
    b.append(_table(["stage", "wall time [s]"], [[k, v] for k, v in results["timings"].items()]))
    return b


def _transfer_blocks(t: Mapping[str, Any]) -> list[Block]:
    """``comfort-irl transfer``: the reward learned on one course, trained on others."""
    b: list[Block] = [("h2", f"Transfer: the reward learned on `{t['trained_on']}` on other courses")]
    b.append(("p", f"Per course, the shaped stage's DDPG with the reward model learned on `{t['trained_on']}` (no new IRL) "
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


def _sweep_blocks(sw: Mapping[str, Any], figures: Mapping[str, str]) -> list[Block]:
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


def _ci(s: Mapping[str, Any] | None, digits: int = 3) -> str:
    if not s:
        return "–"
    return f"{s['median']:.{digits}f} ({s['ci95'][0]:.{digits}f}–{s['ci95'][1]:.{digits}f})"


def _diff(d: Mapping[str, Any] | None, digits: int = 3) -> str:
    if not d:
        return "–"
    return f"{d['diff']:+.{digits}f} ({d['ci95'][0]:+.{digits}f} to {d['ci95'][1]:+.{digits}f})"


def _controls_blocks(c: Mapping[str, Any], course: Mapping[str, Any], figures: Mapping[str, str]) -> list[Block]:
    """The first section: what the controls say about whether the learned reward carries the result."""
    b: list[Block] = [("h2", "Is it the learned reward? What the controls show")]
    b.extend(("p", v) for v in c.get("verdict", []))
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


def _render_md(blocks: Sequence[Block]) -> str:
    out = []
    for blk in blocks:
        kind = blk[0]
        if kind == "h1":
            out.append(f"# {blk[1]}\n")
        elif kind == "h2":
            out.append(f"## {blk[1]}\n")
        elif kind == "p":
            out.append(blk[1] + "\n")
        elif kind == "table":
            headers, rows = blk[1], blk[2]
            cell = lambda c: str(c).replace("|", "\\|")  # noqa: E731 - a literal | would split the cell
            out.append("| " + " | ".join(cell(h) for h in headers) + " |")
            out.append("|" + "|".join("---" for _ in headers) + "|")
            out.extend("| " + " | ".join(cell(c) for c in r) + " |" for r in rows)
            out.append("")
        elif kind == "img":
            out.append(f"![{blk[2]}]({blk[1]})\n\n*{blk[2]}*\n")
    return "\n".join(out)


def _inline_md(text: str) -> str:
    import re

    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", t)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", t)


def _render_html(blocks: Sequence[Block], run_dir: Path) -> str:
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>comfort-irl report</title><style>",
             "body{font-family:sans-serif;max-width:1000px;margin:2em auto;line-height:1.4}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}"
             "td:first-child,th:first-child{text-align:left}img{max-width:100%}figcaption{font-style:italic}",
             "</style></head><body>"]
    for blk in blocks:
        kind = blk[0]
        if kind in ("h1", "h2"):
            parts.append(f"<{kind}>{_inline_md(blk[1])}</{kind}>")
        elif kind == "p":
            parts.append(f"<p>{_inline_md(blk[1])}</p>")
        elif kind == "table":
            parts.append("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in blk[1]) + "</tr>")
            parts.extend("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in blk[2])
            parts.append("</table>")
        elif kind == "img":
            path = run_dir / blk[1]
            if path.exists():
                data = base64.b64encode(path.read_bytes()).decode()
                parts.append(f"<figure><img src='data:image/png;base64,{data}' alt='{html.escape(blk[2])}'>"
                             f"<figcaption>{html.escape(blk[2])}</figcaption></figure>")
            else:
                parts.append(f"<p><i>figure missing: {html.escape(blk[1])}</i></p>")
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(run_dir: str | Path, results: dict[str, Any], figures: Mapping[str, str]) -> dict[str, Path]:
    """Validate ``results`` (adding ``paper_comparison`` if absent) and write ``results.json``,
    ``report.md`` and ``report.html`` into ``run_dir``, atomically."""
    run_dir = Path(run_dir)
    results.setdefault("paper_comparison", paper_comparison(results))
    validate_results(results)
    blocks = build_blocks(results, figures) + peers_blocks(run_dir)
    return {
        "results": write_json(run_dir / "results.json", results),
        "report_md": atomic_write_text(run_dir / "report.md", _render_md(blocks)),
        "report_html": atomic_write_text(run_dir / "report.html", _render_html(blocks, run_dir)),
    }
