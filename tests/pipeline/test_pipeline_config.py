"""experts.env is derived from env: equal copies load, explicit overrides are refused by name."""

import dataclasses
import json

import pytest

from comfort_irl.config import ConfigError
from comfort_irl.pipeline.config import (ComfortConfig, PipelineConfig, key_data, load_pipeline_config, load_run_config,
                                         save_run_config)
from comfort_irl.pipeline.experts import ExpertSearchConfig
from comfort_irl.sim.env import EnvConfig


def test_override_of_experts_env_is_an_error_naming_the_key():
    with pytest.raises(ConfigError, match=r"\+ --set: experts\.env\.track = 'straight' differs from env\.track = "
                                          r"'zcourse'\. experts\.env is derived .* set env\.track instead"):
        load_pipeline_config("quick", overrides=["experts.env.track=straight"])
    with pytest.raises(ConfigError, match=r"experts\.env\.max_episode_steps = 10 differs.*set env\.max_episode_steps instead"):
        load_pipeline_config("quick", overrides=["experts.env.max_episode_steps=10"])


def test_experts_env_in_a_toml_file_is_checked_against_its_env(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('[env]\ntrack = "arc"\n[experts.env]\ntrack = "zcourse"\n')
    with pytest.raises(ConfigError, match=r"mine\.toml: experts\.env\.track = 'zcourse' differs from env\.track = 'arc'"):
        load_pipeline_config("quick", config_file=f)
    f.write_text('[env]\ntrack = "arc"\n[experts.env]\ntrack = "arc"\n')  # the same task twice: accepted
    cfg = load_pipeline_config("quick", config_file=f)
    assert cfg.env.track == cfg.experts.env.track == "arc"


def test_env_overrides_reach_the_expert_search():
    cfg = load_pipeline_config("quick", overrides=["env.track=straight", "experts.env.track=straight"])
    assert cfg.env.track == cfg.experts.env.track == "straight"


def test_saved_config_with_the_derived_copy_loads(tmp_path):
    cfg = load_pipeline_config("quick", overrides=["env.track=straight", "env.target_speed_kmh=60"])
    path = save_run_config(tmp_path, cfg)
    saved = json.loads(path.read_text())
    assert saved["experts"]["env"] == saved["env"] and saved["env"]["track"] == "straight"
    assert load_run_config(tmp_path) == cfg
    saved["experts"]["env"]["target_speed_kmh"] = 70.0  # an edit of the copy alone is refused
    path.write_text(json.dumps(saved))
    with pytest.raises(ConfigError, match=r"config\.json: experts\.env\.target_speed_kmh = 70\.0 differs from "
                                          r"env\.target_speed_kmh = 60\.0.*set env\.target_speed_kmh instead"):
        load_run_config(tmp_path)


def test_direct_construction_fills_or_refuses_experts_env():
    straight = EnvConfig(track="straight")
    assert PipelineConfig(env=straight).experts.env == straight  # left at its default: derived
    assert PipelineConfig(env=straight, experts=ExpertSearchConfig(env=straight)).experts.env == straight
    with pytest.raises(ConfigError, match=r"PipelineConfig: experts\.env\.track = 'straight' differs from env\.track = 'zcourse'"):
        PipelineConfig(experts=ExpertSearchConfig(env=straight))
    with pytest.raises(ConfigError, match="set env.track instead"):
        dataclasses.replace(PipelineConfig(), experts=ExpertSearchConfig(env=straight))


def test_an_env_override_on_an_existing_run_is_not_an_experts_env_clash(tmp_path):
    """--run RUN --set env.KEY=... changes the task for every stage (the old experts.env copy is derived)."""
    import argparse

    from comfort_irl.cli.options import resolve
    from comfort_irl.pipeline.config import load_pipeline_config, save_run_config

    save_run_config(tmp_path, load_pipeline_config("quick"))
    args = argparse.Namespace(profile=None, config_file=None, overrides=["env.target_speed_kmh=70"], simulator=None)
    cfg = resolve(args, tmp_path)
    assert cfg.env.target_speed_kmh == 70.0 and cfg.experts.env == cfg.env


def test_the_comfort_criterion_lives_in_comfort_only():
    """No stage section holds a copy of [comfort]: the stages are handed cfg.comfort."""
    from comfort_irl.pipeline.config import DERIVED_COMFORT
    from comfort_irl.rollout.comfort import ComfortConfig as Defined

    cfg = load_pipeline_config("paper", overrides=["comfort.threshold_g=0.2", "comfort.measure=proxy"])
    assert (cfg.comfort.threshold_g, cfg.comfort.measure) == (0.2, "proxy")
    for section, keys in DERIVED_COMFORT.items():
        assert not set(keys) & {f.name for f in dataclasses.fields(getattr(cfg, section))}, section
    assert ComfortConfig is Defined and ComfortConfig().threshold_g == 0.3  # the paper's, its one default


def test_setting_a_stage_copy_of_the_threshold_is_an_error_naming_it():
    """As a user tried it: experts and shaped set to 0.2 ran while generate kept 0.3."""
    with pytest.raises(ConfigError, match=r"experts\.threshold_g = 0\.2 differs from comfort\.threshold_g = 0\.3\. "
                                          r".*set comfort\.threshold_g instead"):
        load_pipeline_config("paper", overrides=["experts.threshold_g=0.2", "shaped.comfort_threshold_g=0.2"])
    # even when the copy equals the stage's default, it is checked against [comfort]
    with pytest.raises(ConfigError, match=r"generate\.comfort_threshold_g = 0\.3 differs from comfort\.threshold_g = 0\.2"):
        load_pipeline_config("paper", overrides=["comfort.threshold_g=0.2", "generate.comfort_threshold_g=0.3"])
    with pytest.raises(ConfigError, match=r"shaped\.measure = 'proxy' differs from comfort\.measure = 'physical'"):
        load_pipeline_config("paper", overrides=["shaped.measure=proxy"])
    with pytest.raises(ConfigError, match=r"comfort\.threshold_g = -1\.0: expected a positive number"):
        load_pipeline_config("paper", overrides=["comfort.threshold_g=-1.0"])
    # a copy equal to [comfort] (as in an older config.json) is accepted, and dropped
    assert load_pipeline_config("paper", overrides=["comfort.threshold_g=0.2", "experts.threshold_g=0.2"]) == \
        load_pipeline_config("paper", overrides=["comfort.threshold_g=0.2"])


def test_an_older_config_json_with_the_stage_copies_still_loads(tmp_path):
    """RUN/config.json of a run made when the stages held copies of [comfort]: equal copies are
    dropped (the run resumes), a differing one is refused in one line naming it."""
    cfg = load_pipeline_config("quick", overrides=["comfort.threshold_g=0.25", "comfort.measure=proxy"])
    old = key_data(cfg)  # to_dict(cfg) with the copies where the stage configurations held them
    assert old["shaped"]["comfort_threshold_g"] == 0.25 and old["generate"]["comfort_measure"] == "proxy"
    (tmp_path / "config.json").write_text(json.dumps(old))
    assert load_run_config(tmp_path) == cfg
    old["generate"]["comfort_threshold_g"] = 0.3
    (tmp_path / "config.json").write_text(json.dumps(old))
    with pytest.raises(ConfigError) as err:
        load_run_config(tmp_path)
    assert "generate.comfort_threshold_g = 0.3 differs from comfort.threshold_g = 0.25" in str(err.value)
    assert "set comfort.threshold_g instead" in str(err.value) and "\n" not in str(err.value)


def test_a_config_json_written_before_noisy_runs_is_the_search_without_them(tmp_path):
    """experts.noisy_runs came after runs had been made: a config.json whose experts section has no
    noisy_runs is such a run (0: the noise-free acceptance alone), not the new default, so it keeps
    its stage keys and resumes; a saved config with the default round-trips."""
    from comfort_irl.config import to_dict

    cfg = load_pipeline_config("paper")
    assert cfg.experts.noisy_runs == 30
    old = to_dict(cfg)
    del old["experts"]["noisy_runs"]
    (tmp_path / "config.json").write_text(json.dumps(old))
    loaded = load_run_config(tmp_path)
    assert loaded.experts.noisy_runs == 0 and loaded == load_pipeline_config("paper", overrides=["experts.noisy_runs=0"])
    assert "noisy_runs" not in key_data(loaded)["experts"] and key_data(cfg)["experts"]["noisy_runs"] == 30
    save_run_config(tmp_path, cfg)
    assert load_run_config(tmp_path) == cfg


def test_saved_config_with_a_changed_threshold_round_trips(tmp_path):
    cfg = load_pipeline_config("quick", overrides=["comfort.threshold_g=0.25"])
    save_run_config(tmp_path, cfg)
    saved = json.loads((tmp_path / "config.json").read_text())
    assert saved["comfort"]["threshold_g"] == 0.25 and "comfort_threshold_g" not in saved["generate"]
    assert load_run_config(tmp_path) == cfg
