"""The numbers the README and docs/ quote, taken from runs and nowhere else.

``summarise_run`` reads a finished run (``results.json``, ``peers/results.json``,
``torcs/compare.json``) into a small entry; the entries, keyed by profile, form the committed
``docs/results/summary.json``. ``render_blocks`` turns that summary into Markdown tables, each
opening with a line that names the runs behind it (profile, commit, seeds, CPU). The pages hold
the tables between markers::

    <!-- generated: NAME -->
    ...
    <!-- end generated: NAME -->

``apply_blocks`` rewrites what is between them; ``check_blocks`` says which differ from the
summary, and ``stray_numbers`` finds run numbers written by hand outside them. ``comfort-irl docs``
runs all of it; tests/test_docs_numbers.py fails when a page and the summary disagree.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from ..io import ArtifactError, read_json
from ..provenance import describe
from .stats import fisher_exact_greater

from .performance_page import PERF_BLOCKS
__all__ = ["SCHEMA", "BLOCKS", "summarise_run", "merge_summary", "render_blocks", "apply_blocks", "check_blocks",
           "stray_numbers", "load_summary", "DocsError"]

SCHEMA = "comfort-irl docs summary 2"
REWARD_LABELS = {"learned": "**learned (LogReg-IRL, eq. 24)**", "kai": "`kai`", "tutorial": "`tutorial`",
                 "survival": "survival (+1 per step)", "permuted": "permuted labels",
                 "oracle": "oracle (reads physical a_y: upper bound)"}
PROFILE_LABELS = {"paper": "paper profile (one frame, white ±0.2 baselines)",
                  "history": "history profile (two delta frames, ±0.05 held 0.5 s)"}
MARKER = re.compile(r"^<!-- generated: ([\w-]+) -->\n(.*?)^<!-- end generated: ([\w-]+) -->", re.S | re.M)  # on lines of their own


class DocsError(ValueError):
    """A page or summary that cannot be written as asked: names the file and what was expected."""


# ---------------------------------------------------------------------------------------------
# from a run to its summary entry


def _med(s: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """A metric summary cut to what a table prints: median and its 95 % interval."""
    if not s or s.get("median") is None:
        return None
    return {"median": s["median"], "ci95": list(s["ci95"]) if s.get("ci95") else None, "n": s.get("n")}


def _counts(seeds: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    return {"n": len(seeds), "comfortable": sum(bool(s.get("comfortable")) for s in seeds),
            "finished": sum(bool(s.get("success")) for s in seeds)}


def _condition(c: Mapping[str, Any]) -> dict[str, Any]:
    sm = c["summary"]
    ms = sm.get("measures") or {}
    band = [s["measures"]["iso2631_band"] for s in c.get("seeds", []) if (s.get("measures") or {}).get("iso2631_band")]
    return {**_counts(c.get("seeds", [])), "max_lat_acc_g": _med(sm.get("max_lat_acc_g")),
            "max_lat_acc_proxy_g": _med(sm.get("max_lat_acc_proxy_g")),
            "iso2631_wd_rms_m_s2": _med(ms.get("iso2631_wd_rms_m_s2")), "max_lat_jerk_g_s": _med(ms.get("max_lat_jerk_g_s")),
            "not_uncomfortable": sum(b == "not uncomfortable" for b in band),
            "selected_env_steps": _med(sm.get("selected_env_steps")),
            "p_learned_better": c.get("comfort_p_learned_better")}


def _rho(g: Mapping[str, Any], target: str) -> dict[str, Any] | None:
    r = (g.get("cost") or {}).get(target)
    return None if not r or r.get("rho") is None else {"rho": r["rho"], "ci95": list(r["ci95"]) if r.get("ci95") else None}


def _peers(path: Path) -> dict[str, Any] | None:
    if not path.exists():
        return None
    p = read_json(path)
    rows = [{"method": r["method"], "key": r["key"], "n": r["n"], "finished": r["finished"], "comfortable": r["comfortable"],
             "max_lat_acc_g": _med(r.get("max_lat_acc_g"))} for r in p["rows"]]
    return {"seeds": p["seeds"], "trainers": p["trainers"], "versions": p.get("versions", {}), "rows": rows,
            "wall_s": p.get("wall_s", {})}


def _torcs(path: Path) -> dict[str, Any] | None:
    if not path.exists():
        return None
    t = read_json(path)
    drive = t.get("drive")
    out: dict[str, Any] = {}
    if drive:
        out["drive"] = {"experts": drive.get("experts"), "noise": drive.get("noise"),
                        "summary": {cls: {"n": s["n"], "finished": s["finished"],
                                          "median_max_abs_ay_physical_g": s["median_max_abs_ay_physical_g"],
                                          "median_rms_lateral_diff_m": s.get("median_rms_lateral_diff_m")}
                                    for cls, s in drive["summary"].items()}}
    sh = t.get("shaped")
    if sh:
        out["shaped"] = {"trainer": sh.get("trainer"), "summary": sh["summary"]}
    if t.get("torcs_run"):
        out["torcs_run"] = {"run": t["torcs_run"].get("run")}
    return out or None


def summarise_run(run_dir: str | Path, *, name: str | None = None) -> dict[str, Any]:
    """The entry of one finished run: where it is, what made it (CPU, numerics, commit), its seeds,
    and the numbers the docs quote. Raises ``DocsError`` naming the file when a part is missing."""
    run = Path(run_dir)
    path = run / "results.json"
    if not path.exists():
        raise DocsError(f"{path}: no results.json (run `comfort-irl analyse --run {run}` first)")
    r = read_json(path)
    for key in ("profile", "course", "shaped", "machines", "timings"):
        if key not in r:
            raise DocsError(f"{path}: field {key!r} is missing (a results.json of schema_version 1 from `comfort-irl analyse` was expected)")
    entry: dict[str, Any] = {
        "run": str(name or run), "profile": r["profile"], "created": r.get("created"), "config_hash": r.get("config_hash"),
        "machines": [{"cpu_model": m["cpu_model"], "mode": m["mode"], "portable": m["portable"],
                      "code": describe(m.get("code")), "stages": m["stages"]} for m in r["machines"]],
        "course": {k: r["course"].get(k) for k in ("track", "length_m", "centripetal_floor_g", "comfort_threshold_g")},
        "seeds": [s["seed"] for s in r["shaped"]["seeds"]],
        "timings": r["timings"],
        "shaped": {**_counts(r["shaped"]["seeds"]), "max_lat_acc_g": _med(r["shaped"]["summary"].get("max_lat_acc_g")),
                   "max_lat_acc_proxy_g": _med(r["shaped"]["summary"].get("max_lat_acc_proxy_g"))},
        "paper_comparison": [{k: row.get(k) for k in ("quantity", "paper", "ours")} for row in r.get("paper_comparison", [])],
    }
    if r.get("controls"):
        entry["controls"] = {f"{c['reward']}/{c['trainer']}": _condition(c) for c in r["controls"]["conditions"]}
        entry["verdict"] = list(r["controls"].get("verdict", []))
    if r.get("reward_check"):
        entry["reward_check"] = {g["name"]: {t: _rho(g, t) for t in ("lat_acc_g", "lat_acc_proxy_g", "oracle_cost")
                                             if t in g.get("cost", {})}
                                 for g in r["reward_check"]["groups"]}
    if r.get("robustness"):
        rb = r["robustness"]
        entry["robustness"] = {"seeds": rb.get("seeds"), "control": rb.get("control"),
                               "rows": [{"bound": x["bound"], "stop": x["stop"], "reward": x["reward"], "n": x["n"],
                                         "comfortable": x["comfortable"], "finished": x["finished"],
                                         "max_lat_acc_g": _med(x["summary"].get("max_lat_acc_g"))} for x in rb["rows"]]}
    if r.get("transfer"):
        tr = r["transfer"]
        entry["transfer"] = {"trainer": tr.get("trainer"), "seeds": tr.get("seeds"), "control": tr.get("control"),
                             "courses": [{"track": c["track"], "floor_g": c.get("centripetal_floor_g"),
                                          "conditions": {x["reward"]: {**_counts(x.get("seeds", [])),
                                                                       "max_lat_acc_g": _med(x["summary"].get("max_lat_acc_g"))}
                                                         for x in c["conditions"]}} for c in tr["courses"]]}
    peers = _peers(run / "peers" / "results.json")
    if peers:
        entry["peers"] = peers
    torcs = _torcs(run / "torcs" / "compare.json")
    if torcs:
        entry["torcs"] = torcs
    return _rounded(entry)


def _rounded(x: Any, digits: int = 6) -> Any:
    """``x`` with every float to ``digits`` significant digits: more than any table prints, and a
    summary whose diff a person can read."""
    if isinstance(x, float):
        return float(f"{x:.{digits}g}")
    if isinstance(x, dict):
        return {k: _rounded(v, digits) for k, v in x.items()}
    if isinstance(x, list):
        return [_rounded(v, digits) for v in x]
    return x


def merge_summary(previous: Mapping[str, Any] | None, entries: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The summary with ``entries`` put in by run (a run given again replaces its entry). Each
    table takes, per profile, the newest run that has its part; a run no table takes any more
    (every part it has is in a newer run of its profile) is dropped."""
    prev = dict((previous or {}).get("runs", {})) if (previous or {}).get("schema") == SCHEMA else {}
    runs = {**prev, **{e["run"]: dict(e) for e in entries}}
    summary = {"schema": SCHEMA, "runs": runs}
    used: dict[str, set[str]] = {}  # run -> the parts a table takes from it
    for name in BLOCKS:
        for e in _view(summary, name)["runs"].values():
            for src in e["_sources"]:
                used.setdefault(src["run"], set()).add(src["part"] or PARTS[name][0])
    order = sorted((r for r in runs if r in used), key=lambda r: (runs[r]["profile"] != "paper", runs[r]["profile"], r))
    # each run keeps what names it and the parts tables take from it, nothing superseded
    return {"schema": SCHEMA, "runs": {r: {k: v for k, v in runs[r].items() if k in IDENTITY or k in used[r]} for r in order}}


IDENTITY = ("run", "profile", "created", "config_hash", "machines", "course", "seeds")


# which parts of a run each table reads; the first one decides whether a profile has a column
PARTS: dict[str, tuple[str, ...]] = {
    "readme-results": ("controls", "torcs"), "runs": ("seeds",), "timings": ("timings",), "headline": ("controls",),
    "constrained": ("controls",), "discriminating": ("controls",), "verdict": ("verdict",), "robustness": ("robustness",), "reward-check": ("reward_check",),
    "transfer": ("transfer",), "measures": ("controls",), "paper": ("paper_comparison",), "peers": ("peers",),
    "torcs": ("torcs",),
}
PART_LABELS = {"torcs": "TORCS", "peers": "peers", "robustness": "robustness", "transfer": "transfer"}


def _newest(summary: Mapping[str, Any], profile: str, part: str) -> Mapping[str, Any] | None:
    have = [e for e in summary["runs"].values() if e["profile"] == profile and e.get(part)]
    return max(have, key=lambda e: (e.get("created") or "", e["run"])) if have else None


def _view(summary: Mapping[str, Any], block: str) -> dict[str, Any]:
    """``{"runs": {profile: entry}}`` for one table: per profile the newest run with the table's
    first part, the other parts from the newest run that has each, and ``_sources`` the runs used."""
    parts = PARTS[block]
    profiles = sorted({e["profile"] for e in summary["runs"].values()}, key=lambda p: (p != "paper", p))
    runs = {}
    for p in profiles:
        first = _newest(summary, p, parts[0])
        if first is None:
            continue
        e, sources = dict(first), [{"run": first["run"], "part": None}]
        for part in parts[1:]:
            other = _newest(summary, p, part)
            e.pop(part, None)
            if other is not None:
                e[part] = other[part]
                if other["run"] != first["run"]:
                    sources.append({"run": other["run"], "part": part})
        e["_sources"] = sources
        runs[p] = e
    return {"schema": summary["schema"], "runs": runs, "_all": summary["runs"]}


# ---------------------------------------------------------------------------------------------
# from the summary to the tables


def _g(s: Mapping[str, Any] | None, ci: bool = True, digits: int = 3) -> str:
    if not s:
        return "–"
    text = f"{s['median']:.{digits}f} g"
    if ci and s.get("ci95"):
        lo, hi = s["ci95"]
        text += f" ({lo:.{digits}f}–{hi:.{digits}f})"
    return text


def _p(p: float | None) -> str:
    """A p value as the docs print it: two significant digits, powers of ten below 0.001."""
    if p is None:
        return "–"
    if p >= 0.001:
        return f"{p:.2g}"
    mant, exp = f"{p:.0e}".split("e")
    sup = str(int(exp)).translate(str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹"))
    return f"{mant}·10{sup}"


def _rho_cell(r: Mapping[str, Any] | None) -> str:
    if not r:
        return "–"
    lo, hi = r["ci95"] or (None, None)
    return f"{r['rho']:+.2f}" + (f" [{lo:+.2f}, {hi:+.2f}]" if lo is not None else "")


def _count(c: Mapping[str, Any]) -> str:
    text = f"{c['comfortable']}/{c['n']}"
    if c["finished"] == c["n"]:
        return text
    return f"{text} ({c['finished'] or 'none'} finished)"


def _seeds(seeds: Sequence[int] | None) -> str:
    if not seeds:
        return "–"
    s = sorted(seeds)
    return f"{s[0]}–{s[-1]}" if s == list(range(s[0], s[-1] + 1)) and len(s) > 2 else ", ".join(map(str, s))


def _cpu(entry: Mapping[str, Any]) -> str:
    return "; ".join(f"{m['cpu_model']}, {m['mode']} numerics" for m in entry["machines"] if "analyse" not in m["stages"]
                     or len(entry["machines"]) == 1) or entry["machines"][0]["cpu_model"]


def _commits(entry: Mapping[str, Any]) -> str:
    return ", ".join(dict.fromkeys(m["code"] for m in entry["machines"] if m["stages"] != ["analyse"])) or "commit not recorded"


def _source(summary: Mapping[str, Any], profiles: Sequence[str], what: str = "seeds") -> str:
    """The line each table opens with: which runs (profile), and the commit, seeds and CPU behind
    them, said once when the runs share them."""
    runs, facts = [], []
    for p in profiles:
        for src in summary["runs"][p]["_sources"]:
            e = summary["_all"][src["run"]]
            part = what if src["part"] is None else src["part"]
            seeds = e["seeds"] if part == "seeds" else (e.get(part) or {}).get("seeds") or e["seeds"]
            facts.append((_commits(e), f"seeds {_seeds(seeds)}", _cpu(e)))
            runs.append(f"`{e['run']}` (profile {p}" + (f", {PART_LABELS.get(src['part'], src['part'])}" if src["part"] else "") + ")")
    if len(set(facts)) == 1:
        tail = ", ".join(facts[0])
    else:
        tail = "; ".join(f"{r}: {', '.join(f)}" for r, f in zip(runs, facts))
    return (f"*Written by `comfort-irl docs` from `docs/results/summary.json`: run{'s' if len(runs) > 1 else ''} "
            f"{' and '.join(runs)}; {tail}.*")


def _escape(cell: str) -> str:
    """A table cell's text with its pipes escaped outside `code` spans (where Markdown keeps them)."""
    parts = str(cell).split("`")
    return "`".join(x.replace("|", "\\|") if i % 2 == 0 else x for i, x in enumerate(parts))


def _md_table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(_escape(c) for c in cells) + " |"

    return "\n".join([line(headers), "|" + "---|" * len(headers), *(line(r) for r in rows)])


def _have(summary: Mapping[str, Any], key: str) -> list[str]:
    return [p for p, e in summary["runs"].items() if e.get(key)]


def _by_profile(labels: Sequence[tuple[Any, str]], profiles: Sequence[str],
                cell: Callable[[str, Any], str]) -> list[list[str]]:
    """Rows ``[label, cell(profile, key) per profile]`` for each ``(key, label)``."""
    return [[label] + [cell(p, key) for p in profiles] for key, label in labels]


def _present(s: Mapping[str, Any], profiles: Sequence[str], trainer: str) -> list[tuple[str, str]]:
    """(reward, label) of the conditions some run of ``profiles`` has under ``trainer``: one no run
    has (the oracle, before runs made with it) gets no row of dashes."""
    return [(r, label) for r, label in REWARD_LABELS.items()
            if any(f"{r}/{trainer}" in s["runs"][p]["controls"] for p in profiles)]


def _headline(s: Mapping[str, Any], trainer: str) -> str | None:
    profiles = [p for p in _have(s, "controls") if f"learned/{trainer}" in s["runs"][p]["controls"]]
    if not profiles:
        return None
    def cell(p: str, reward: str) -> str:
        c = s["runs"][p]["controls"].get(f"{reward}/{trainer}")
        if c is None:
            return "–"
        text = f"{_count(c)}, {_g(c['max_lat_acc_g'], ci=reward == 'learned')}"
        if reward != "learned" and c.get("p_learned_better") is not None:
            text += f", p = {_p(c['p_learned_better'])}"
        return f"**{text}**" if reward == "learned" else text

    rows = _by_profile(_present(s, profiles, trainer), profiles, cell)
    head = ["reward"] + [PROFILE_LABELS.get(p, f"{p} profile") for p in profiles]
    return (_source(s, profiles) + f"\n\nComfortable policies (max |a_y| physical < threshold) of n seeds, {trainer} trainer, "
            "median max |a_y| physical (95 % interval for the learned reward), one-sided Fisher p that the learned "
            "reward is comfortable more often than the control.\n\n" + _md_table(head, rows))


def _runs(s: Mapping[str, Any], texts: Mapping[str, str]) -> str:
    """Every run of the summary and the tables (of ``texts``, the other blocks rendered) that show it."""
    rows = [[e["profile"], f"`{e['run']}`", _commits(e), _seeds(e["seeds"]), _cpu(e), e.get("created") or "–",
             ", ".join(f"`{n}`" for n, text in texts.items() if f"`{e['run']}`" in text)] for e in s["runs"].values()]
    return ("*Written by `comfort-irl docs` from `docs/results/summary.json`.*\n\n"
            + _md_table(["profile", "run", "code", "reported seeds", "CPU", "analysed", "tables"], rows))


def _timings(s: Mapping[str, Any]) -> str:
    profiles = list(s["runs"])
    stages = list(dict.fromkeys(k for p in profiles for k in s["runs"][p]["timings"]))
    rows = [[st] + [(f"{v:,.0f} s" if (v := s["runs"][p]["timings"].get(st)) is not None else "–") for p in profiles]
            for st in stages]
    rows.append(["**total**"] + [f"**{sum(v for v in s['runs'][p]['timings'].values() if v):,.0f} s**" for p in profiles])
    return _source(s, profiles) + "\n\nWall time of each stage as the manifest recorded it.\n\n" + _md_table(
        ["stage"] + [f"{p} profile" for p in profiles], rows)


def _robustness(s: Mapping[str, Any]) -> str | None:
    profiles = _have(s, "robustness")
    if not profiles:
        return None
    out = []
    for p in profiles:
        rb = s["runs"][p]["robustness"]
        cells: dict[tuple[Any, str], dict[str, Any]] = {}
        for x in rb["rows"]:
            cells.setdefault((x["bound"], x["stop"]), {})[x["reward"]] = x
        # every control the grid ran (an older grid ran one, ``control``), in the conditions' order
        have = {r for by in cells.values() for r in by}
        controls = [r for r in REWARD_LABELS if r in have and r != "learned"]
        rows = []
        for (bound, stop), by in cells.items():
            lr = by.get("learned")
            row = [f"±{bound:g}", stop, f"**{_count(lr)}**" if lr else "–", _g(lr and lr["max_lat_acc_g"])]
            for c in controls:
                kr = by.get(c)
                pv = fisher_exact_greater(lr["comfortable"], lr["n"], kr["comfortable"], kr["n"]) if lr and kr else None
                row.append("–" if not kr else f"{_count(kr)}, {_g(kr['max_lat_acc_g'], ci=False)}, p = {_p(pv)}")
            rows.append(row)
        out.append(_source(s, [p], "robustness") + "\n\nComfortable of n, median max |a_y| physical; p: one-sided "
                   "Fisher, the learned reward comfortable more often than the control.\n\n" + _md_table(
            ["bound", "stop", "learned: comfortable", "learned: max |a_y| physical"]
            + [REWARD_LABELS[c] for c in controls], rows))
    return "\n\n".join(out)


REWARD_CHECK_ROWS = (("expert, held out", "held-out expert episodes"), ("baseline, held out", "held-out baseline episodes"),
                     ("plain × learned", "the plain learned-reward policies' states"))


def _reward_check(s: Mapping[str, Any]) -> str | None:
    profiles = _have(s, "reward_check")
    if not profiles:
        return None
    def cell(p: str, key: str) -> str:
        g = s["runs"][p]["reward_check"].get(key)
        if not g:
            return "–"
        oracle = f"; the oracle's cost {_rho_cell(g['oracle_cost'])}" if g.get("oracle_cost") else ""
        return f"{_rho_cell(g['lat_acc_g'])} (proxy {_rho_cell(g['lat_acc_proxy_g'])}{oracle})"

    rows = _by_profile(REWARD_CHECK_ROWS, profiles, cell)
    return (_source(s, profiles) + "\n\nSpearman's ρ of the learned per-step cost −r(x, x′) with |a_y| physical (and with "
            "the proxy, and with the oracle control's per-step cost where the run has it) [95 % bootstrap interval].\n\n" + _md_table(["states"] + [PROFILE_LABELS.get(p, p) for p in profiles], rows))


def _transfer(s: Mapping[str, Any]) -> str | None:
    profiles = _have(s, "transfer")
    if not profiles:
        return None
    out = []
    for p in profiles:
        tr = s["runs"][p]["transfer"]
        control = tr.get("control") or "kai"
        rows = []
        for c in tr["courses"]:
            lr, kr = c["conditions"].get("learned"), c["conditions"].get(control)
            floor = f" ({c['floor_g']:.3f} g)" if c.get("floor_g") is not None else ""
            rows.append([f"`{c['track']}`{floor}", f"{_count(lr)}, {_g(lr['max_lat_acc_g'], ci=False)}" if lr else "–",
                         f"{_count(kr)}, {_g(kr['max_lat_acc_g'], ci=False)}" if kr else "–"])
        out.append(_source(s, [p], "transfer") + f"\n\n{tr.get('trainer') or 'constrained'} trainer; comfortable of n, "
                   "median max |a_y| physical.\n\n" + _md_table(["course (floor v²/R)", "learned reward", f"`{control}`"], rows))
    return "\n\n".join(out)


def _measures(s: Mapping[str, Any]) -> str | None:
    profiles = _have(s, "controls")
    if not profiles:
        return None
    def cell(p: str, reward: str) -> str:
        c = s["runs"][p]["controls"].get(f"{reward}/plain")
        return ("–" if not c or not c["iso2631_wd_rms_m_s2"] else
                f"{c['iso2631_wd_rms_m_s2']['median']:.3f} m/s² ({c['not_uncomfortable']}/{c['n']} not uncomfortable), "
                f"{c['max_lat_jerk_g_s']['median']:.2f} g/s")

    rows = _by_profile(_present(s, profiles, "plain"), profiles, cell)
    return (_source(s, profiles) + "\n\nPlain trainer, medians over the seeds: the ISO 2631-1 W_d-weighted RMS of a_y (and how "
            "many seeds fall in its \"not uncomfortable\" band), and the max lateral jerk after a 0.1 s moving average.\n\n"
            + _md_table(["reward"] + [PROFILE_LABELS.get(p, p) for p in profiles], rows))


def _cell(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, int):
        return f"{v:,}"
    return str(v)


def _paper(s: Mapping[str, Any]) -> str:
    profiles = list(s["runs"])
    quantities = list(dict.fromkeys(q["quantity"] for p in profiles for q in s["runs"][p]["paper_comparison"]))
    by = {p: {q["quantity"]: q for q in s["runs"][p]["paper_comparison"]} for p in profiles}
    rows = []
    for q in quantities:
        paper = next((by[p][q]["paper"] for p in profiles if q in by[p]), None)
        rows.append([q, _cell(paper)] + [_cell(by[p].get(q, {}).get("ours")) for p in profiles])
    return _source(s, profiles) + "\n\n" + _md_table(["quantity", "paper"] + [f"{p} profile" for p in profiles], rows)


def _peers_table(s: Mapping[str, Any]) -> str | None:
    profiles = _have(s, "peers")
    if not profiles:
        return None
    methods = list(dict.fromkeys(_peer_method(r) for p in profiles for r in s["runs"][p]["peers"]["rows"]))
    rows = []
    for m in methods:
        row = [m]
        for p in profiles:
            prs = s["runs"][p]["peers"]["rows"]
            r = next((x for x in prs if _peer_method(x) == m), None)
            learned = next((x for x in prs if x["key"].startswith("learned/")), None)
            if r is None:
                row.append("–")
                continue
            cell = f"{_count(r)}, {_g(r['max_lat_acc_g'])}"
            if "[" in r["method"]:
                cell += " " + r["method"][r["method"].index("["):]
            elif r["method"].startswith("best hand reward"):
                cell += " [" + r["method"].split("(")[1].split(")")[0] + "]"
            if learned is not None and r is not learned:
                cell += f", p = {_p(fisher_exact_greater(learned['comfortable'], learned['n'], r['comfortable'], r['n']))}"
            row.append(cell)
        rows.append(row)
    src = _source(s, profiles, "peers")
    vers = s["runs"][profiles[0]]["peers"].get("versions", {})
    note = ", ".join(f"{k} {v}" for k, v in vers.items() if k != "torch")
    return (src + f"\n\nComfortable of n seeds (finished, where not all), median max |a_y| physical (95 % interval), one-sided Fisher p "
            f"that the learned reward is comfortable more often ({note}).\n\n"
            + _md_table(["method"] + [PROFILE_LABELS.get(p, p) for p in profiles], rows))


def _peer_method(r: Mapping[str, Any]) -> str:
    m = r["method"]
    if m.startswith("best hand reward"):
        return "best hand reward + DDPG"
    return m.split(" [")[0]


def _torcs_table(s: Mapping[str, Any]) -> str | None:
    profiles = [p for p in _have(s, "torcs") if s["runs"][p]["torcs"].get("drive")]
    shaped = [p for p in _have(s, "torcs") if s["runs"][p]["torcs"].get("shaped")]
    if not profiles and not shaped:
        return None
    out = []
    if shaped:
        rows = []
        for p in shaped:
            sh = s["runs"][p]["torcs"]["shaped"]
            x = sh["summary"]
            rows.append([PROFILE_LABELS.get(p, p), f"`{sh.get('trainer')}`", f"{x['reported']['comfortable']}/{x['n']}",
                         f"{x['builtin']['comfortable']}/{x['n']} ({x['builtin']['finished']} finished)",
                         f"{x['torcs']['comfortable']}/{x['n']} ({x['torcs']['finished']} finished)",
                         _gv(x["builtin"].get("median_max_lat_acc_g")), _gv(x["torcs"].get("median_max_lat_acc_g")),
                         str(x["verdicts_differ"]),
                         "–" if x.get("median_rms_lateral_diff_m") is None else f"{x['median_rms_lateral_diff_m']:.2f} m"])
        out.append(_source(s, shaped) + "\n\nThe shaped stage's reported policies (the learned reward), each driven as the "
                   "stage judged it (no noise, its training seed) in both simulators and judged by the run's comfort test: "
                   "comfortable of n as the stage reported it, driven again built-in, and in TORCS 1.3.7.\n\n"
                   + _md_table(["profile", "trainer", "reported", "built-in, driven again", "TORCS 1.3.7",
                                "median max |a_y|, built-in", "median max |a_y|, TORCS", "verdicts that differ",
                                "lateral position RMS difference"], rows))
    for p in profiles:
        d = s["runs"][p]["torcs"]["drive"]
        rows = []
        for cls, x in d["summary"].items():
            w = (d.get("noise") or {}).get(cls)
            label = f"{cls} noise" + (f" ±{w:g}" if w is not None else "")
            rows.append([label, f"{x['finished']['builtin']}/{x['n']}", f"{x['finished']['torcs']}/{x['n']}",
                         _gv(x["median_max_abs_ay_physical_g"].get("builtin")), _gv(x["median_max_abs_ay_physical_g"].get("torcs")),
                         "–" if x.get("median_rms_lateral_diff_m") is None else f"{x['median_rms_lateral_diff_m']:.2f} m"])
        out.append(_source(s, [p]) + f"\n\nThe run's first {d.get('experts')} experts, each driven with the expert and the "
                   "baseline steering noise, the same noise seed in both simulators: finished the course, median max |a_y| "
                   "physical after the first second, and the median RMS difference of the lateral position.\n\n"
                   + _md_table(["noise", "finished, built-in", "finished, TORCS 1.3.7", "max |a_y|, built-in",
                                "max |a_y|, TORCS", "lateral position RMS difference"], rows))
    return "\n\n".join(out)


def _gv(v: float | None) -> str:
    return "–" if v is None else f"{v:.3f} g"


def _best_control(controls: Mapping[str, Any], trainer: str) -> tuple[str, Mapping[str, Any]] | None:
    """The control with the most comfortable policies under ``trainer`` (ties: fewer g); for the
    README's one line on the controls. It selects what a table shows, never what is trained."""
    # the oracle reads what no policy sees: an upper bound, not a control the learned reward competes with
    cands = [(k.split("/")[0], c) for k, c in controls.items() if k.endswith(f"/{trainer}")
             and k.split("/")[0] not in ("learned", "oracle")]
    if not cands:
        return None
    return max(cands, key=lambda kc: (kc[1]["comfortable"], -(kc[1]["max_lat_acc_g"] or {"median": 9})["median"]))


def _readme(s: Mapping[str, Any]) -> str:
    profiles = list(s["runs"])
    head = ["", "the paper"] + [PROFILE_LABELS.get(p, p) for p in profiles]
    rows = []
    for trainer, label in (("discriminating", "the discriminating DDPG (plain, pink noise)"),
                           ("plain", "the paper's plain DDPG"), ("constrained", "the constrained DDPG")):
        if not any(f"learned/{trainer}" in (s["runs"][p].get("controls") or {}) for p in profiles):
            continue
        learned, best, bounds = [], [], []
        for p in profiles:
            cs = s["runs"][p].get("controls") or {}
            c = cs.get(f"learned/{trainer}")
            learned.append("–" if c is None else f"**{_count(c)}**, {_g(c['max_lat_acc_g'], ci=False)}")
            b = _best_control(cs, trainer) if c is not None else None
            best.append("–" if b is None else f"`{b[0]}` {_count(b[1])}, p = {_p(b[1].get('p_learned_better'))}")
            have = [(r, cs[f"{r}/{trainer}"]) for r in ("oracle", "survival", "permuted") if f"{r}/{trainer}" in cs]
            bounds.append(" · ".join(f"{r} {_count(x)}" for r, x in have) if have else "–")
        rows.append([f"learned reward, {label}: comfortable of n seeds, median max |a_y|", "1 of 1" if trainer == "plain" else "–", *learned])
        rows.append(["best control under the same trainer (p: learned better)", "–", *best])
        if any(b != "–" for b in bounds):
            rows.append(["bounds under the same trainer: the oracle (reads a_y: upper), survival and permuted (lower)", "–", *bounds])
    grid = []
    for p in profiles:
        rb = s["runs"][p].get("robustness")
        cells = [x for x in (rb or {}).get("rows", []) if x["reward"] == "learned"]
        grid.append("–" if not cells else " · ".join(f"±{x['bound']:g} {x['stop']} {_count(x)}" for x in cells))
    if any(g != "–" for g in grid):
        rows.append(["learned reward on the 2 × 2 grid (actor bound × stop), comfortable of n", "–", *grid])
    proxy = []
    for p in profiles:
        c = (s["runs"][p].get("controls") or {}).get("learned/plain")
        proxy.append("–" if not c else f"{c['max_lat_acc_proxy_g']['median']:.3f} g")
    rows.append(["learned reward, plain DDPG: median max |a_y| proxy (the paper's measure)", "0.01 g", *proxy])
    torcs = []
    for p in profiles:
        d = (s["runs"][p].get("torcs") or {}).get("drive")
        x = d and d["summary"].get("expert")
        torcs.append("–" if not x else f"{x['finished']['torcs']}/{x['n']} in TORCS ({x['finished']['builtin']}/{x['n']} built-in)")
    if any(t != "–" for t in torcs):
        rows.append(["the run's experts driven in TORCS 1.3.7: finished the course", "–", *torcs])
    judged = []
    for p in profiles:
        x = ((s["runs"][p].get("torcs") or {}).get("shaped") or {}).get("summary")
        judged.append("–" if not x else f"{x['torcs']['comfortable']}/{x['n']} in TORCS ({x['builtin']['comfortable']}/{x['n']} built-in)")
    if any(j != "–" for j in judged):
        rows.append(["the learned reward's shaped policies re-judged in TORCS 1.3.7: comfortable", "–", *judged])
    return _source(s, profiles) + "\n\n" + _md_table(head, rows)


def _verdict(s: Mapping[str, Any]) -> str | None:
    profiles = _have(s, "verdict")
    if not profiles:
        return None
    lines = [f"- {PROFILE_LABELS.get(p, p)}, {v}" for p in profiles for v in s["runs"][p]["verdict"]]
    return _source(s, profiles) + "\n\n" + "\n".join(lines)


BLOCKS: dict[str, Callable[[Mapping[str, Any]], str | None]] = {
    "readme-results": _readme, "runs": lambda s: "",  # runs: written last, from the other tables (render_blocks)
    "timings": _timings, "headline": lambda s: _headline(s, "plain"),
    "discriminating": lambda s: _headline(s, "discriminating"),
    "constrained": lambda s: _headline(s, "constrained"), "robustness": _robustness, "reward-check": _reward_check,
    "verdict": _verdict, "transfer": _transfer, "measures": _measures, "paper": _paper, "peers": _peers_table, "torcs": _torcs_table,
}


def render_blocks(summary: Mapping[str, Any]) -> dict[str, str]:
    """Every block's Markdown from the summary (a block the runs give nothing for says so)."""
    if summary.get("schema") != SCHEMA or not summary.get("runs"):
        raise DocsError(f"summary: schema {summary.get('schema')!r} with runs expected ({SCHEMA!r})")
    out = {name: fn(_view(summary, name)) or "*No run in `docs/results/summary.json` has this part yet.*"
           for name, fn in BLOCKS.items()}
    out["runs"] = _runs(summary, {k: v for k, v in out.items() if k != "runs"})
    return out


# ---------------------------------------------------------------------------------------------
# the pages


def _blocks_in(text: str, path: str | Path) -> list[re.Match[str]]:
    found = list(MARKER.finditer(text))
    opened = re.findall(r"^<!-- generated: ([\w-]+) -->", text, flags=re.M)
    for m in found:
        if m.group(1) != m.group(3):
            raise DocsError(f"{path}: block {m.group(1)!r} is closed by 'end generated: {m.group(3)}'")
    if len(opened) != len(found):
        raise DocsError(f"{path}: {len(opened)} '<!-- generated: NAME -->' markers but {len(found)} closed by "
                        "'<!-- end generated: NAME -->'")
    for m in found:
        if m.group(1) not in BLOCKS and m.group(1) not in PERF_BLOCKS:
            raise DocsError(f"{path}: unknown block {m.group(1)!r} (expected one of {', '.join([*BLOCKS, *PERF_BLOCKS])})")
    return found


def apply_blocks(text: str, blocks: Mapping[str, str], path: str | Path) -> str:
    """``text`` with every generated block's content replaced by ``blocks[name]``."""
    _blocks_in(text, path)
    return MARKER.sub(lambda m: f"<!-- generated: {m.group(1)} -->\n{blocks[m.group(1)].rstrip()}\n"
                                f"<!-- end generated: {m.group(1)} -->", text)


def check_blocks(text: str, blocks: Mapping[str, str], path: str | Path) -> list[str]:
    """One line per block of ``text`` that differs from the summary's, naming the first line that
    differs; empty when the page agrees."""
    problems = []
    for m in _blocks_in(text, path):
        want, have = blocks[m.group(1)].rstrip().splitlines(), m.group(2).rstrip().splitlines()
        if want != have:
            i = next((k for k, (a, b) in enumerate(zip(want, have)) if a != b), min(len(want), len(have)))
            line = text[: m.start(2)].count("\n") + 1 + i
            problems.append(f"{path}:{line}: block {m.group(1)!r} differs from docs/results/summary.json: "
                            f"{(have[i] if i < len(have) else '(missing)')!r} where {(want[i] if i < len(want) else '(nothing)')!r} "
                            "was expected (run `comfort-irl docs` to rewrite it)")
    return problems


# numbers only a run gives: counts of seeds, a_y to the thousandth, p values, correlations
STRAY = re.compile(r"\b\d{1,2} ?(?:/|of) ?(?:5|8|9|10)\b(?! ?[kK×x])|\b\d\.\d{3} ?g\b|\bp [=<] ?\d|ρ [=≈] ?[−+-]?\d")


def stray_numbers(text: str, path: str | Path) -> list[str]:
    """Lines outside the generated blocks and code that carry a run's number written by hand."""
    masked = MARKER.sub(lambda m: "\n" * m.group(0).count("\n"), text)
    masked = re.sub(r"```.*?```", lambda m: "\n" * m.group(0).count("\n"), masked, flags=re.S)
    out = []
    for i, line in enumerate(masked.splitlines(), 1):
        if line.startswith("    ") or not line.strip():
            continue
        hit = STRAY.search(line)
        if hit:
            out.append(f"{path}:{i}: {hit.group(0)!r} is a run's number outside a generated block: "
                       "put it in a table `comfort-irl docs` writes, or say it without the number")
    return out


def load_summary(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise ArtifactError(f"{path}: no summary (write it with `comfort-irl docs --run RUN`)")
    s = read_json(path)
    if s.get("schema") != SCHEMA:
        raise DocsError(f"{path}: schema {s.get('schema')!r}, expected {SCHEMA!r}")
    return s
