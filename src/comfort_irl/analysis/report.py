"""The run report: ``results.json`` (validated against the shipped schema), ``report.md`` and
``report.html`` (figures embedded), every number of the paper beside ours.

The report is built once as a list of blocks (headings, paragraphs, tables, figures) and
rendered twice, to Markdown and to self-contained HTML, so the two never disagree.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from ..io import atomic_write_text, write_json
from ..provenance import describe
from .render import MEASURE_LABELS, MEASURES_NOTE, Block, _measure_row, _median, _pct, _share, _table, _wd, render_html, render_md
from .sections import controls_blocks, grid_verdict, profiles_blocks, robustness_blocks, peers_blocks, reward_check_blocks, sweep_blocks, torcs_blocks, transfer_blocks
from .paper import PAPER

__all__ = ["PAPER", "MEASURE_LABELS", "machines_line", "load_schema", "validate_results", "paper_comparison", "shaped_verdict",
           "first_screen", "build_blocks", "peers_blocks",
           "write_report"]

def load_schema() -> dict[str, Any]:
    return json.loads(resources.files("comfort_irl.analysis").joinpath("results_schema.json").read_text())


def validate_results(results: Mapping[str, Any]) -> None:
    """Raise ``jsonschema.ValidationError`` (with the failing path) if ``results`` does not fit."""
    import jsonschema

    jsonschema.validate(instance=json.loads(json.dumps(results)), schema=load_schema())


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


def machines_line(machines: list[Mapping[str, Any]]) -> str:
    """Which CPU made the numbers and whether they are portable (``comfort_irl.numerics``)."""
    parts = []
    for m in machines:
        how = ("portable numerics: the same seeds give these bits on any x86-64-v3 CPU with the same library versions"
               if m["portable"] else f"{m['mode']} numerics: these bits are this CPU's")
        v = ", ".join(f"{k} {x}" for k, x in sorted(m.get("versions", {}).items()) if x)
        parts.append(f"{m['cpu_model']} ({how}; {v or 'versions unknown'}; {describe(m.get('code'))}) for {', '.join(m['stages'])}")
    return "Made on " + "; ".join(parts) + "."


def shaped_verdict(results: Mapping[str, Any]) -> str:
    """The shaped stage's result in one sentence, the verdict of a run without controls."""
    sh, course = results["shaped"], results["course"]
    seeds, sm = sh["seeds"], sh["summary"]
    n = len(seeds)
    trainer = next((s["trainer"] for s in seeds if s.get("trainer")), None)
    comfortable = sum(bool(s.get("comfortable")) for s in seeds)
    finished = sum(bool(s.get("success")) for s in seeds)
    return (f"**{trainer + ' trainer' if trainer else 'shaped stage'}**: the learned reward gave {comfortable}/{n} "
            f"comfortable policies (< {course['comfort_threshold_g']:g} g), {finished}/{n} finished, median max |a_y| "
            f"{sm['max_lat_acc_g']['median']:.3f} g physical, {sm['max_lat_acc_proxy_g']['median']:.4f} g proxy. This run "
            f"has no controls, so whether the learned reward carries this result is not tested (`comfort-irl controls`).")


def first_screen(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[Block]:
    """What the report opens with, before any long table: the verdict (the controls' sentences, or
    the shaped stage's result without controls) and the course map."""
    b: list[Block] = [("h1", f"comfort-irl reproduction — profile `{results['profile']}`")]
    verdict = (results.get("controls") or {}).get("verdict")
    if verdict:
        b.extend(("p", v) for v in verdict)
    else:
        b.append(("p", shaped_verdict(results)))
    rb = results.get("robustness")
    if rb and any(r["reward"] != "learned" for r in rb["rows"]):
        # the controls' verdict is one corner (the run's bound, first finish); the grid's four cells say the rest
        b.append(("p", f"**Every cell of the 2 × 2 grid** ({rb.get('trainer', 'plain')} trainer, actor bound × stop, "
                       f"{len(rb['seeds'])} seeds each; comfortable of n, median max |a_y| physical, one-sided Fisher p "
                       "that the learned reward is comfortable more often):"))
        b.extend(("p", v) for v in grid_verdict(rb))
    cm = results.get("course_map")
    if cm and "course_map" in figures:
        beside = (f"per trainer, the learned reward beside {cm['control']}" if cm["source"] == "controls"
                  else "the shaped stage's policies")
        b.append(("img", figures["course_map"], f"The line each reported policy drove, coloured by |a_y| physical: {beside}. "
                                                + cm.get("note", "")))
    return b


def acceptance_sentence(ex: Mapping[str, Any], course: Mapping[str, Any]) -> str:
    """How the expert search accepted a policy: with its noisy runs, or on the noise-free run alone."""
    thr = course.get("comfort_threshold_g")
    n = ex.get("noisy_runs") or 0
    if not n:
        return (f"An attempt was accepted at its first noise-free course run that finished under {thr} g "
                "(experts.noisy_runs = 0: its noisy trajectories were not tested).")
    noise = ex.get("noise") or {}
    w = noise.get("width")
    what = f"±{w:g} {noise.get('distribution', '')}".rstrip() if isinstance(w, (int, float)) else "the expert noise"
    return (f"An attempt was accepted only when its noise-free course run and {n} runs with the expert trajectories' "
            f"steering noise ({what}, experts.noisy_runs = {n}) all finished under {thr} g.")


def premise_sentence(ds: Mapping[str, Any], course: Mapping[str, Any]) -> str:
    """The experts' trajectories against the premise, their median max |a_y| beside the course's floor."""
    e = ds.get("expert") or {}
    med, floor = e.get("max_lat_acc_g_median"), course.get("centripetal_floor_g")
    if not isinstance(med, (int, float)) or not isinstance(floor, (int, float)):
        return ""
    return (f"The expert trajectories: {_pct(e.get('comfort_rate'))} satisfy it; their median max |a_y| physical is "
            f"{med:.3f} g, beside the course's centripetal floor of {floor:.3f} g (v²/R of the tightest arc at the target "
            f"speed: no car that follows the road stays below it) and the threshold of {course.get('comfort_threshold_g')} g.")


def build_blocks(results: Mapping[str, Any], figures: Mapping[str, str]) -> list[Block]:
    """The report's content. ``figures`` maps a figure name to its path relative to the run."""
    b: list[Block] = first_screen(results, figures)
    course = results["course"]
    b.append(("p", (
        f"Course `{course['track']}` ({_course_geometry(course)}) at a target speed of {course['target_speed_kmh']:.0f} km/h. "
        f"A car that follows the road needs at least **{course['centripetal_floor_g']:.3f} g** of centripetal (physical) lateral "
        f"acceleration in the arcs (v²/R of the tightest): that floor stands beside every physical result below. Comfort threshold "
        f"{course['comfort_threshold_g']} g. Created {results.get('created', '')}."
    )))
    if results.get("machines"):
        b.append(("p", machines_line(results["machines"])))
    if results.get("profiles"):
        b.extend(profiles_blocks(results["profiles"]))
    if results.get("controls"):
        b.extend(controls_blocks(results["controls"], course, figures, verdict=False))  # the verdict opens the report
    if results.get("robustness"):
        b.extend(robustness_blocks(results["robustness"]))
    b.append(("h2", "The paper's numbers beside ours"))
    b.append(_table(["quantity", "paper", "ours", "note"],
                    [[r["quantity"], r["paper"], r["ours"], r.get("note", "")] for r in results["paper_comparison"]]))

    ex = results["experts"]
    b.append(("h2", "1. Expert policies (DDPG, hand-written reward)"))
    b.append(("p", f"{ex['count']} of {ex['k_target']} wanted experts accepted after {ex['attempts']} attempts"
               + (" (attempt cap reached)" if ex.get("cap_hit") else "")
               + (f" in {ex['wall_s']:.0f} s" if isinstance(ex.get("wall_s"), (int, float)) else "") + ". "
               + acceptance_sentence(ex, course)))
    if ex["accepted"]:
        b.append(_table(["expert", "seed", "max |a_y| physical [g]", "max |a_y| proxy [g]", "ISO 2631-1 W_d RMS [m/s²]",
                         "RMS lateral jerk [g/s]", "distance [m]", "time [s]"],
                        [[e["id"], e.get("seed"), e["max_lat_acc_g"], e["max_lat_acc_proxy_g"], _wd(e.get("measures")),
                          (e.get("measures") or {}).get("rms_lat_jerk_g_s"), e.get("distance_m"), e.get("time_s")]
                         for e in ex["accepted"]]))

    ds = results["datasets"]
    b.append(("h2", "2. Expert and baseline trajectories (Minari datasets)"))
    b.append(_table(["class", "episodes", "transitions", "share satisfying the comfort condition",
                     "median max |a_y| physical [g]"],
                    [[c, ds[c]["episodes"], ds[c]["transitions"], _pct(ds[c].get("comfort_rate")), ds[c].get("max_lat_acc_g_median")]
                     for c in ("expert", "baseline")]))
    b.append(("p", "The paper's premise is that expert trajectories satisfy the comfort condition and baseline ones do not; "
                   "the share column says how often that holds here. " + premise_sentence(ds, course)))
    if all(ds[c].get("measures") for c in ("expert", "baseline")):
        me, mb = ds["expert"]["measures"], ds["baseline"]["measures"]
        b.append(("p", "**Comfort measures per class** (median over the class's episodes)"))
        b.append(_table(["measure", "expert", "baseline"],
                        [[label, _median(me, k, 4), _median(mb, k, 4)] for k, label in MEASURE_LABELS.items() if k in me or k in mb]
                        + [["ISO 2631-1 comfort band of the median", me.get("iso2631_band_of_median"), mb.get("iso2631_band_of_median")]]))
    for name, cap in (("fig5_expert", "Fig. 5 — lateral acceleration in an expert trajectory"),
                      ("fig6_baseline", "Fig. 6 — lateral acceleration in a baseline trajectory"),
                      ("trajectories_overlay", "All trajectories: the experts' lines in front of the baselines' "
                                               "5–95 % band and median along distance")):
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
    if results.get("reward_check"):
        b.extend(reward_check_blocks(results["reward_check"], figures))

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
        b.extend(transfer_blocks(results["transfer"]))
    if results.get("sweep"):
        b.extend(sweep_blocks(results["sweep"], figures))

    b.append(("h2", "Timings"))
    b.append(_table(["stage", "wall time [s]"], [[k, v] for k, v in results["timings"].items()]))
    return b


def write_report(run_dir: str | Path, results: dict[str, Any], figures: Mapping[str, str]) -> dict[str, Path]:
    """Validate ``results`` (adding ``paper_comparison`` if absent) and write ``results.json``,
    ``report.md`` and ``report.html`` into ``run_dir``, atomically."""
    run_dir = Path(run_dir)
    results.setdefault("paper_comparison", paper_comparison(results))
    validate_results(results)
    blocks = build_blocks(results, figures) + torcs_blocks(run_dir, results) + peers_blocks(run_dir)
    return {
        "results": write_json(run_dir / "results.json", results),
        "report_md": atomic_write_text(run_dir / "report.md", render_md(blocks)),
        "report_html": atomic_write_text(run_dir / "report.html", render_html(blocks, run_dir)),
    }
