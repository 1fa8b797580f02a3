"""The report's "Built-in vs TORCS" section, from ``RUN/torcs/compare.json`` (``comfort-irl torcs
compare``) beside the run's own results: (a) the same experts with the same noise seeds driven in
both simulators; (b) a run reproduced on TORCS: its Table III, datasets, shaped stage and
controls beside this run's and the paper's. The closing sentences are computed from the numbers."""

from __future__ import annotations

from typing import Any, Mapping

from .paper import PAPER
from .render import Block, _ci, _pct, _table

__all__ = ["torcs_compare_blocks", "torcs_verdict"]

INDEX_LABELS = {"accuracy": "accuracy", "recall": "recall", "precision": "precision", "specificity": "specificity",
                "f_score": "F-measure"}
CONVENTIONS = {"indices_paper_convention": "paper's convention", "indices_textbook": "textbook"}
SPLITS = {"train": "training data", "heldout": "held-out split"}


def _count(rate: float | None, n: int | None) -> str:
    return "–" if rate is None or not n else f"{round(rate * n)}/{n}"


def _g(v: float | None, digits: int = 3) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _drive_blocks(d: Mapping[str, Any]) -> list[Block]:
    sm = d["summary"]
    b: list[Block] = [("p", f"**The same experts in both simulators.** The first {d['experts']} experts of this run, each "
                            f"once with the expert and once with the baseline steering noise (uniform ±w), rollout seed "
                            f"{d['seed']} + k for expert k in both (the same noise sequence per control step): the built-in "
                            f"env and TORCS 1.3.7 with this project's SCR robot on the exported course (rolling start, "
                            f"80 km/h at the line; reply timeout {d.get('reply_timeout_ms', 1000):g} ms). Max |a_y| after "
                            f"the first second; medians over the experts.")]
    rows = []
    for cls, s in sm.items():
        n, w = s["n"], d["noise"][cls]
        fin, dist = s["finished"], s["median_distance_m"]
        ph, px = s["median_max_abs_ay_physical_g"], s["median_max_abs_ay_proxy_g"]
        rows.append([f"{cls} noise ±{w:g}: finished", f"{fin['builtin']}/{n}", f"{fin['torcs']}/{n}"])
        rows.append([f"{cls} noise: median distance [m]", _g(dist["builtin"], 1), _g(dist["torcs"], 1)])
        rows.append([f"{cls} noise: median max |a_y| physical / proxy [g]", f"{_g(ph['builtin'])} / {_g(px['builtin'])}",
                     f"{_g(ph['torcs'])} / {_g(px['torcs'])}"])
    b.append(_table(["", "built-in", "TORCS 1.3.7"], rows))
    b.append(("p", "Median RMS difference of the lateral position along distRaced, over the distance both runs drove: "
                   + ", ".join(f"{_g(s['median_rms_lateral_diff_m'], 2)} m ({cls} noise)" for cls, s in sm.items()) + "."))
    if d.get("figure"):
        b.append(("img", d["figure"], f"Lateral position along distRaced of {d.get('overlay_expert', 'one expert')}, "
                                      f"built-in and TORCS, same noise seed"))
    return b


def _table3_rows(results: Mapping[str, Any], t: Mapping[str, Any]) -> list[list[Any]]:

    rows = [["paper (Table III)"] + [_pct(PAPER["table3"].get(k)) for k in INDEX_LABELS]]
    clf = results.get("classifier", {})
    for split, split_label in SPLITS.items():
        for conv, conv_label in CONVENTIONS.items():
            for label, c in (("built-in", clf.get(split)), ("TORCS", t["table3"].get(split))):
                idx = (c or {}).get(conv)
                if idx:
                    rows.append([f"{label}, {split_label}, {conv_label}"] + [_pct(idx.get(k)) for k in INDEX_LABELS])
    return rows


def _paper_transitions() -> dict[str, int]:

    m = PAPER["table2"]  # rows predicted, columns true expert / baseline
    return {"expert": m[0][0] + m[1][0], "baseline": m[0][1] + m[1][1]}


def _shaped_n(sh: Mapping[str, Any]) -> int | None:
    return len(sh.get("seeds") or []) or (sh.get("summary", {}).get("max_lat_acc_g") or {}).get("n")


def _controls_rows(results: Mapping[str, Any], t: Mapping[str, Any]) -> list[list[Any]]:
    own = {(c["trainer"], c["reward"]): c for c in (results.get("controls") or {}).get("conditions", [])}
    other = {(c["trainer"], c["reward"]): c for c in t.get("controls", [])}
    rows = []
    for key in list(own) + [k for k in other if k not in own]:
        a, b = own.get(key), other.get(key)
        cells = []
        for c in (a, b):
            sm = (c or {}).get("summary", {})
            cells.append((_count(sm.get("success_rate"), (c or {}).get("n")), _count(sm.get("comfort_rate"), (c or {}).get("n")),
                          _ci(sm.get("max_lat_acc_g"))))
        rows.append([key[0], key[1], cells[0][0], cells[1][0], cells[0][1], cells[1][1], cells[0][2], cells[1][2]])
    return rows


def _torcs_run_blocks(results: Mapping[str, Any], t: Mapping[str, Any]) -> list[Block]:
    b: list[Block] = [("p", f"**The pipeline on TORCS data.** The run `{t['path']}` (profile `{t.get('profile')}`, config "
                            f"digest {t.get('config_hash')}, simulator `{t.get('simulator') or '?'}`) ran every stage on "
                            f"TORCS; beside it this run (profile `{results.get('profile')}`, config digest "
                            f"{results.get('config_hash')}) and the paper.")]
    b.append(("p", "**Table III** (F(s) > 0 classifies a state expert; the paper's convention as in section 3)"))
    b.append(_table(["data, convention"] + list(INDEX_LABELS.values()), _table3_rows(results, t)))
    paper_tr, ds = _paper_transitions(), results.get("datasets", {})
    b.append(_table(["class", "paper: transitions", "built-in: episodes", "built-in: transitions", "TORCS: episodes",
                     "TORCS: transitions"],
                    [[c, paper_tr[c], (ds.get(c) or {}).get("episodes"), (ds.get(c) or {}).get("transitions"),
                      t["datasets"][c]["episodes"], t["datasets"][c]["transitions"]] for c in ("expert", "baseline")]))
    sh_b, sh_t = results.get("shaped", {}), t["shaped"]
    sb, st = sh_b.get("summary", {}), sh_t.get("summary", {})
    nb, nt = _shaped_n(sh_b), _shaped_n(sh_t)

    b.append(("p", "**DDPG on the learned shaped reward only** (medians over seeds, 95 % bootstrap intervals)"))
    b.append(_table(["", "paper", "built-in", "TORCS"],
                    [["seeds", "–", nb, nt],
                     ["finished", "–", _count(sb.get("success_rate"), nb), _count(st.get("success_rate"), nt)],
                     ["comfortable", "–", _count(sb.get("comfort_rate"), nb), _count(st.get("comfort_rate"), nt)],
                     ["max |a_y| physical [g]", "–", _ci(sb.get("max_lat_acc_g")), _ci(st.get("max_lat_acc_g"))],
                     ["max |a_y| proxy [g]", PAPER["shaped_max_lat_acc_g"], _ci(sb.get("max_lat_acc_proxy_g"), 4),
                      _ci(st.get("max_lat_acc_proxy_g"), 4)]]))
    if t.get("controls") or results.get("controls"):
        b.append(("p", "**The controls in both simulators** (finished, comfortable, median max |a_y| physical with its "
                       "95 % interval)"))
        b.append(_table(["trainer", "reward", "finished built-in", "finished TORCS", "comfortable built-in",
                         "comfortable TORCS", "max |a_y| built-in [g]", "max |a_y| TORCS [g]"], _controls_rows(results, t)))
    return b


def _pts(a: float, b: float) -> float:
    return 100 * (a - b)


def torcs_verdict(compare: Mapping[str, Any], results: Mapping[str, Any]) -> list[str]:
    """Plain sentences on what holds in both simulators and what differs, from the numbers."""
    out = []
    d = compare.get("drive")
    if d:
        parts = []
        for cls, s in d["summary"].items():
            fb, ft, n = s["finished"]["builtin"], s["finished"]["torcs"], s["n"]
            rel = "as many as" if fb == ft else ("fewer than" if ft < fb else "more than")
            parts.append(f"with the {cls} noise {ft}/{n} runs finish in TORCS, {rel} built-in ({fb}/{n})")
        out.append("The drive: " + "; ".join(parts) + ".")
    t = compare.get("torcs_run")
    if t:
    
        ours = ((results.get("classifier") or {}).get("train") or {}).get("indices_paper_convention") or {}
        theirs = (t["table3"].get("train") or {}).get("indices_paper_convention") or {}
        for k in ("accuracy", "f_score"):
            if k in ours and k in theirs:
                p, a, b = PAPER["table3"][k], ours[k], theirs[k]
                gap = abs(_pts(b, a))
                near = gap < min(abs(_pts(a, p)), abs(_pts(b, p)))
                out.append(f"Table III {INDEX_LABELS[k]} (paper's convention, training data): {_pct(a)} built-in, "
                           f"{_pct(b)} on TORCS, {_pct(p)} in the paper; the simulators differ by {gap:.2f} points, "
                           + ("less than either differs from the paper: the simulator does not account for the "
                              "distance to the paper's Table III." if near else "no less than one of them differs from the paper."))
        ds, paper_tr = results.get("datasets", {}), _paper_transitions()
        counts = [("the paper", paper_tr["expert"], paper_tr["baseline"])]
        if all(c in ds for c in ("expert", "baseline")):
            counts.append(("the built-in run", ds["expert"]["transitions"], ds["baseline"]["transitions"]))
        counts.append(("the TORCS run", t["datasets"]["expert"]["transitions"], t["datasets"]["baseline"]["transitions"]))
        more = [f"{w} ({b:,} against {e:,})" for w, e, b in counts if b > e]
        fewer = [f"{w} ({b:,} against {e:,})" for w, e, b in counts if b <= e]
        out.append("Baseline trajectories hold more transitions than expert ones in " + (" and ".join(more) or "none of them")
                   + (f"; as many or fewer in {' and '.join(fewer)}" if fewer else "")
                   + " (a baseline that leaves the road early is short).")
        sb, st = (results.get("shaped") or {}).get("summary", {}), t["shaped"].get("summary", {})
        nb, nt = _shaped_n(results.get("shaped") or {}), _shaped_n(t["shaped"])
        if "comfort_rate" in sb and "comfort_rate" in st:
            cb, ct = round(sb["comfort_rate"] * nb), round(st["comfort_rate"] * nt)
            state = ("every seed is comfortable in both" if cb == nb and ct == nt else
                     "no seed is comfortable in either" if cb == 0 and ct == 0 else "the comfortable share differs")
            out.append(f"The shaped-reward policy: comfortable {cb}/{nb} built-in and {ct}/{nt} on TORCS ({state}).")
        own = {(c["trainer"], c["reward"]): c for c in (results.get("controls") or {}).get("conditions", [])}
        both = [(f"{c['trainer']}/{c['reward']}", own[k]["summary"]["comfort_rate"], c["summary"]["comfort_rate"])
                for c in t.get("controls", []) for k in [(c["trainer"], c["reward"])] if k in own]
        if both:
            same = [k for k, a, b in both if abs(a - b) < 1e-9]
            hi = [k for k, a, b in both if b > a + 1e-9]
            lo = [k for k, a, b in both if b < a - 1e-9]
            parts = [f"{label} {', '.join(ks)}" for label, ks in (("the same for", same), ("higher on TORCS for", hi),
                                                                   ("lower on TORCS for", lo)) if ks]
            out.append(f"Controls, share of seeds comfortable (of the {len(both)} conditions in both runs): "
                       + "; ".join(parts) + ".")
        if t.get("profile") != results.get("profile"):
            out.append(f"The runs are of different profiles (`{results.get('profile')}` built-in, `{t.get('profile')}` on "
                       f"TORCS): dataset sizes, seeds and budgets differ with them, not only the simulator.")
    return out


def torcs_compare_blocks(compare: Mapping[str, Any], results: Mapping[str, Any]) -> list[Block]:
    b: list[Block] = [("h2", "Built-in vs TORCS")]
    b.append(("p", f"`comfort-irl torcs compare` (RUN/torcs/compare.json), course `{compare['course']['track']}`."))
    if compare.get("drive"):
        b.extend(_drive_blocks(compare["drive"]))
    if compare.get("torcs_run"):
        b.extend(_torcs_run_blocks(results, compare["torcs_run"]))
    b.extend(("p", s) for s in torcs_verdict(compare, results))
    return b
