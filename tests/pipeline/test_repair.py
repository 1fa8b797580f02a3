"""A corrupted manifest.json or config.json (issue 23, item 5): one line naming the file and what
is wrong, and `comfort-irl repair --run RUN` goes on without losing the finished stages.

The finished run is built cheaply: the real stages' configurations and keys (pipeline_stages of
the quick profile) with run functions that write a small file each; afterwards every real stage
function is replaced by one that fails, so a command that re-ran anything would fail."""

import json
import shutil
from pathlib import Path

import pytest

from comfort_irl.pipeline import stages as stages_mod
from comfort_irl.cli import main
from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
from comfort_irl.jobs.manifest import Stage, run_stages
from comfort_irl.pipeline.stages import STAGE_NAMES, pipeline_stages


def _writer(name):
    def run(run_dir: Path):
        (run_dir / f"{name}.out").write_text(name)
        return [f"{name}.out"], {"stage": name}

    return run


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("finished") / "run"
    cfg = load_pipeline_config("quick")
    save_run_config(run, cfg)
    fake = [Stage(s.name, s.config, _writer(s.name), s.depends) for s in pipeline_stages(cfg, progress=False, run_dir=run)]
    run_stages(run, fake, log=lambda line: None)
    return run


@pytest.fixture
def run(finished_run, tmp_path, monkeypatch):
    run = tmp_path / "run"
    shutil.copytree(finished_run, run)

    def never(*args, **kwargs):
        raise AssertionError("a finished stage ran again")

    for name in STAGE_NAMES:
        monkeypatch.setitem(stages_mod.STAGE_FUNCTIONS, name, never)
    return run


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("comfort-irl: error: "), err
    return err[0]


def _assert_nothing_reruns(run: Path, capsys) -> None:
    assert main(["analyse", "--run", str(run), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert json.loads(out[out.index("{"):])["analyse"]["skipped"] is True
    # and the whole chain: reproduce skips all six stages
    assert main(["reproduce", "--profile", "quick", "--out", str(run), "--no-progress"]) == 0
    capsys.readouterr()
    assert json.loads((run / "timings.json").read_text())["skipped"] == list(STAGE_NAMES)


def _repair(run: Path, capsys) -> dict:
    assert main(["repair", "--run", str(run)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["stages"] == {n: "complete: kept (the next command skips it)" for n in STAGE_NAMES}
    return report


MANIFEST_DAMAGE = [
    ("{not json", "manifest.json: corrupt JSON (Expecting property name enclosed in double quotes: line 1 column 2 (char 1))"),
    ("[]", "manifest.json: expected a JSON object with keys 'version' and 'stages', got list"),
    ('{"version": 1, "stages": {"irl": {"status": "complete", "key": 5}}}', "manifest.json: stages.irl.key = 5: expected str"),
    ('{"version": 1, "stages": {"irl": {"status": "done"}}}',
     "manifest.json: stages.irl.status = 'done': expected one of ['running', 'complete', 'failed']"),
]


@pytest.mark.parametrize("text, what", MANIFEST_DAMAGE, ids=["json", "not-object", "field-type", "status"])
def test_a_corrupt_manifest_is_one_line_and_repair_keeps_the_finished_stages(run, capsys, text, what):
    (run / "manifest.json").write_text(text)
    assert main(["analyse", "--run", str(run), "--no-progress"]) == 2
    line = _error_line(capsys)
    assert what in line, line
    assert f"; `comfort-irl repair --run {run}` restores its last good copy (manifest.json.bak, saved " in line, line
    report = _repair(run, capsys)
    assert report["manifest"].startswith(what.removeprefix("manifest.json: ") + ": restored from manifest.json.bak")
    assert (run / "manifest.json.corrupt").read_text() == text  # kept to look at
    _assert_nothing_reruns(run, capsys)


def _config_damage(run: Path) -> dict[str, tuple[str, str]]:
    good = json.loads((run / "config.json").read_text())
    return {
        "json": ("{bad", "config.json: corrupt JSON (Expecting property name enclosed in double quotes: line 1 column 2 (char 1))"),
        "not-object": ('"x"', "config.json: expected a JSON object of configuration sections (env, experts, ...), got str"),
        "section": (json.dumps({**good, "experts": 3}), "config.json: experts = 3: expected an object (the [experts] section)"),
        "field-type": (json.dumps({**good, "experts": {**good["experts"], "k": "ten"}}),
                       "config.json.experts.k: expected an integer, got 'ten'"),
        "unknown": (json.dumps({**good, "nosuch": {}}), "config.json: unknown key(s) ['nosuch'] for PipelineConfig"),
    }


@pytest.mark.parametrize("damage", ["json", "not-object", "section", "field-type", "unknown"])
def test_a_corrupt_config_is_one_line_and_repair_keeps_the_finished_stages(run, capsys, damage):
    text, what = _config_damage(run)[damage]
    (run / "config.json").write_text(text)
    assert main(["irl", "--run", str(run), "--no-progress"]) == 2
    line = _error_line(capsys)
    assert what in line and f"; `comfort-irl repair --run {run}` restores its last good copy (config.json.bak)" in line, line
    report = _repair(run, capsys)
    assert report["config"].endswith("restored from config.json.bak (the damaged file kept as config.json.corrupt)")
    _assert_nothing_reruns(run, capsys)


def test_a_config_without_backup_is_rebuilt_from_the_manifest(run, capsys):
    """A run written before backups existed: config.json comes back from the stage configurations."""
    (run / "config.json.bak").unlink()
    (run / "config.json").write_text("{bad")
    assert main(["analyse", "--run", str(run), "--no-progress"]) == 2
    assert "rebuilds it from the stage configurations recorded in manifest.json" in _error_line(capsys)
    report = _repair(run, capsys)
    assert report["config"].startswith("corrupt JSON") and "rebuilt from the stage configurations in manifest.json" in report["config"]
    assert "left at the paper defaults" not in report["config"]  # every section was recorded by a finished stage
    _assert_nothing_reruns(run, capsys)


def test_no_good_copy_is_one_line_saying_so(run, capsys):
    (run / "manifest.json").write_text("{bad")
    (run / "manifest.json.bak").write_text("[]")
    assert main(["analyse", "--run", str(run), "--no-progress"]) == 2
    assert ("no good copy manifest.json.bak to restore (it is damaged too (expected a JSON object with keys 'version' and "
            "'stages', got list)): move manifest.json away to start afresh") in _error_line(capsys)
    assert main(["repair", "--run", str(run)]) == 2
    assert "its backup manifest.json.bak: expected a JSON object" in _error_line(capsys)
    assert (run / "manifest.json").read_text() == "{bad"  # repair changed nothing it could not restore


def test_a_search_without_noisy_runs_is_rebuilt_as_one(tmp_path):
    """experts.noisy_runs = 0 (the search before the setting) is left out of the experts' stage key,
    so the manifest records no noisy_runs: a config.json rebuilt from it is that search again (0,
    not the default), with the same stage keys, and nothing reruns."""
    from comfort_irl.jobs.manifest import stage_key
    from comfort_irl.pipeline.repair import config_from_manifest

    run = tmp_path / "run"
    cfg = load_pipeline_config("quick", overrides=["experts.noisy_runs=0"])
    save_run_config(run, cfg)
    stages = pipeline_stages(cfg, progress=False, run_dir=run)
    assert "noisy_runs" not in stages[0].config["experts"] and "expert_noise" not in stages[0].config
    run_stages(run, [Stage(s.name, s.config, _writer(s.name), s.depends) for s in stages], log=lambda line: None)
    rebuilt, _ = config_from_manifest(run)
    assert rebuilt.experts.noisy_runs == 0
    assert [stage_key(s.config, []) for s in pipeline_stages(rebuilt, progress=False)] == \
        [stage_key(s.config, []) for s in pipeline_stages(cfg, progress=False)]
