import copy

import jsonschema
import numpy as np
import pytest

from comfort_irl.analysis.classifier import PAPER_TABLE_II, classifier_indices
from comfort_irl.analysis.report import PAPER, paper_comparison, validate_results, write_report
from comfort_irl.analysis.stats import summarize
from comfort_irl.rollout.measures import measures_from_arrays, summarize_measures


def _results():
    idx = classifier_indices(PAPER_TABLE_II)
    conf = {"matrix": PAPER_TABLE_II.tolist(), "indices_textbook": idx["textbook"], "indices_paper_convention": idx["paper_convention"]}
    seeds = [{"seed": s, "success": True, "max_lat_acc_g": 0.11 + 0.01 * s, "max_lat_acc_proxy_g": 0.005, "distance_m": 600.0, "comfortable": True} for s in range(3)]
    return {
        "schema_version": 1,
        "profile": "test",
        "course": {"track": "zcourse", "length_m": 600.0, "target_speed_kmh": 80.0, "centripetal_floor_g": 0.1007, "comfort_threshold_g": 0.3},
        "experts": {"k_target": 2, "count": 2, "attempts": 3, "accepted": [{"id": "expert_00", "seed": 0, "max_lat_acc_g": 0.15, "max_lat_acc_proxy_g": 0.02}]},
        "datasets": {"expert": {"episodes": 2, "transitions": 2700, "comfort_rate": 1.0}, "baseline": {"episodes": 2, "transitions": 2600, "comfort_rate": 0.0}},
        "classifier": {"train": conf, "paper": conf},
        "gradients": {"sensors": [{"name": "speedZ", "mean": 0.1, "median": 0.1, "share_positive": 0.9}]},
        "shaped": {"seeds": seeds, "summary": {
            "max_lat_acc_g": summarize([s["max_lat_acc_g"] for s in seeds]),
            "max_lat_acc_proxy_g": summarize([s["max_lat_acc_proxy_g"] for s in seeds]),
            "success_rate": 1.0, "comfort_rate": 1.0}},
        "timings": {"experts": 1.0, "generate": None},
    }


def test_paper_comparison_puts_table3_beside_ours():
    rows = {r["quantity"]: r for r in paper_comparison(_results())}
    acc = rows["Table III accuracy (paper's convention, training data)"]
    # our classifier here *is* the paper's Table II, so the two columns must agree
    assert acc["paper"] == acc["ours"] == "80.76 %"
    spec = rows["Table III specificity (paper's convention, training data)"]
    assert spec["paper"] == spec["ours"] == "73.01 %"
    assert rows["accepted expert models K"]["paper"] == PAPER["experts_k"]


def test_write_report_validates_and_embeds(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    (tmp_path / "figures").mkdir()
    fig.savefig(tmp_path / "figures" / "fig7.png")
    paths = write_report(tmp_path, _results(), {"fig7_seed0": "figures/fig7.png"})
    md = paths["report_md"].read_text()
    html = paths["report_html"].read_text()
    assert "| Table III accuracy (paper's convention, training data) | 80.76 % | 80.76 % |" in md
    assert "data:image/png;base64," in html
    assert "0.101 g" in md  # the centripetal floor is stated
    # every Markdown table row has as many cells as its header (a literal | in a cell is escaped)
    import re

    for block in md.split("\n\n"):
        lines = [ln for ln in block.splitlines() if ln.startswith("|")]
        if lines:
            counts = {len(re.findall(r"(?<!\\)\|", ln)) for ln in lines}
            assert len(counts) == 1, lines[:3]


def test_schema_rejects_missing_and_wrong_fields():
    r = _results()
    r["paper_comparison"] = paper_comparison(r)
    bad = copy.deepcopy(r)
    del bad["shaped"]["summary"]["comfort_rate"]
    with pytest.raises(jsonschema.ValidationError, match="comfort_rate"):
        validate_results(bad)
    bad = copy.deepcopy(r)
    bad["classifier"]["train"]["matrix"] = [[1, 2, 3], [4, 5, 6]]
    with pytest.raises(jsonschema.ValidationError):
        validate_results(bad)


def test_the_report_names_the_course_by_its_track_name(tmp_path):
    """A course given as a file (env.track = a path) is named by its TOML's name; the path stays
    in results.json as track_setting, and the geometry and floor stand beside it."""
    r = _results()
    r["course"].update({"track": "my_course", "track_setting": "/somewhere/my_file.toml", "width_m": 12.0,
                        "min_radius_m": 250.0, "centripetal_floor_g": 0.2014})
    md = write_report(tmp_path, r, {})["report_md"].read_text()
    assert "Course `my_course` (600 m, 12 m wide, tightest arc R = 250 m)" in md
    assert "my_file" not in md and "0.201 g" in md
    r["course"].update({"min_radius_m": None, "centripetal_floor_g": 0.0})
    assert "no arcs" in write_report(tmp_path, r, {})["report_md"].read_text()


def _with_measures():
    r = _results()
    t = np.arange(3000) * 0.02  # 60 s
    runs = [measures_from_arrays(0.1 * (1 + s) * np.sin(2 * np.pi * 1.0 * t), np.zeros(t.size), 0.01 * np.sin(t), 0.02, 0.3)
            for s in range(3)]
    for s, m in zip(r["shaped"]["seeds"], runs):
        s["measures"] = m
    r["shaped"]["summary"]["measures"] = summarize_measures(runs, summarize)
    for cls in ("expert", "baseline"):
        r["datasets"][cls]["measures"] = summarize_measures(runs)
    r["experts"]["accepted"][0]["measures"] = runs[0]
    return r, runs


def test_report_shows_the_comfort_measures(tmp_path):
    r, runs = _with_measures()
    md = write_report(tmp_path, r, {})["report_md"].read_text()
    # a 1 Hz sine of amplitude 0.1 g: W_d(1 Hz) = 1.011, a_w = 1.011 × 0.1 × 9.80665 / √2 = 0.701 m/s²
    # (0.3 % low over 60 s: the filter's start transient)
    wd = runs[0]["iso2631_wd_rms_m_s2"]
    # tol: physics and digits: the start transient (0.3 %), Table 3's 1.011 (±0.05 %) and 0.701's
    # own 3 decimals (±0.07 %): 0.42 %, 0.5 % allowed
    assert wd == pytest.approx(0.701, rel=0.005)
    assert f"| 0 | yes | 0.11 | 0.005 | – | {wd:.3f} (fairly uncomfortable) |" in md
    assert f"| ISO 2631-1 W_d RMS [m/s²] | {runs[1]['iso2631_wd_rms_m_s2']:.4g} |" in md  # the median run (0.2 g)
    assert "| time with \\|a_y\\| ≥ 0.1 g | 64.0 % | 0.0 % | 80.0 % |" in md
    assert "| ISO 2631-1 comfort band of the median | very uncomfortable | very uncomfortable |" in md
    assert "ISO 2631-1 comfort band of the median W_d RMS: **very uncomfortable**" in md


def test_schema_checks_the_measures():
    r, _ = _with_measures()
    r["paper_comparison"] = paper_comparison(r)
    bad = copy.deepcopy(r)
    bad["shaped"]["seeds"][0]["measures"]["iso2631_band"] = "rather nice"
    with pytest.raises(jsonschema.ValidationError, match="rather nice"):
        validate_results(bad)
    bad = copy.deepcopy(r)
    del bad["shaped"]["seeds"][0]["measures"]["rms_steer_rate_deg_s"]
    with pytest.raises(jsonschema.ValidationError, match="rms_steer_rate_deg_s"):
        validate_results(bad)


def _with_controls_and_map(tmp_path):
    """_results() with a controls entry (its verdict) and a course map, and the map's PNG in tmp_path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = _results()
    sm = {"max_lat_acc_g": summarize([0.12, 0.13]), "max_lat_acc_proxy_g": summarize([0.01, 0.02]), "success_rate": 1.0,
          "comfort_rate": 1.0, "train_wall_s": summarize([10.0, 11.0])}
    r["controls"] = {"conditions": [{"trainer": "plain", "reward": rw, "n": 2, "reward_scale": 1.0, "summary": sm,
                                     "seeds": [{"seed": 1}, {"seed": 2}]} for rw in ("learned", "kai")],
                     "normalisation": "learned_rms", "stop_patience": 0, "comfort_threshold_g": 0.3, "measure": "physical",
                     "verdict": ["**plain trainer**: VERDICT ONE.", "VERDICT TWO."]}
    r["course_map"] = {"figure": "figures/course_map.png", "control": "kai", "source": "controls", "note": "MAP NOTE.",
                       "panels": [{"trainer": "plain", "reward": rw, "comfortable": 2, "n": 2, "seeds": [1, 2]} for rw in ("learned", "kai")]}
    (tmp_path / "figures").mkdir(exist_ok=True)
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    fig.savefig(tmp_path / "figures" / "course_map.png")
    plt.close(fig)
    return r


def test_the_first_screen_is_the_verdict_and_the_course_map_before_any_table(tmp_path):
    """report.md and report.html open with the controls' verdict sentences, then the course map,
    and only then the course paragraph and the first long table; the verdict is not repeated."""
    from comfort_irl.analysis.report import build_blocks

    r = _with_controls_and_map(tmp_path)
    blocks = build_blocks({**r, "paper_comparison": paper_comparison(r)}, {"course_map": "figures/course_map.png"})
    kinds = [b[0] for b in blocks]
    assert kinds[:4] == ["h1", "p", "p", "img"] and kinds.index("table") > 4
    assert [b[1] for b in blocks[1:3]] == r["controls"]["verdict"] and blocks[3][1] == "figures/course_map.png"
    assert "learned reward beside kai" in blocks[3][2] and "MAP NOTE." in blocks[3][2]
    paths = write_report(tmp_path, r, {"course_map": "figures/course_map.png"})
    for text, table, img in ((paths["report_md"].read_text(), "\n| ", "![The line each reported policy drove"),
                             (paths["report_html"].read_text(), "<table>", "<img src='data:image/png;base64,")):
        one, two, pic, course, first_table = (text.index(s) for s in ("VERDICT ONE.", "VERDICT TWO.", img,
                                                                       "A car that follows the road needs", table))
        assert one < two < pic < course < first_table
        assert text.count("VERDICT ONE.") == 1  # the controls section no longer repeats it
    assert "The verdict at the top of this report is read from the table below." in paths["report_md"].read_text()


def test_without_controls_the_first_screen_is_the_shaped_stages_result(tmp_path):
    r = _with_controls_and_map(tmp_path)
    del r["controls"]
    r["shaped"]["seeds"] = [{**s, "trainer": "plain", "comfortable": s["seed"] != 0} for s in r["shaped"]["seeds"]]
    r["course_map"] = {**r["course_map"], "source": "shaped", "panels": r["course_map"]["panels"][:1]}
    md = write_report(tmp_path, r, {"course_map": "figures/course_map.png"})["report_md"].read_text()
    lines = [ln for ln in md.splitlines() if ln.strip()]
    assert lines[0].startswith("# comfort-irl reproduction")
    assert lines[1].startswith("**plain trainer**: the learned reward gave 2/3 comfortable policies (< 0.3 g), 3/3 finished")
    assert "has no controls" in lines[1] and lines[2].startswith("![The line each reported policy drove") and "shaped stage's policies" in lines[2]
    assert md.index(lines[2]) < md.index("\n| ")


def test_report_shows_the_experts_acceptance_and_their_trajectories_beside_the_floor(tmp_path):
    """Issue 31, item 3: how the experts were accepted (their noisy runs), the share of expert
    trajectories satisfying the comfort condition and their median max |a_y| beside the floor."""
    r = _results()
    r["experts"].update(wall_s=123.4, noisy_runs=3, noise={"width": 0.01, "distribution": "uniform", "process": "white",
                                                          "time_s": None})
    r["datasets"]["expert"]["max_lat_acc_g_median"] = 0.1734
    r["datasets"]["baseline"]["max_lat_acc_g_median"] = 1.2
    md = write_report(tmp_path, r, {})["report_md"].read_text()
    assert "2 of 2 wanted experts accepted after 3 attempts in 123 s." in md
    assert "3 runs with the expert trajectories' steering noise (±0.01 uniform, experts.noisy_runs = 3)" in md
    assert "| expert | 2 | 2,700 | 100.00 % | 0.173 |" in md
    assert ("The expert trajectories: 100.00 % satisfy it; their median max |a_y| physical is 0.173 g, beside the "
            "course's centripetal floor of 0.101 g") in md
    # a run made before the setting: accepted on the noise-free run alone, and the report says so
    del r["experts"]["noisy_runs"], r["experts"]["noise"]
    assert "experts.noisy_runs = 0: its noisy trajectories were not tested" in write_report(tmp_path, r, {})["report_md"].read_text()
