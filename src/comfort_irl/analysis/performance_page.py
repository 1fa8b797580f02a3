"""The tables of ``docs/performance.md``, written from ``docs/results/performance.json`` (the
summary ``benchmarks/performance.py --write`` stores; ``comfort-irl docs`` writes and checks them
like the results tables)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Mapping

from ..io import ArtifactError, read_json

__all__ = ["PERF_SCHEMA", "PERF_BLOCKS", "load_performance", "render_performance"]

PERF_SCHEMA = "comfort-irl/performance/1"
SIZES = ("1", "64", "1024", "4096")


def load_performance(path: Path) -> dict[str, Any] | None:
    """The committed performance summary, or None where none is committed yet."""
    if not path.exists():
        return None
    s = read_json(path)
    if s.get("schema") != PERF_SCHEMA:
        raise ArtifactError(f"{path}: schema {s.get('schema')!r}, expected {PERF_SCHEMA!r}")
    for key in ("commit", "cpu", "kernels", "ratios", "guard"):
        if key not in s:
            raise ArtifactError(f"{path}: field {key!r} missing (rewrite it with benchmarks/performance.py --write)")
    return s


def _table(headers, rows) -> str:
    return "\n".join(["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers),
                      *("| " + " | ".join(str(c) for c in r) + " |" for r in rows)])


def _n(x: float | None) -> str:
    return "–" if x is None else f"{x:,.0f}"


def _source(s: Mapping[str, Any]) -> str:
    return (f"*Written by `comfort-irl docs` from `docs/results/performance.json`: `benchmarks/performance.py` at commit "
            f"{s['commit']}, {s['date']}, {s['cpu']}, {s['cpu_count']} cores, load average {s['load_average_1min_start']:.1f} "
            f"at the start; medians of {s['kernels']['rounds']} alternations of the two modes.*")


def _simulator(s: Mapping[str, Any]) -> str:
    k = s["kernels"]["by_mode"]
    nat, por = k["native"], k["portable"]
    rows = [["single Gymnasium env (`gymnasium.make`)", _n(nat["single_env"]), _n(por["single_env"]),
             f"{por['single_env'] / nat['single_env']:.2f}"]]
    for n in SIZES:
        a, b = nat["vector_env"][n], por["vector_env"][n]
        rows.append([f"vector env, N = {n}", _n(a), _n(b), f"{b / a:.2f}"])
    t = s.get("torcs") or {}
    if "control_steps_per_s" in t:
        sps = t["control_steps_per_s"]
        rows.append(["TORCS 1.3.7, one car (SCR client, our robot)", "–", _n(sps["torcs_env"]["median"]),
                     "–"])
        rows.append(["built-in single env in the same TORCS benchmark", "–", _n(sps["builtin_env"]["median"]), "–"])
        rows.append(["built-in vector env at N = 4096 ÷ TORCS, car-steps/s", "–", f"{por['vector_env']['4096'] / sps['torcs_env']['median']:,.0f}×", "–"])
    else:
        rows.append(["TORCS 1.3.7", "–", f"not measured: {t.get('not_measured', 'no record')}", "–"])
    threads = f"Numba {por['numba_cpu']} in portable mode, the host's CPU in native; {por['numba_threads']} threads"
    return (_source(s) + f" Car-steps per second of wall time (one 20 ms control step of one car); {threads}.\n\n"
            + _table(["what", "native", "portable (the default)", "portable ÷ native"], rows))


def _ddpg(s: Mapping[str, Any]) -> str:
    d = s.get("ddpg_vs_sb3") or {}
    if "not_measured" in d or "throughput_1_update_per_env_step" not in d:
        return f"*DDPG against Stable-Baselines3: not measured ({d.get('not_measured', 'no record')}).*"
    tp = d["throughput_1_update_per_env_step"]
    r = d["ratio_env_steps_per_s_same_updates_per_env_step"]
    rows = [["ours, one update per env step, 64×64", _n(tp["ours_env_steps_per_s_median"]), "1.00"],
            ["SB3 DDPG, the same networks, batch and ratio", _n(tp["sb3_same_net_env_steps_per_s_median"]),
             f"{1 / r['vs_sb3_tuned_same_net_median_of_rounds']:.2f}"],
            ["SB3 DDPG, its default [400, 300] networks", _n(d["sb3_throughput_default"]["env_steps_per_s"]),
             f"{1 / r['vs_sb3_default_net']:.2f}"],
            *([["SB3 TD3, its defaults", _n(d["sb3_td3_throughput_default"]["env_steps_per_s"]),
                f"{d['sb3_td3_throughput_default']['env_steps_per_s'] / tp['ours_env_steps_per_s_median']:.2f}"]]
              if "sb3_td3_throughput_default" in d else []),
            ["ours at our own ratio (an update per vector step of 4 envs)", _n(d["ours_throughput_default"]["env_steps_per_s"]),
             "–"]]
    text = _table(["trainer (quick profile's expert env)", "env steps/s", "÷ ours"], rows)
    ups = d.get("updates_per_s_by_torch_threads") or {}
    if ups:
        text += "\n\n" + _table(["our update, torch threads", "updates/s"], [[t, _n(v)] for t, v in ups.items()])
    first = d.get("ours_first_pass")
    if first:
        sb3 = d["sb3_first_pass"]
        bound = "≥ " if sb3["is_lower_bound"] else ""
        text += "\n\n" + _table(["time to a first comfortable expert", "median wall s", "passed"], [
            ["ours (quick profile's expert search, one attempt)", f"{first['median_first_pass_wall_s']:.0f}" if first["median_first_pass_wall_s"] else "–",
             f"{first['passed']} of {first['of']}"],
            ["SB3 DDPG with settings like ours (capped)", f"{bound}{sb3['median_first_pass_wall_s_or_cap']:.0f}",
             f"{sb3['passed']} of {sb3['of']}"],
            *[[f"SB3 TD3 with its defaults (capped at {t['cap_s']:.0f} s)",
               f"{'≥ ' if t['is_lower_bound'] else ''}{t['median_first_pass_wall_s_or_cap']:.0f}", f"{t['passed']} of {t['of']}"]
              for t in [d.get("sb3_td3_first_pass")] if t]])
    return text


def _limits(s: Mapping[str, Any]) -> str:
    por = s["kernels"]["by_mode"]["portable"]
    mm, ref = por["matmul"], por["reference"]
    rows = [[f"float32 matmul, one core (NumPy's BLAS; sizes {', '.join(mm['gflops_by_size'])} and 256×64·64×64)",
             f"{mm['peak_gflops']:.1f} GFLOP/s (measured peak)", "1.00"]]
    for prof, u in por["ddpg_update"].items():
        rows.append([f"DDPG update, {prof} profile ({u['trainer']}, {u['obs_dim']} inputs, {'×'.join(map(str, u['hidden']))}, "
                     f"batch {u['batch']}): {u['flops_per_update'] / 1e6:.1f} MFLOP, {_n(u['updates_per_s'])} updates/s",
                     f"{u['gflops']:.1f} GFLOP/s", f"{u['gflops'] / mm['peak_gflops']:.2f}"])
    rows.append(["reference kernel (Horner steps over 1024 float64, the simulator's flags)", f"{ref['gflops']:.1f} GFLOP/s", "–"])
    ns = 1e9 / por["vector_env"]["4096"]
    rows.append([f"simulator, N = 4096: {ns:.0f} ns per car-step = "
                 f"{ref['element_steps_per_s'] / por['vector_env']['4096']:,.0f} reference element-steps", "–", "–"])
    w = s.get("sim_work")
    if w:
        rows.append([f"simulator physics, N = 4096, one thread (commit {w['commit']}): {w['physics_substep_ops_vector_body']} "
                     f"FP operations per car and substep (the vectorised loop, {w['vector_lanes']} lanes), "
                     f"{w['physics_flop_per_car_step']:,} per car-step; {_n(w['physics_car_steps_per_s_4096'])} car-steps/s",
                     f"{w['physics_gflops']:.1f} GFLOP/s",
                     f"– ({w['physics_gflops'] / w['reference_gflops']:.2f} of the reference kernel's "
                     f"{w['reference_gflops']:.1f} GFLOP/s in the same process)"])
    return _table(["part (portable mode)", "achieved", "share of the matmul peak"], rows)


def _stages(s: Mapping[str, Any]) -> str:
    st = s.get("stages") or {}
    if not st:
        return "*No stage times recorded.*"
    names = list(dict.fromkeys(k for v in st.values() for k in v["stages_s"]))
    rows = [[n, *(f"{v['stages_s'][n]:,.0f}" if n in v["stages_s"] else "run apart" for v in st.values())] for n in names]
    rows.append(["total", *(f"{v['total_s']:,.0f}" for v in st.values())])
    heads = ["stage [s]", *(f"{p} (`{v['run']}`, commit {v['commit']}, {v['mode']})" for p, v in st.items())]
    return _table(heads, rows)


def _memory(s: Mapping[str, Any]) -> str:
    rows = [[f"kernels ({m} mode: simulator up to N = 4096, matmul, DDPG update)", f"{v:,.0f}"]
            for m, v in s["kernels"]["peak_rss_mib"].items()]
    for key, label in (("ddpg_vs_sb3", "DDPG against SB3"), ("torcs", "TORCS benchmark (client side)")):
        v = (s.get(key) or {}).get("peak_rss_mib")
        if v:
            rows.append([label, f"{v:,.0f}"])
    return _table(["process", "peak resident memory [MiB]"], rows)


def _guard(s: Mapping[str, Any]) -> str:
    """Per Numba code path the guard compares with: each ratio's median over the paired rounds,
    their range, and the floor under which the guard fails."""
    targets = list(s["guard"])
    headers = ["ratio (paired blocks)"]
    for tg in targets:
        headers += [f"{tg}: committed (range over {s['guard'][tg]['rounds']} rounds)", f"{tg}: fails below"]
    rows = []
    for k in s["ratios"]:
        row = [f"`{k}`"]
        for tg in targets:
            g = s["guard"][tg]
            lo, hi = g["spread"][k]
            row += [f"{g['ratios'][k]:.3g} ({lo:.3g}–{hi:.3g})", f"{0.8 * g['ratios'][k]:.3g}"]
        rows.append(row)
    return _table(headers, rows)


PERF_BLOCKS: dict[str, Callable[[Mapping[str, Any]], str]] = {
    "performance-simulator": _simulator, "performance-ddpg": _ddpg, "performance-limits": _limits,
    "performance-stages": _stages, "performance-memory": _memory, "performance-guard": _guard,
}


def render_performance(summary: Mapping[str, Any] | None) -> dict[str, str]:
    """Every performance block's Markdown (a placeholder where no summary is committed)."""
    if summary is None:
        return {k: "*No `docs/results/performance.json` yet: run `make performance`.*" for k in PERF_BLOCKS}
    return {k: fn(summary) for k, fn in PERF_BLOCKS.items()}
