"""Stages 2–5 end to end on hand-made experts (the lane keeper as a DDPG actor), with a small
shaped-reward DDPG budget: the plumbing, the manifest and the report, in the default run."""

import json
import re
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from handmade import with_handmade_experts  # noqa: E402

from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
from comfort_irl.jobs.manifest import Manifest, run_stages
from comfort_irl.pipeline.stages import STAGE_NAMES, centripetal_floor_g, pipeline_stages

OVERRIDES = [
    "experts.k=2",
    "generate.episodes_per_model=1",
    "irl.max_epochs=3",
    "shaped.seeds=[5]",
    "shaped.workers=1",
    "shaped.ddpg.total_env_steps=600",
    "shaped.ddpg.warmup_steps=200",
    "shaped.ddpg.eval_interval=300",
    "shaped.ddpg.checkpoint_interval=100",
    "controls.seeds=[5]",
    "controls.workers=1",
    'controls.trainers=["constrained", "plain"]',  # the two the tests below look at (the default adds discriminating)
    # not the paper's 0.3 g: test_one_comfort_threshold_reaches_every_stage looks for stray 0.3s
    "comfort.threshold_g=0.2",
]


HLINES: list[float] = []  # every horizontal line a figure of the fixture's run drew


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    from matplotlib.axes import Axes

    run = tmp_path_factory.mktemp("run")
    cfg = load_pipeline_config("quick", overrides=OVERRIDES)
    save_run_config(run, cfg)
    stages = with_handmade_experts(pipeline_stages(cfg, progress=False))
    axhline = Axes.axhline

    def recording_axhline(self, y=0, *args, **kwargs):
        HLINES.append(float(y))
        return axhline(self, y, *args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:  # workers=1: every stage draws in this process
        mp.setattr(Axes, "axhline", recording_axhline)
        report = run_stages(run, stages, log=lambda s: None)
    return run, cfg, stages, report


def _threshold_values(obj, path=""):
    """(path, value) of every key naming a threshold in g (…threshold_g), anywhere in a JSON document."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k.endswith("threshold_g") and not isinstance(v, (dict, list)):
                yield f"{path}.{k}", v
            yield from _threshold_values(v, f"{path}.{k}")
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _threshold_values(v, f"{path}[{i}]")


def test_stage_keys_are_those_of_runs_made_when_each_stage_held_a_copy_of_comfort():
    """Until [comfort] was passed down, experts, generate and shaped each held a copy of it, and
    the stage keys hashed those sections: the keys built the old way, by hand (each section's
    to_dict plus its copy fields), equal today's, so such runs resume without retraining. Those runs
    searched without noisy runs: experts.noisy_runs = 0 is that search, and leaves the field out."""
    from comfort_irl.config import config_hash, to_dict
    from comfort_irl.jobs.manifest import stage_key
    from comfort_irl.pipeline.config import key_data

    cfg = load_pipeline_config("quick", overrides=["comfort.threshold_g=0.25", "comfort.measure=proxy", "experts.noisy_runs=0"])
    t, m = 0.25, "proxy"
    common = {"env": to_dict(cfg.env), "numerics": to_dict(cfg.numerics)}
    experts = {**{k: v for k, v in to_dict(cfg.experts).items() if k != "noisy_runs"}, "threshold_g": t, "measure": m}
    generate = {**to_dict(cfg.generate), "comfort_threshold_g": t, "comfort_measure": m}
    shaped = {**to_dict(cfg.shaped), "comfort_threshold_g": t, "measure": m}
    old = {"train-experts": {"experts": experts, **common},
           "generate": {"generate": generate, **common},
           "irl": {"irl": to_dict(cfg.irl), "numerics": common["numerics"]},
           "train-shaped": {"shaped": shaped, **common},
           "controls": {"controls": to_dict(cfg.controls), "shaped": shaped, "irl": to_dict(cfg.irl), **common},
           # the grid stage came later (issue 31): analyse depends on it, so an older run's analyse
           # (minutes, no training) runs again once the grid has; every training stage keeps its key
           "grid": {"grid": to_dict(cfg.grid), "controls": to_dict(cfg.controls), "shaped": shaped, **common},
           "analyse": {"analysis": to_dict(cfg.analysis), "numerics": common["numerics"]}}
    stages = pipeline_stages(cfg, progress=False)
    assert [s.name for s in stages] == list(old)
    upstream: dict[str, str] = {}
    for s in stages:  # each key as the manifest computes it: the section and the upstream keys
        upstream[s.name] = stage_key(s.config, [upstream[d] for d in s.depends])
        assert upstream[s.name] == stage_key(old[s.name], [upstream[d] for d in s.depends]), s.name
    assert [s.depends for s in stages if s.name == "grid"] == [("controls",)]
    # results.json's config_hash likewise
    whole = {**to_dict(cfg), "experts": experts, "generate": generate, "shaped": shaped}
    assert config_hash(key_data(cfg)) == config_hash(whole)
    # another criterion is another key for the stages that apply it, and the same for irl
    other = pipeline_stages(load_pipeline_config("quick", overrides=["comfort.threshold_g=0.2", "experts.noisy_runs=0"]),
                            progress=False)
    changed = {a.name for a, b in zip(stages, other) if stage_key(a.config, []) != stage_key(b.config, [])}
    assert changed == {"train-experts", "generate", "train-shaped", "controls", "grid"}


def test_sensor_coverage_against_a_hand_made_reference(finished_run):
    """Experts whose finders all read 0–10 m: on the straight every step has a finder beyond (the
    one straight ahead reads 200 m), none below; against experts that read 0–300 m, none outside."""
    import numpy as np

    from comfort_irl.experiments.transfer import sensor_coverage
    from comfort_irl.sim.env import EnvConfig

    run, *_ = finished_run
    rng = np.random.default_rng(0)
    s = rng.uniform(0, 10, size=(400, 31)).astype(np.float32)
    near = sensor_coverage(run, EnvConfig(track="straight"), reference={"s": s, "s_next": s})
    assert near["steps_outside_frac"] == 1.0 and near["readings_below_frac"] == 0.0
    assert near["readings_above_frac"] > 0 and near["finder_range_course_m"][1] == 200.0
    s[:, 6:25] = rng.uniform(0, 300, size=(400, 19))
    s[:2, 6:25] = [[0.0], [300.0]]  # the central share's quantiles reach the ends
    wide = sensor_coverage(run, EnvConfig(track="straight"), reference={"s": s, "s_next": s}, central=1.0)
    assert wide["steps_outside_frac"] == 0.0 and wide["readings_above_frac"] == 0.0


def test_one_comfort_threshold_reaches_every_stage(finished_run):
    """comfort.threshold_g = 0.2 is what every stage applied: no 0.3 in any JSON the run wrote,
    no ±0.3 line in any figure, none in the report but the paper's own column."""
    run, cfg, _, _ = finished_run
    assert cfg.comfort.threshold_g == 0.2
    found = []
    for f in sorted(run.rglob("*.json")):
        found += [(f"{f.relative_to(run)}{p}", v) for p, v in _threshold_values(json.loads(f.read_text()))]
    assert len(found) > 10  # experts' summary is faked; datasets, shaped, controls, results remain
    assert {v for _, v in found} == {0.2}, [x for x in found if x[1] != 0.2]
    csv = (run / "datasets" / "trajectories.csv").read_text().splitlines()
    col = csv[0].split(",").index("comfort_threshold_g")
    assert {line.split(",")[col] for line in csv[1:]} == {"0.2"}
    assert HLINES and not [y for y in HLINES if abs(abs(y) - 0.3) < 1e-9]
    assert [y for y in HLINES if abs(abs(y) - 0.2) < 1e-9]
    stray = [ln for ln in (run / "report.md").read_text().splitlines()
             # 0.3, not 0.315, 10.3, a signed ρ of +0.30, nor a measured median with its interval, 0.30 (0.29–0.31)
             if re.search(r"(?<![\d.+\-−(–])0\.30*(?![\d–])(?! \()", ln)]
    assert stray == [next(ln for ln in stray if ln.startswith("| comfort threshold"))]
    assert stray[0].split("|")[2].strip() == "0.3" and stray[0].split("|")[3].strip() == "0.2"


def test_every_stage_completes_and_writes_its_outputs(finished_run):
    run, cfg, stages, report = finished_run
    assert list(report) == list(STAGE_NAMES)
    m = Manifest.open(run)
    for name in STAGE_NAMES:
        e = m.entry(name)
        assert e["status"] == "complete"
        for out in e["outputs"]:
            assert (run / out).exists(), out
    for f in ("results.json", "report.md", "report.html", "irl/reward_model.safetensors", "figures/fig8_gradients.png",
              "shaped/fig7_seed005.png", "datasets/trajectories.csv", "controls/summary.json",
              "controls/permuted/reward_model.safetensors", "figures/controls_overlay.png"):
        assert (run / f).exists(), f


def test_results_carry_the_measured_numbers(finished_run):
    run, cfg, _, _ = finished_run
    res = json.loads((run / "results.json").read_text())
    assert res["experts"]["count"] == 2
    ds = res["datasets"]
    # two hand-made experts, one expert and one baseline episode each, all the way down the course
    assert ds["expert"]["episodes"] == 2 and ds["baseline"]["episodes"] == 2
    # the quick profile's TORCS clock: 1,291-1,293 control steps to the course end (a mean period of 21.1 ms)
    assert ds["expert"]["transitions"] > 2 * 1290
    assert ds["expert"]["comfort_rate"] == 1.0 and ds["baseline"]["comfort_rate"] == 0.0
    m = res["classifier"]["train"]["matrix"]
    assert sum(map(sum, m)) + sum(map(sum, res["classifier"]["heldout"]["matrix"])) == ds["expert"]["transitions"] + ds["baseline"]["transitions"]
    # tol: the paper's Table III prints 73.01 %: half a unit in the last place
    assert res["classifier"]["paper"]["indices_paper_convention"]["specificity"] == pytest.approx(0.7301, abs=5e-5)
    assert len(res["gradients"]["sensors"]) == 31
    assert res["shaped"]["seeds"][0]["seed"] == 5
    conds = {(c["trainer"], c["reward"]): c for c in res["controls"]["conditions"]}
    assert set(conds) == {(t, r) for t in ("constrained", "plain") for r in ("learned", "kai", "survival", "permuted")}
    # the learned x plain cell (the shaped stage's trainer, shaped.trainer) is the shaped stage's seed, copied, not retrained
    assert conds[("plain", "learned")]["seeds"][0]["max_lat_acc_g"] == res["shaped"]["seeds"][0]["max_lat_acc_g"]
    assert conds[("plain", "learned")]["reward_scale"] == 1.0
    assert len(res["controls"]["verdict"]) == 2
    report = (run / "report.md").read_text()
    assert report.index("What the controls show") < report.index("The paper's numbers beside ours")
    assert res["course"]["centripetal_floor_g"] == pytest.approx(centripetal_floor_g("zcourse", 80.0))
    assert res["course"]["centripetal_floor_g"] == pytest.approx((80 / 3.6) ** 2 / 500 / 9.80665)



def test_results_and_report_carry_the_reward_check(finished_run):
    """The analyse stage's reward check: the held-out datasets and every controls cell, re-driven
    as it was judged (so its max |a_y| is the judged one, bit for bit)."""
    run, _, _, _ = finished_run
    rc = json.loads((run / "results.json").read_text())["reward_check"]
    names = [g["name"] for g in rc["groups"]]
    assert names[:3] == ["expert, held out", "baseline, held out", "expert + baseline, held out"]
    assert len(names) == 3 + 8 and "plain × permuted" in names  # 2 trainers × 4 rewards
    assert rc["split_source"].startswith("model.meta")
    assert rc["controls"].startswith("8 controls policies re-driven") and "8 of them reproduced" in rc["controls"]
    report = (run / "report.md").read_text()
    assert "Does the learned reward price comfort?" in report and (run / "figures" / "reward_check.png").exists()


def test_the_report_opens_with_the_verdict_and_the_course_map(finished_run):
    """The analyse stage's course map: per trainer the learned reward beside kai, drawn from the
    reward check's re-driven runs; the report's first screen is the verdict and that map; the
    overlay in the report is the analyse stage's own (experts in front of the baselines' band)."""
    run, _, _, _ = finished_run
    res = json.loads((run / "results.json").read_text())
    cm = res["course_map"]
    assert cm["source"] == "controls" and cm["control"] == "kai" and (run / cm["figure"]).stat().st_size > 0
    conds = {(c["trainer"], c["reward"]): c for c in res["controls"]["conditions"]}
    assert [(p["trainer"], p["reward"]) for p in cm["panels"]] == [("constrained", "learned"), ("constrained", "kai"),
                                                                    ("plain", "learned"), ("plain", "kai")]
    for p in cm["panels"]:
        c = conds[(p["trainer"], p["reward"])]
        assert p["seeds"] == [5] and p["comfortable"] == round(c["summary"]["comfort_rate"] * c["n"])
    assert "over 0.2 g" in cm["note"]  # the run's threshold, not the paper's
    m = Manifest.open(run)
    assert {"figures/course_map.png", "figures/trajectories_band.png"} <= set(m.entry("analyse")["outputs"])
    md = (run / "report.md").read_text()
    first_table = md.index("\n| ")
    pic = md.index("![The line each reported policy drove")
    assert md.index("](figures/course_map.png)") > pic
    for v in res["controls"]["verdict"]:
        assert md.index(v) < pic < first_table
    assert "![All trajectories: the experts' lines in front of the baselines'" in md and "(figures/trajectories_band.png)" in md


def test_results_and_report_name_the_machine_and_its_numerics(finished_run):
    """Each stage records the CPU, numerics mode, library versions and commit it ran with; results.json
    groups the stages by machine and the report says which CPU made the numbers."""
    from comfort_irl import numerics
    from comfort_irl.provenance import code_version, describe

    run, _, _, _ = finished_run
    here, code = numerics.machine(), code_version()
    m = Manifest.open(run)
    assert all(m.entry(name)["machine"] == here and m.entry(name)["code"] == code for name in STAGE_NAMES)
    res = json.loads((run / "results.json").read_text())
    assert res["machines"] == [{**here, "code": code, "stages": list(STAGE_NAMES)}]
    assert here["mode"] == "portable" and here["versions"]["numpy"]
    report = (run / "report.md").read_text()
    assert f"Made on {here['cpu_model']} (portable numerics" in report and describe(code) in report


def test_results_and_report_carry_the_comfort_measures(finished_run):
    run, _, _, _ = finished_run
    res = json.loads((run / "results.json").read_text())
    seed = res["shaped"]["seeds"][0]
    assert seed["measures"]["max_lat_acc_g"] == seed["max_lat_acc_g"]  # the same run, measured twice
    assert seed["measures"]["iso2631_wd_rms_m_s2"] is not None and seed["measures"]["iso2631_band"]
    assert res["shaped"]["summary"]["measures"]["rms_lat_jerk_g_s"]["n"] == 1
    ds = res["datasets"]
    # ±0.2 steering noise sways the car: the baseline's weighted RMS and steering rate exceed the experts'
    for k in ("iso2631_wd_rms_m_s2", "rms_steer_rate_deg_s", "rms_lat_jerk_g_s"):
        assert ds["baseline"]["measures"][k]["median"] > ds["expert"]["measures"][k]["median"], k
    for c in res["controls"]["conditions"]:
        assert c["summary"]["measures"]["iso2631_band_of_median"], c["reward"]
        assert c["seeds"][0]["measures"]["max_lat_acc_g"] == c["seeds"][0]["max_lat_acc_g"]
    report = (run / "report.md").read_text()
    assert "The same conditions by the comfort measures" in report and "Comfort measures per class" in report
    assert "ISO 2631-1 W_d RMS [m/s²] (band)" in report


def test_second_run_skips_and_a_changed_setting_reruns_downstream(finished_run):
    run, cfg, stages, _ = finished_run
    again = run_stages(run, stages, log=lambda s: None)
    assert all(r["skipped"] for r in again.values())
    cfg2 = load_pipeline_config("quick", overrides=OVERRIDES + ["analysis.seed=3"])
    st2 = pipeline_stages(cfg2, progress=False)
    st2[0] = stages[0]
    rep = run_stages(run, st2, log=lambda s: None)
    assert [k for k, v in rep.items() if not v["skipped"]] == ["analyse"]


def test_irl_command_after_truncating_the_expert_dataset(finished_run, tmp_path, capsys):
    """As a user found it: `comfort-irl irl --run RUN` after truncating the expert dataset
    reported irl complete. Now it says which file changed and what to run."""
    import shutil

    from comfort_irl.cli import main

    src, _, _, _ = finished_run
    run = tmp_path / "run"
    shutil.copytree(src, run)
    assert main(["irl", "--run", str(run), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "[irl] complete with the same configuration: skipped (outputs and inputs unchanged)" in out
    assert json.loads(out[out.index("{"):])["irl"]["skipped"] is True
    rel = "datasets/comfort-irl/zcourse/expert-v0/data/main_data.hdf5"
    assert rel in Manifest.open(run).entry("generate")["files"]
    data = (run / rel).read_bytes()
    (run / rel).write_bytes(data[: len(data) // 2])
    assert main(["irl", "--run", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"comfort-irl: error: {run}: stage 'generate' must be complete first (its output {rel}: size "
                   f"{len(data)} → {len(data) // 2} bytes); run `comfort-irl generate --run {run}` or `comfort-irl reproduce`"]


def test_outputs_are_relative_to_a_relative_run_directory():
    """`make quick` runs in runs/quick (relative): figure paths built from it must not be doubled."""
    from comfort_irl.pipeline.stages import _rel

    run = Path("runs/quick")
    assert _rel(run, [run / "figures" / "fig8.png", "irl/history.json"]) == ["figures/fig8.png", "irl/history.json"]
    assert _rel(Path("/abs/run"), [Path("/abs/run/a.json")]) == ["a.json"]


def test_course_entry_names_a_course_file_by_its_track_name(tmp_path):
    from comfort_irl.pipeline.stages import course_entry
    from comfort_irl.sim.track import load_track

    p = tmp_path / "my_file.toml"
    p.write_text(Path(load_track("lane_change").source).read_text().replace('name = "lane_change"', 'name = "my_course"'))
    c = course_entry(load_pipeline_config("quick", overrides=[f"env.track={p}"]))
    assert c["track"] == "my_course" and c["track_setting"] == str(p)
    # tol: 447.17 m, 150 + 25 + 150 + 4·250·radians(7), printed to 2 decimals: half a unit
    assert c["length_m"] == pytest.approx(447.17, abs=0.005) and c["width_m"] == 12.0 and c["min_radius_m"] == 250.0
    assert c["centripetal_floor_g"] == pytest.approx((80 / 3.6) ** 2 / 250 / 9.80665)


def test_transfer_on_a_second_course_reuses_the_own_course_cells(finished_run, tmp_path, capsys):
    """`comfort-irl transfer` with the run's tiny budget: on the run's own course the shaped and
    controls cells are copied (same keys); on the straight one both rewards are trained; the
    report gains the section and results.json the numbers."""
    import shutil

    from comfort_irl.cli import main

    src, cfg, _, _ = finished_run
    run = tmp_path / "run"
    shutil.copytree(src, run)
    assert main(["transfer", "--run", str(run), "--tracks", "zcourse,straight", "--workers", "1", "--no-progress"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["track"] for r in out["transfer"]] == ["zcourse", "straight"]
    t = json.loads((run / "transfer" / "summary.json").read_text())
    assert t["trained_on"] == "zcourse" and t["control"] == "kai" and t["seeds"] == [5]
    own, other = t["courses"]
    assert own["trained_on"] and not other["trained_on"]
    shaped = json.loads((run / "shaped" / "seed005.json").read_text())["metrics"]
    kai = json.loads((run / "controls" / "kai_plain_seed005.json").read_text())["metrics"]  # transfer's default: shaped.trainer
    assert t["trainer"] == "plain"
    assert own["conditions"][0]["seeds"][0]["max_lat_acc_g"] == shaped["max_lat_acc_g"]
    assert own["conditions"][1]["seeds"][0]["max_lat_acc_g"] == kai["max_lat_acc_g"]
    assert own["centripetal_floor_g"] == pytest.approx((80 / 3.6) ** 2 / 500 / 9.80665)
    assert other["centripetal_floor_g"] == 0.0 and "floor_ratio" not in other["conditions"][0]
    assert (run / "transfer" / "straight_learned_plain_seed005.json").exists()
    assert (run / "transfer" / "straight_kai_plain_seed005.json").exists()
    assert own["sensors"]["lane_keeper_finished"] and other["sensors"]["lane_keeper_finished"]
    assert 0 <= own["sensors"]["steps_outside_frac"] <= 1
    res = json.loads((run / "results.json").read_text())
    assert res["transfer"]["courses"][1]["track"] == "straight"
    assert "Transfer: the reward learned on `zcourse` on other courses" in (run / "report.md").read_text()
    # a second call trains nothing and leaves the summary as it was
    before = (run / "transfer" / "summary.json").read_text()
    assert main(["transfer", "--run", str(run), "--tracks", "zcourse,straight", "--workers", "1", "--no-progress"]) == 0
    assert (run / "transfer" / "summary.json").read_text() == before
    assert main(["transfer", "--run", str(run), "--tracks", "zcourse,nosuchtrack"]) == 2
    assert "--tracks" in capsys.readouterr().err


def test_torcs_compare_refreshes_the_report(finished_run, tmp_path, capsys):
    """`comfort-irl torcs compare --no-drive --torcs-run` on a finished run: compare.json changes the
    analyse key, so the command re-renders the report with the "Built-in vs TORCS" section."""
    import shutil

    from test_torcs_compare import _trun

    from comfort_irl.cli import main

    src = finished_run[0]
    run = tmp_path / "run"
    shutil.copytree(src, run)
    assert "Built-in vs TORCS" not in (run / "report.md").read_text()
    assert main(["torcs", "compare", "--run", str(run), "--torcs-run", str(_trun(tmp_path)), "--no-drive"]) == 0
    assert json.loads(capsys.readouterr().out)["report_refreshed"] is True
    md = (run / "report.md").read_text()
    assert "## Built-in vs TORCS" in md and "| TORCS, training data, paper's convention | 87.50 % |" in md


def test_robustness_grid_gives_both_stops_from_one_training(finished_run, tmp_path, capsys):
    """`comfort-irl robustness`: each (bound, reward, seed) trains the whole budget once; its first
    finished evaluation, judged, is the first-finish stop, and at the run's own bound that equals
    the controls' plain cells (trained separately with the first-finish stop) bit for bit."""
    import shutil

    from comfort_irl.cli import main

    src, cfg, _, _ = finished_run
    run = tmp_path / "run"
    shutil.copytree(src, run)
    assert main(["robustness", "--run", str(run), "--workers", "1", "--no-progress", "--controls", "kai"]) == 0
    out = json.loads(capsys.readouterr().out)
    grid = {(r["bound"], r["stop"], r["reward"]) for r in out["robustness"]}
    assert grid == {(b, s, r) for b in (cfg.shaped.plain_action_scale, 0.25) for s in ("first finish", "whole budget")
                    for r in ("learned", "kai")}
    rb = json.loads((run / "robustness" / "summary.json").read_text())
    corner = {r["reward"]: r for r in rb["rows"] if r["bound"] == cfg.shaped.plain_action_scale and r["stop"] == "first finish"}
    for reward in ("learned", "kai"):
        ctl = json.loads((run / "controls" / f"{reward}_plain_seed005.json").read_text())["metrics"]
        assert corner[reward]["summary"]["max_lat_acc_g"]["median"] == ctl["max_lat_acc_g"]
        assert corner[reward]["finished"] == int(ctl["success"])
    whole = json.loads((run / "robustness" / "learned_plain_b025_stops_seed005.json").read_text())["metrics"]
    assert whole["env_steps"] == cfg.shaped.ddpg.total_env_steps  # the whole budget was trained
    assert "at_first_finish" in whole
    assert rb["controls"] == ["kai"] and "comfort_p_learned_better" in corner["kai"]
    assert "Robust or tuned?" in (run / "report.md").read_text()


def test_controls_grid_runs_on_a_one_frame_run(finished_run, tmp_path, run_controls_grid):
    """benchmarks/controls_grid.py on the paper's one-frame state (the 2-frame run has its own test in
    test_frames_pipeline.py): the oracle and a lower bound at one bound, both stops from one training."""
    run, *_ = finished_run
    res = run_controls_grid(run, tmp_path / "cells", rewards="oracle,survival", trainers="discriminating", bounds="0.1")
    assert res["frames"] == 1
    assert {(c["stop"], c["reward"]) for c in res["conditions"]} == {(s, r) for s in ("first", "whole")
                                                                     for r in ("oracle", "survival")}
