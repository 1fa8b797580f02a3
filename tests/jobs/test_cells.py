"""The typed train-and-judge cell: its key follows its fields, and the shaped stage, the controls,
transfer and the robustness grid build one and the same cell where they mean the same one."""

from __future__ import annotations

import dataclasses

import pytest

from comfort_irl import numerics
from comfort_irl.agents.ddpg import DDPGConfig
from comfort_irl.config import config_hash, to_dict
from comfort_irl.jobs.cells import TrainJob
from comfort_irl.pipeline.controls import ControlsConfig, controls_jobs
from comfort_irl.pipeline.shaped import ShapedConfig, shaped_jobs, trainer_config
from comfort_irl.rollout.comfort import ComfortConfig
from comfort_irl.sim.env import EnvConfig


def _job(**fields):
    base = dict(reward="learned", scale=1.0, ddpg=DDPGConfig(), env=EnvConfig(), seed=100, patience=0, threshold_g=0.3,
                measure="physical", model_digest="abc", out="/tmp/x", tag="seed100")
    return TrainJob(**{**base, **fields})


# one changed value per field of the key
CHANGES = {"reward": "kai", "scale": 2.0, "ddpg": DDPGConfig(gamma=0.5), "env": EnvConfig(frames=2), "seed": 101,
           "patience": -1, "threshold_g": 0.2, "measure": "proxy", "model_digest": "abd"}


def test_the_key_is_every_field_not_marked_otherwise():
    key_fields = {f.name for f in dataclasses.fields(TrainJob) if f.metadata.get("key", True)}
    assert key_fields == set(CHANGES), "a new TrainJob field needs a CHANGES entry (or key=False with a reason)"
    for f in dataclasses.fields(TrainJob):
        if not f.metadata.get("key", True):
            assert f.metadata["why"], f"{f.name}: a field out of the key says why"


@pytest.mark.parametrize("name", sorted(CHANGES))
def test_changing_any_key_field_changes_the_key(name):
    assert _job(**{name: CHANGES[name]}).key != _job().key


def test_bookkeeping_fields_leave_the_key_alone():
    assert _job(out="/elsewhere", tag="t2", stage="controls", reuse_tag="seed100", progress=True, trainer="constrained",
                labels=(("course", "arc"),)).key == _job().key


def test_the_key_is_the_records_of_before():
    """Cells recorded before TrainJob existed keep their keys (so a run resumes, nothing retrains)."""
    ddpg, env = DDPGConfig(), EnvConfig()
    old = config_hash({"reward": "learned", "scale": 1.0, "ddpg": to_dict(ddpg), "env": to_dict(env), "seed": 100,
                       "patience": 0, "threshold_g": 0.3, "measure": "physical", "model": "abc", "numerics": numerics.apply()})
    assert _job(ddpg=ddpg, env=env).key == old


def test_a_cell_needs_a_folder_and_a_tag():
    with pytest.raises(ValueError, match="output folder and a tag"):
        _job(tag="")


def _fake_run(tmp_path):
    run = tmp_path / "run"
    (run / "irl").mkdir(parents=True)
    for suffix, data in ((".json", b"{}"), (".safetensors", b"weights")):  # model_digest reads the bytes only
        (run / "irl" / f"reward_model{suffix}").write_bytes(data)
    return run


def test_shaped_controls_transfer_and_robustness_build_the_same_cell(tmp_path, monkeypatch):
    """The learned reward, plain trainer, seed 100 on the run's own course: one key from each
    place that trains it, so each finds the one already trained."""
    from comfort_irl.experiments import transfer
    from comfort_irl.pipeline import grid as robustness
    from comfort_irl.pipeline import controls

    run = _fake_run(tmp_path)
    scales = {r: {"scale": s, "rms": 1.0} for r, s in (("learned", 1.0), ("kai", 0.5))}
    for mod in (controls, transfer, robustness):
        monkeypatch.setattr(mod, "scales_for_run", lambda *a, **k: scales)
    shaped, env = ShapedConfig(seeds=(100,)), EnvConfig()
    comfort = ComfortConfig(threshold_g=0.25, measure="proxy")  # every place judges by the criterion it is handed
    ctrl_cfg = ControlsConfig(seeds=(100,), rewards=("learned", "kai"), trainers=("plain",))
    a = shaped_jobs(run, shaped, env, progress=False, comfort=comfort)[0]
    b = next(j for j in controls_jobs(run, ctrl_cfg, shaped, env, None, comfort=comfort)[0] if j.reward == "learned")
    c = next(j for j in transfer._jobs(run, ["zcourse"], env, shaped, comfort, (100,), "kai", 0.5, False, "plain")[0]
             if j.reward == "learned")
    d = next(j for j in robustness.robustness_jobs(run, shaped, ctrl_cfg, env, (shaped.plain_action_scale,), "kai", False,
                                                   comfort=comfort)[0]
             if j.reward == "learned")
    assert a.key == b.key == c.key
    # the grid trains the whole budget once for both stops: the shaped cell with the whole-budget stop
    whole = shaped_jobs(run, dataclasses.replace(shaped, stop_patience=-1), env, progress=False, comfort=comfort)[0]
    assert d.key == whole.key != a.key and d.patience == -1
    assert (a.threshold_g, a.measure) == (d.threshold_g, d.measure) == (0.25, "proxy")
    assert (a.tag, b.tag, c.tag) == ("seed100", "learned_plain_seed100", "zcourse_learned_plain_seed100")
    assert b.reuse_tag == "seed100" and c.reuse_tag == "seed100"
    assert a.ddpg == trainer_config("plain", shaped.ddpg, shaped.plain_action_scale)
    # the control, through the same door: its scale and no model file
    k = next(j for j in controls_jobs(run, ctrl_cfg, shaped, env, None, comfort=comfort)[0] if j.reward == "kai")
    assert k.scale == 0.5 and k.model_digest is None and k.key != b.key


def test_progress_counts_cells_and_estimates_the_time_left():
    """One cell was already done (reused); the next takes 10 s of this call, so the two left take
    about 20 s more at that pace; the last line has no estimate."""
    from comfort_irl.jobs.cells import CellProgress, _duration

    now = [100.0]
    lines: list[str] = []
    p = CellProgress(total=4, done=1, stage="controls", bar=False, clock=lambda: now[0])
    assert p.left_s() is None
    now[0] = 110.0
    p.finished("[controls] a", lines.append)
    assert lines[-1] == "[controls] a [2/4 cells, about 20 s left]"
    now[0] = 130.0
    p.finished("[controls] b", lines.append)
    assert lines[-1] == "[controls] b [3/4 cells, about 15 s left]"  # 30 s for 2 cells: 15 s per cell
    p.finished("[controls] c", lines.append)
    assert lines[-1] == "[controls] c [4/4 cells]"
    assert (_duration(59), _duration(61), _duration(3725)) == ("59 s", "1 min 01 s", "1 h 02 min")


def test_run_jobs_logs_each_cell_with_the_count(tmp_path):
    from comfort_irl.io import write_json
    from comfort_irl.jobs.cells import run_jobs

    jobs = [_job(tag=f"c{i}", seed=i, out=str(tmp_path), stage="t") for i in (1, 2, 3)]
    m = {"success": True, "max_lat_acc_g": 0.1, "max_lat_acc_proxy_g": 0.01, "selected_env_steps": 10, "train_wall_s": 1.0}
    write_json(jobs[0].record, {"cell_key": jobs[0].key, "metrics": m})  # finished before: reused, not counted again
    lines: list[str] = []
    done = run_jobs(jobs, _fake_cell, 1, log=lines.append)
    assert sorted(done) == ["c1", "c2", "c3"] and len(lines) == 2
    assert lines[0].startswith("[t] c2: finished=True") and "[2/3 cells, about" in lines[0]
    assert lines[1].endswith("[3/3 cells]")


def _fake_cell(job):
    from comfort_irl.io import write_json

    m = {"seed": job.seed, "success": True, "max_lat_acc_g": 0.1, "max_lat_acc_proxy_g": 0.01, "selected_env_steps": 10,
         "train_wall_s": 1.0}
    write_json(job.record, {"cell_key": job.key, "metrics": m})
    return m
