"""The docs' numbers from runs (``analysis.docs_summary``): a hand-made run's results.json gives
the counts, medians and Fisher p it holds; the blocks round-trip through a page; a changed number
inside a block, a hand-written run number outside one, and broken markers are each reported with
the file and line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from comfort_irl.analysis.docs_summary import (DocsError, apply_blocks, check_blocks, merge_summary, render_blocks,
                                               stray_numbers, summarise_run)
from comfort_irl.analysis.stats import fisher_exact_greater


def _seeds(comfortable: int, finished: int, n: int = 10, g: float = 0.2) -> list[dict]:
    return [{"seed": 100 + i, "success": i < finished, "comfortable": i < comfortable, "max_lat_acc_g": g,
             "measures": {"iso2631_band": "not uncomfortable" if i < comfortable else "fairly uncomfortable"}}
            for i in range(n)]


def _summary(median: float) -> dict:
    return {"median": median, "ci95": [median - 0.01, median + 0.01], "n": 10}


def _condition(reward: str, comfortable: int, finished: int, g: float, p: float | None) -> dict:
    return {"trainer": "plain", "reward": reward, "n": 10, "seeds": _seeds(comfortable, finished, g=g),
            "summary": {"max_lat_acc_g": _summary(g), "max_lat_acc_proxy_g": _summary(g / 2),
                        "measures": {"iso2631_wd_rms_m_s2": _summary(0.1), "max_lat_jerk_g_s": _summary(2.0)}},
            **({"comfort_p_learned_better": p} if p is not None else {})}


@pytest.fixture()
def run(tmp_path: Path) -> Path:
    r = tmp_path / "runs" / "tiny"
    r.mkdir(parents=True)
    p_kai = fisher_exact_greater(9, 10, 2, 10)
    results = {
        "schema_version": 1, "profile": "paper", "created": "2026-12-23T00:00:00+00:00", "config_hash": "abc",
        "course": {"track": "zcourse", "length_m": 600.0, "centripetal_floor_g": 0.1, "comfort_threshold_g": 0.3},
        "machines": [{"cpu_model": "Test CPU (family 1)", "mode": "portable", "portable": True, "versions": {},
                      "code": {"version": "0.1.0", "commit": "0123456789abcdef", "dirty": False},
                      "stages": ["train-experts", "analyse"]}],
        "timings": {"train-experts": 10.0, "controls": 90.4},
        "shaped": {"seeds": _seeds(9, 10), "summary": {"max_lat_acc_g": _summary(0.2), "max_lat_acc_proxy_g": _summary(0.1)}},
        "controls": {"conditions": [_condition("learned", 9, 10, 0.2, None), _condition("kai", 2, 7, 0.45, p_kai)],
                     "verdict": ["**plain trainer**: ..."]},
        "paper_comparison": [{"quantity": "accepted expert models K", "paper": 10, "ours": 10, "note": ""}],
    }
    (r / "results.json").write_text(json.dumps(results))
    return r


def test_a_run_gives_its_counts_medians_p_and_provenance(run: Path):
    e = summarise_run(run, name="runs/tiny")
    assert e["seeds"] == list(range(100, 110)) and e["run"] == "runs/tiny"
    learned = e["controls"]["learned/plain"]
    assert (learned["n"], learned["comfortable"], learned["finished"]) == (10, 9, 10)
    kai = e["controls"]["kai/plain"]
    assert (kai["comfortable"], kai["finished"], kai["not_uncomfortable"]) == (2, 7, 2)
    assert kai["p_learned_better"] == pytest.approx(fisher_exact_greater(9, 10, 2, 10))
    assert e["machines"][0]["code"] == "commit 0123456"
    blocks = render_blocks(merge_summary(None, [e]))
    head = blocks["headline"]
    assert "`runs/tiny` (profile paper); commit 0123456, seeds 100–109, Test CPU (family 1), portable numerics" in head
    assert "| **learned (LogReg-IRL, eq. 24)** | **9/10, 0.200 g (0.190–0.210)** |" in head
    assert f"| `kai` | 2/10 (7 finished), 0.450 g, p = {fisher_exact_greater(9, 10, 2, 10):.2g} |" in head
    assert "| **total** | **100 s** |" in blocks["timings"]
    assert blocks["torcs"].startswith("*No run")  # no torcs/compare.json in the run


def test_the_shaped_policies_rejudged_in_torcs_reach_the_torcs_table_and_readme(run: Path):
    def side(comfortable: int, finished: int, g: float) -> dict:
        return {"finished": finished, "comfortable": comfortable, "median_max_lat_acc_g": g}

    (run / "torcs").mkdir()
    summary = {"n": 10, "reported": side(4, 10, 0.34), "builtin": side(4, 10, 0.34), "torcs": side(5, 9, 0.33),
               "verdicts_differ": 1, "median_rms_lateral_diff_m": 0.051}
    (run / "torcs" / "compare.json").write_text(json.dumps({"drive": None, "torcs_run": None,
                                                            "shaped": {"trainer": "discriminating", "summary": summary}}))
    blocks = render_blocks(merge_summary(None, [summarise_run(run, name="runs/tiny")]))
    assert ("| paper profile (one frame, white ±0.2 baselines) | `discriminating` | 4/10 | 4/10 (10 finished) | "
            "5/10 (9 finished) | 0.340 g | 0.330 g | 1 | 0.05 m |") in blocks["torcs"]
    assert "| the learned reward's shaped policies re-judged in TORCS 1.3.7: comfortable | – | 5/10 in TORCS (4/10 built-in) |" \
        in blocks["readme-results"]


def test_a_missing_part_names_the_file_and_field(tmp_path: Path, run: Path):
    with pytest.raises(DocsError, match=r"empty/results.json: no results.json"):
        summarise_run(tmp_path / "empty")
    data = json.loads((run / "results.json").read_text())
    del data["machines"]
    (run / "results.json").write_text(json.dumps(data))
    with pytest.raises(DocsError, match=r"tiny/results.json: field 'machines' is missing"):
        summarise_run(run)


PAGE = """# Page

Some prose: the learned reward is behind at first.

<!-- generated: headline -->
stale
<!-- end generated: headline -->

    comfort-irl reproduce --profile paper --out runs/paper   # 4/10 in a code line is a command, not a claim
"""


def test_blocks_round_trip_and_a_planted_mismatch_is_found(run: Path):
    blocks = render_blocks(merge_summary(None, [summarise_run(run, name="runs/tiny")]))
    assert check_blocks(PAGE, blocks, "P.md")[0].startswith("P.md:6: block 'headline' differs")
    page = apply_blocks(PAGE, blocks, "P.md")
    assert check_blocks(page, blocks, "P.md") == [] and apply_blocks(page, blocks, "P.md") == page
    assert stray_numbers(page, "P.md") == []
    planted = page.replace("**9/10, 0.200 g", "**8/10, 0.200 g")
    (problem,) = check_blocks(planted, blocks, "P.md")
    line = planted.splitlines().index(next(x for x in planted.splitlines() if "**8/10" in x)) + 1
    assert problem.startswith(f"P.md:{line}: block 'headline' differs") and "8/10" in problem and "9/10" in problem


def test_a_run_number_written_by_hand_outside_a_block_is_found():
    text = "ok line\nThe learned reward gave 10/10, p = 0.002.\n```\n7/10 in code\n```\nρ = +0.13 here\n0.219 g too\n"
    found = stray_numbers(text, "R.md")
    assert [f.split(":")[1] for f in found] == ["2", "6", "7"]
    assert stray_numbers("the 0.3 g threshold, seeds 100–109, K = 10, ±0.1 bound", "R.md") == []


def test_broken_markers_are_errors_naming_the_file():
    blocks = {"headline": "x"}
    with pytest.raises(DocsError, match="R.md: unknown block 'headlines'"):
        apply_blocks("<!-- generated: headlines -->\n<!-- end generated: headlines -->", blocks, "R.md")
    with pytest.raises(DocsError, match="R.md: 1 '<!-- generated: NAME -->' markers but 0 closed"):
        apply_blocks("<!-- generated: headline -->\nno end\n", blocks, "R.md")
    with pytest.raises(DocsError, match="R.md: block 'headline' is closed by 'end generated: paper'"):
        apply_blocks("<!-- generated: headline -->\n<!-- end generated: paper -->", blocks, "R.md")


def test_the_command_writes_the_summary_and_pages_and_check_fails_on_a_planted_number(run: Path, capsys):
    from comfort_irl.cli import main

    root = run.parents[1]
    (root / "docs").mkdir()
    (root / "README.md").write_text(PAGE)
    (root / "docs" / "results.md").write_text("# R\n\n<!-- generated: runs -->\n<!-- end generated: runs -->\n")
    (root / "docs" / "decisions.md").write_text("History: 7/10 then (the lab notebook is not checked).\n")
    assert main(["docs", "--root", str(root), "--run", str(run)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pages_written"] == ["README.md", "docs/results.md"] and out["runs"] == {"runs/tiny": "paper"}
    assert json.loads((root / "docs/results/summary.json").read_text())["runs"]["runs/tiny"]["seeds"][0] == 100
    assert main(["docs", "--root", str(root), "--check"]) == 0
    readme = (root / "README.md").read_text()
    (root / "README.md").write_text(readme.replace("**9/10, 0.200 g", "**8/10, 0.200 g"))
    capsys.readouterr()
    assert main(["docs", "--root", str(root), "--check"]) == 1
    err = capsys.readouterr().err
    assert "README.md:" in err and "block 'headline' differs" in err


def test_each_table_takes_the_newest_run_with_its_part_and_unused_runs_are_dropped(run: Path):
    old = summarise_run(run, name="runs/old")
    old["created"], old["machines"][0]["code"] = "2026-12-01T00:00:00+00:00", "commit not recorded"
    old["peers"] = {"seeds": [100, 101], "trainers": ["plain"], "versions": {}, "wall_s": {},
                    "rows": [{"method": "LogReg-IRL reward + DDPG", "key": "learned/plain", "n": 2, "finished": 2,
                              "comfortable": 2, "max_lat_acc_g": None},
                             {"method": "BC", "key": "bc", "n": 2, "finished": 2, "comfortable": 1, "max_lat_acc_g": None}]}
    older = {**summarise_run(run, name="runs/older"), "created": "2026-11-01T00:00:00+00:00"}
    new = summarise_run(run, name="runs/new")
    summary = merge_summary(merge_summary(None, [older, old]), [new])
    assert list(summary["runs"]) == ["runs/new", "runs/old"]  # older: every part of it is in a newer run
    blocks = render_blocks(summary)
    assert "`runs/new` (profile paper); commit 0123456" in blocks["headline"] and "runs/old" not in blocks["headline"]
    assert "`runs/old` (profile paper); commit not recorded, seeds 100, 101" in blocks["peers"]
    assert "| BC | 1/2, –, p = 0.5 |" in blocks["peers"]
    assert "| paper | `runs/old` | commit not recorded |" in blocks["runs"] and "`peers`" in blocks["runs"]
