"""How the report's blocks are formatted and rendered: cells (numbers, shares, intervals, the
comfort measures), and the one list of blocks written out as Markdown and as self-contained HTML,
so the two never disagree."""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Any, Mapping, Sequence

__all__ = ["Block", "MEASURE_LABELS", "MEASURES_NOTE", "render_md", "render_html"]

Block = tuple  # ("h1"|"h2"|"p", text) | ("table", headers, rows) | ("img", path, caption)


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> Block:
    return ("table", list(headers), [[_fmt(c) for c in r] for r in rows])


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


def _ci(s: Mapping[str, Any] | None, digits: int = 3) -> str:
    if not s:
        return "–"
    return f"{s['median']:.{digits}f} ({s['ci95'][0]:.{digits}f}–{s['ci95'][1]:.{digits}f})"


def _diff(d: Mapping[str, Any] | None, digits: int = 3) -> str:
    if not d:
        return "–"
    return f"{d['diff']:+.{digits}f} ({d['ci95'][0]:+.{digits}f} to {d['ci95'][1]:+.{digits}f})"


def render_md(blocks: Sequence[Block]) -> str:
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


def render_html(blocks: Sequence[Block], run_dir: Path) -> str:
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
                # a class of its own, so a check of the page (benchmarks/report_in_browser.py) finds it
                parts.append(f"<p class='figure-missing'><i>figure missing: {html.escape(blk[1])}</i></p>")
    parts.append("</body></html>")
    return "\n".join(parts)
