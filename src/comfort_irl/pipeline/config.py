"""The whole pipeline's configuration: one typed section per stage, loaded from a profile.

Resolution order (later wins): the dataclass defaults (the paper's settings), the profile file
``pipeline/profiles/PROFILE.toml`` (``paper`` or ``quick``, or a path), an optional user TOML
file, then ``--set section.key=value`` overrides. Unknown keys anywhere are errors that name
the file and the key. The resolved configuration is written to ``RUN/config.json`` so later
stage commands (``--run RUN``) read exactly what the first one used.
"""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..agents.ddpg import DDPGConfig
from ..config import ConfigError, apply_overrides, field, from_dict, load_toml, parse_overrides, to_dict
from ..data.generate import GenerateConfig
from ..io import read_json, write_json
from ..irl.trainer import IRLConfig
from ..sim.env import EnvConfig
from .controls import ControlsConfig
from .experts import ExpertSearchConfig
from .shaped import ShapedConfig

__all__ = ["pipeline_config_from_data", "PipelineConfig", "AnalysisConfig", "load_pipeline_config", "save_run_config", "load_run_config", "PROFILES"]

PROFILES = ("paper", "quick")


@dataclasses.dataclass(frozen=True)
class AnalysisConfig:
    """Stage 5: classifier and gradient analyses and the report."""

    holdout_fraction: float = field(0.2, "share of each class's episodes held out for the classifier's held-out confusion matrix when the IRL split is unknown")
    seed: int = field(0, "seed of that split")

    def __post_init__(self) -> None:
        if not 0 < self.holdout_fraction < 1:
            raise ValueError(f"analysis.holdout_fraction must be in (0, 1), got {self.holdout_fraction}")


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
    """Every stage's configuration; the defaults are the paper profile."""

    profile: str = field("paper", "name of the profile this configuration came from")
    env: EnvConfig = field(factory=EnvConfig, help="the driving task (track, reward, speed, time steps)")
    experts: ExpertSearchConfig = field(factory=ExpertSearchConfig, help="stage 1: expert DDPG search")
    generate: GenerateConfig = field(factory=GenerateConfig, help="stage 2: expert and baseline trajectories")
    irl: IRLConfig = field(factory=IRLConfig, help="stage 3: LogReg-IRL")
    shaped: ShapedConfig = field(factory=ShapedConfig, help="stage 4: DDPG on the learned reward")
    controls: ControlsConfig = field(factory=ControlsConfig, help="controls: other rewards and a plain trainer, same seeds and stop")
    analysis: AnalysisConfig = field(factory=AnalysisConfig, help="stage 5: analyses and report")

    def __post_init__(self) -> None:
        # One driving task for every stage: experts.env is derived from env. Left at its default
        # it is filled in; set to anything else that is not env it is an override, refused.
        if self.experts.env != self.env:
            if self.experts.env != EnvConfig():
                _refuse_derived_env(self.experts.env, self.env, "PipelineConfig")
            object.__setattr__(self, "experts", dataclasses.replace(self.experts, env=self.env))


def _refuse_derived_env(experts_env: EnvConfig, env: EnvConfig, source: str, keys: Sequence[str] | None = None) -> None:
    """Raise ``ConfigError`` naming each experts.env.KEY (of ``keys``, default all) that differs from env.KEY."""
    names = keys if keys is not None else [f.name for f in dataclasses.fields(EnvConfig)]
    bad = [k for k in names if getattr(experts_env, k) != getattr(env, k)]
    if bad:
        diffs = "; ".join(f"experts.env.{k} = {getattr(experts_env, k)!r} differs from env.{k} = {getattr(env, k)!r}" for k in bad)
        raise ConfigError(f"{source}: {diffs}. experts.env is derived from env (one driving task for every stage) "
                          f"and cannot be set on its own: set {', '.join(f'env.{k}' for k in bad)} instead")


def _profile_data(profile: str) -> tuple[dict[str, Any], str]:
    if profile in PROFILES:
        ref = resources.files("comfort_irl.pipeline").joinpath("profiles", f"{profile}.toml")
        with resources.as_file(ref) as p:
            return load_toml(p), f"profile {profile} ({p})"
    path = Path(profile)
    if path.suffix == ".toml":
        return load_toml(path), str(path)
    raise ConfigError(f"profile {profile!r}: expected one of {list(PROFILES)} or a path to a .toml file")


def _check_sections(data: dict[str, Any], source: str) -> dict[str, Any]:
    """The task is configured once, in [env]. Keys given under experts.env must equal env's (as
    in a saved config.json, which holds the derived copy) and are then dropped; any that differs
    is a ``ConfigError`` naming it."""
    experts = data.get("experts")
    if not (isinstance(experts, Mapping) and "env" in experts):
        return data
    given, env_data = experts["env"], data.get("env", {})
    if not isinstance(given, Mapping):
        raise ConfigError(f"{source}.experts.env: expected a table like [env], got {given!r}")
    if isinstance(env_data, Mapping):  # anything else: from_dict reports env itself
        env = from_dict(EnvConfig, apply_overrides(to_dict(EnvConfig()), env_data), source=f"{source}.env")
        experts_env = from_dict(EnvConfig, apply_overrides(to_dict(env), given), source=f"{source}.experts.env")
        _refuse_derived_env(experts_env, env, source, keys=list(given))
    return dict(data, experts={k: v for k, v in experts.items() if k != "env"})


def load_pipeline_config(profile: str = "paper", *, config_file: str | Path | None = None, overrides: Sequence[str] = (),
                         simulator: str | None = None) -> PipelineConfig:
    """Resolve a profile, an optional user file and ``section.key=value`` overrides."""
    data, source = _profile_data(profile)
    data.setdefault("profile", profile if profile in PROFILES else Path(profile).stem)
    if config_file is not None:
        data = apply_overrides(data, load_toml(config_file))
        source += f" + {config_file}"
    if overrides:
        data = apply_overrides(data, parse_overrides(list(overrides)))
        source += " + --set"
    if simulator is not None:  # --simulator: every stage drives the task through env.simulator
        data = apply_overrides(data, {"env": {"simulator": simulator}})
    return from_dict(PipelineConfig, _check_sections(data, source), source=source)


def save_run_config(run_dir: str | Path, cfg: PipelineConfig) -> Path:
    return write_json(Path(run_dir) / "config.json", to_dict(cfg))


def load_run_config(run_dir: str | Path) -> PipelineConfig:
    path = Path(run_dir) / "config.json"
    return from_dict(PipelineConfig, _check_sections(read_json(path), str(path)), source=str(path))


def pipeline_config_from_data(data: dict[str, Any], source: str) -> PipelineConfig:
    """``PipelineConfig`` from plain data (a run's config.json plus overrides)."""
    return from_dict(PipelineConfig, _check_sections(dict(data), source), source=source)
