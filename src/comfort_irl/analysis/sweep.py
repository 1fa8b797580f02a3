"""A sweep's figures and report rows, from its summary (``experiments.sweep``'s ``RUN/sweep/summary.json``).

One figure per swept axis: the axis's values along x, one line per combination of the other
axes' values, three panels — Table III's accuracy and recall (F(s) > 0, training data), the
shaped policies' median max |a_y| with its 95 % interval (comfortable count beside each point)
and the learned reward's controls margin (the first control's median max |a_y| minus the
learned reward's, with its interval; above 0: the learned reward is better).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from ..rollout.figures import pyplot, save_figure

__all__ = ["plot_sweep_axes", "sweep_rows", "axis_figure_name"]


def axis_figure_name(axis: str) -> str:
    return "fig_" + axis.replace(".", "_") + ".png"


def _label(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _series(points: list[Mapping[str, Any]], axis: str, axes: list[str]) -> dict[str, list[Mapping[str, Any]]]:
    """{label of the other axes' values: the points along ``axis`` in the grid's order}."""
    others = [a for a in axes if a != axis]
    out: dict[str, list[Mapping[str, Any]]] = {}
    for p in points:
        label = ", ".join(f"{a.split('.')[-1]}={_label(p['values'][a])}" for a in others) or "all"
        out.setdefault(label, []).append(p)
    return out


def plot_sweep_axes(summary: Mapping[str, Any], out_dir: str | Path) -> dict[str, Path]:
    """Write ``out_dir/fig_AXIS.png`` for every swept axis; returns {axis: path}."""
    plt = pyplot()
    grid = summary["grid"]
    axes = list(grid["axes"])
    points = summary["points"]
    threshold = summary.get("comfort_threshold_g")
    out: dict[str, Path] = {}
    for axis in axes:
        values = grid["axes"][axis]
        xs = {repr(v): i for i, v in enumerate(values)}
        fig, (a1, a2, a3) = plt.subplots(1, 3, figsize=(14, 4.2))
        for n, (label, pts) in enumerate(_series(points, axis, axes).items()):
            x = [xs[repr(p["values"][axis])] + 0.06 * (n - 0.5) for p in pts]
            color = f"C{n % 10}"
            tr = [p["table_iii"].get("train", {}) for p in pts]
            a1.plot(x, [100 * (t.get("accuracy") or float("nan")) for t in tr], "-o", color=color, label=f"{label}: accuracy")
            a1.plot(x, [100 * (t.get("recall") or float("nan")) for t in tr], "--s", color=color, label=f"{label}: recall")
            med = [p["shaped"]["max_lat_acc_g"] for p in pts]
            a2.errorbar(x, [m["median"] for m in med], yerr=[[m["median"] - m["ci95"][0] for m in med],
                                                              [m["ci95"][1] - m["median"] for m in med]],
                        fmt="-o", color=color, capsize=3, label=label)
            for xi, p, m in zip(x, pts, med):
                a2.annotate(f"{round(p['shaped']['comfort_rate'] * p['shaped']['n'])}/{p['shaped']['n']}", (xi, m["median"]),
                            textcoords="offset points", xytext=(4, 4), fontsize=7, color=color)
            margin = [(p["controls_margin"] or [None])[0] for p in pts]
            diffs = [m and m.get("max_lat_acc_g_control_minus_learned") for m in margin]
            if any(d for d in diffs):
                ok = [(xi, d) for xi, d in zip(x, diffs) if d]
                a3.errorbar([xi for xi, _ in ok], [d["diff"] for _, d in ok],
                            yerr=[[d["diff"] - d["ci95"][0] for _, d in ok], [d["ci95"][1] - d["diff"] for _, d in ok]],
                            fmt="-o", color=color, capsize=3, label=label)
        ctrl = next(((p["controls_margin"] or [None])[0] for p in points if p["controls_margin"]), None)
        for ax in (a1, a2, a3):
            ax.set_xticks(range(len(values)), [_label(v) for v in values])
            ax.set_xlabel(axis)
            ax.grid(alpha=0.3)
        a1.set_ylabel("Table III index [%] (F(s) > 0, training data)")
        a1.legend(fontsize=6)
        a2.set_ylabel("shaped policies: median max |a_y| physical [g]")
        if threshold:
            a2.axhline(threshold, color="k", lw=0.8, ls=":")
        a2.legend(fontsize=6)
        a3.axhline(0.0, color="k", lw=0.8)
        a3.set_ylabel("controls margin: Δ median max |a_y| [g]" if ctrl else "no controls run")
        if ctrl:
            a3.set_title(f"{ctrl['reward']} ({ctrl['trainer']} trainer) against the learned reward", fontsize=9)
            a3.legend(fontsize=6)
        fig.suptitle(f"sweep {grid['name']}: {axis}")
        fig.tight_layout()
        out[axis] = save_figure(fig, Path(out_dir) / axis_figure_name(axis))
    return out


def sweep_rows(sweep: Mapping[str, Any]) -> tuple[list[str], list[list[Any]]]:
    """The report's table of a sweep: one row per point."""
    axes = list(sweep["grid"]["axes"])
    head = [a.split(".")[-1] for a in axes] + ["accuracy", "recall", "precision", "shaped comfortable",
                                                "shaped median max |a_y| [g] (95 % CI)", "controls margin"]
    rows = []
    for p in sweep["points"]:
        t = p["table_iii"].get("train", {})
        sh = p["shaped"]
        m = sh["max_lat_acc_g"]
        margins = []
        for c in p["controls_margin"]:
            d = c.get("max_lat_acc_g_control_minus_learned")
            margins.append(f"{c['reward']}/{c['trainer']}: {c['comfortable_learned']} vs {c['comfortable_control']} comfortable"
                           + (f", Δ {d['diff']:+.3f} g ({d['ci95'][0]:+.3f}…{d['ci95'][1]:+.3f})" if d else ""))
        rows.append([_label(p["values"][a]) for a in axes]
                    + [_pct(t.get("accuracy")), _pct(t.get("recall")), _pct(t.get("precision")),
                       f"{round(sh['comfort_rate'] * sh['n'])}/{sh['n']}",
                       f"{m['median']:.3f} ({m['ci95'][0]:.3f}–{m['ci95'][1]:.3f})", "; ".join(margins) or "–"])
    return head, rows


def _pct(v: Any) -> str:
    return "–" if v is None else f"{100 * v:.2f} %"
