"""The whole pipeline's configuration: one typed section per stage, loaded from a profile.

Resolution order (later wins): the dataclass defaults (the paper's settings), the profile file
``pipeline/profiles/PROFILE.toml`` (``paper`` or ``quick``, or a path), an optional user TOML
file, then ``--set section.key=value`` overrides. Unknown keys anywhere are errors that name
the file and the key. The resolved configuration is written to ``RUN/config.json`` so later
stage commands (``--run RUN``) read exactly what the first one used.

The comfort criterion is ``[comfort]`` alone (``ComfortConfig``, defined in ``rollout.comfort``):
each stage is handed ``cfg.comfort``. The stage sections once held copies of it; an older file's
copies are dropped when they equal ``[comfort]`` and refused when they differ, and ``key_data``
puts them back into what is hashed, so runs made then keep their keys.
"""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path
from typing import Any, Literal, Mapping, Sequence

from .. import numerics
from ..config import ConfigError, apply_overrides, field, from_dict, load_toml, parse_overrides, to_dict
from ..data.generate import COMFORT_COPIES as GENERATE_COPIES, GenerateConfig
from ..io import ArtifactError, read_json, write_json
from ..irl.trainer import IRLConfig
from ..rollout.comfort import ComfortConfig  # re-exported: [comfort] is defined where comfort is judged
from ..sim.env import EnvConfig
from .controls import ControlsConfig
from .grid import GridConfig
from .experts import COMFORT_COPIES as EXPERTS_COPIES, NOISY_RUNS_BEFORE, ExpertSearchConfig, saved_section
from .rewards import REWARDS
from .shaped import COMFORT_COPIES as SHAPED_COPIES, ShapedConfig

__all__ = ["pipeline_config_from_data", "PipelineConfig", "AnalysisConfig", "ComfortConfig", "NumericsConfig", "check_numerics", "COMFORT_COPIES", "DERIVED_COMFORT", "key_data", "load_pipeline_config", "save_run_config", "load_run_config", "read_run_config", "PROFILES"]

PROFILES = ("paper", "quick", "history")


@dataclasses.dataclass(frozen=True)
class AnalysisConfig:
    """Stage 5: classifier and gradient analyses and the report."""

    holdout_fraction: float = field(0.2, "share of each class's episodes held out for the classifier's held-out confusion matrix when the IRL split is unknown")
    seed: int = field(0, "seed of that split")
    compare_run: str = field("", "another finished run (e.g. the paper profile's beside the history profile's): the "
                                 "report's first table puts its learned reward and controls beside this run's")
    map_control: str = field("kai", "the control the course map (figures/course_map.png, on the report's first screen) "
                                    "draws beside the learned reward, per trainer: one of the controls' rewards; kai, the "
                                    "experts' hand reward, by default")

    def __post_init__(self) -> None:
        if not 0 < self.holdout_fraction < 1:
            raise ValueError(f"analysis.holdout_fraction must be in (0, 1), got {self.holdout_fraction}")
        if self.map_control not in REWARDS or self.map_control == "learned":
            raise ValueError(f"analysis.map_control = {self.map_control!r}: expected a control, one of "
                             f"{[r for r in REWARDS if r != 'learned']}")


@dataclasses.dataclass(frozen=True)
class NumericsConfig:
    """The numerical libraries' code paths a run uses (``comfort_irl.numerics``); in every stage's key."""

    mode: Literal["portable", "native"] = field(
        "portable", "portable: MKL, OpenBLAS, NumPy, torch and Numba on their AVX2 paths, so a seed gives the same "
                    "bits on any x86-64-v3 CPU; native: each library's own choice for this CPU. "
                    "Default: $COMFORT_IRL_NUMERICS, else portable")

    def __post_init__(self) -> None:
        if self.mode not in numerics.MODES:
            raise ConfigError(f"numerics.mode = {self.mode!r}: expected one of {' | '.join(numerics.MODES)}")


def check_numerics(cfg: "PipelineConfig", source: str) -> None:
    """Refuse to run ``cfg`` in a process whose libraries were pinned for another mode (they
    read their settings when they load, so the mode is chosen before Python starts)."""
    have = numerics.apply()
    if cfg.numerics.mode != have:
        raise ConfigError(f"{source}: numerics.mode = {cfg.numerics.mode!r}, but this process runs {have!r} numerics "
                          f"(chosen when comfort_irl was imported): start it with "
                          f"{numerics.ENV_VAR}={cfg.numerics.mode}")


# The stage sections that held a copy of [comfort] until it was passed down, and where (each
# stage module says so for its own). A profile, file, --set or older config.json may still name
# a copy (section -> {field: comfort field}): equal to [comfort] it is dropped, else refused.
COMFORT_COPIES = {"experts": EXPERTS_COPIES, "generate": GENERATE_COPIES, "shaped": SHAPED_COPIES}
DERIVED_COMFORT: dict[str, dict[str, str]] = {section: dict(c.names) for section, c in COMFORT_COPIES.items()}


def _derived_error(section: str, key: str, value: Any, comfort_key: str, comfort_value: Any, source: str) -> ConfigError:
    return ConfigError(f"{source}: {section}.{key} = {value!r} differs from comfort.{comfort_key} = {comfort_value!r}. "
                       f"{section}.{key} is no setting of its own (every stage applies the one comfort criterion, "
                       f"[comfort]): set comfort.{comfort_key} instead")


@dataclasses.dataclass(frozen=True)
class PipelineConfig:
    """Every stage's configuration; the defaults are the paper profile."""

    profile: str = field("paper", "name of the profile this configuration came from")
    env: EnvConfig = field(factory=EnvConfig, help="the driving task (track, reward, speed, time steps)")
    comfort: ComfortConfig = field(factory=ComfortConfig, help="the comfort criterion every stage applies")
    experts: ExpertSearchConfig = field(factory=ExpertSearchConfig, help="stage 1: expert DDPG search")
    generate: GenerateConfig = field(factory=GenerateConfig, help="stage 2: expert and baseline trajectories")
    irl: IRLConfig = field(factory=IRLConfig, help="stage 3: LogReg-IRL")
    shaped: ShapedConfig = field(factory=ShapedConfig, help="stage 4: DDPG on the learned reward")
    controls: ControlsConfig = field(factory=ControlsConfig, help="controls: other rewards and a plain trainer, same seeds and stop")
    grid: GridConfig = field(factory=GridConfig, help="the 2 x 2 grid (actor bound x stop) of the learned reward and every "
                                                      "control on the controls' seeds")
    analysis: AnalysisConfig = field(factory=AnalysisConfig, help="stage 5: analyses and report")
    numerics: NumericsConfig = field(factory=NumericsConfig, help="numerical code paths: portable (same bits on any x86-64-v3 CPU) or native")

    def __post_init__(self) -> None:
        # One driving task for every stage: experts.env is derived from env. Left at its default
        # it is filled in; set to anything else that is not env it is an override, refused.
        if self.experts.env != self.env:
            if self.experts.env != EnvConfig():
                _refuse_derived_env(self.experts.env, self.env, "PipelineConfig")
            object.__setattr__(self, "experts", dataclasses.replace(self.experts, env=self.env))


def key_data(cfg: PipelineConfig) -> dict[str, Any]:
    """``to_dict(cfg)`` with each stage section's former copy of [comfort] put back in its place
    (``COMFORT_COPIES``): the keys of runs made when each stage held a copy of [comfort]. What is
    hashed from the configuration (stage keys, results.json's config_hash) is hashed from this,
    so a run made then hashes the same for the same settings and resumes without retraining.
    Likewise experts.noisy_runs at 0, the search before it, is left out (``experts.search_key``)."""
    data = to_dict(cfg)
    for section, copies in COMFORT_COPIES.items():
        data[section] = copies.insert(data[section], cfg.comfort)
    if cfg.experts.noisy_runs == NOISY_RUNS_BEFORE:
        data["experts"].pop("noisy_runs", None)
    return data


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
    """The task is configured once, in [env], and the comfort criterion once, in [comfort]. Keys
    given under experts.env (or a stage's former copy of a comfort field) must equal env's
    (comfort's), as in a saved config.json, which holds experts.env (and, before the criterion
    was passed down, the copies), and are then dropped; any that differs is a ``ConfigError``
    naming it."""
    data = _check_comfort_copies(data, source)
    data = _moved_plain_scale(data, source)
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


def _moved_plain_scale(data: dict[str, Any], source: str) -> dict[str, Any]:
    """controls.plain_action_scale moved to shaped.plain_action_scale (the shaped stage trains on
    the plain trainer by default): an older file's value is carried over; two that differ are refused."""
    controls = data.get("controls")
    if not (isinstance(controls, Mapping) and "plain_action_scale" in controls):
        return data
    value = controls["plain_action_scale"]
    shaped = dict(data.get("shaped") or {}) if isinstance(data.get("shaped", {}), Mapping) else data.get("shaped")
    if not isinstance(shaped, dict):
        return data  # from_dict reports [shaped] itself
    if shaped.get("plain_action_scale", value) != value:
        raise ConfigError(f"{source}: controls.plain_action_scale = {value!r} and shaped.plain_action_scale = "
                          f"{shaped['plain_action_scale']!r}: the setting is shaped.plain_action_scale now; give it once")
    shaped["plain_action_scale"] = value
    return dict(data, controls={k: v for k, v in controls.items() if k != "plain_action_scale"}, shaped=shaped)


def _check_comfort_copies(data: dict[str, Any], source: str) -> dict[str, Any]:
    """``data`` without the stage sections' former copies of [comfort] (``DERIVED_COMFORT``: an
    older config.json has them), each checked to equal [comfort] first."""
    given = data.get("comfort", {})
    if not isinstance(given, Mapping):
        return data  # from_dict reports [comfort] itself
    comfort = from_dict(ComfortConfig, apply_overrides(to_dict(ComfortConfig()), given), source=f"{source}.comfort")
    out = dict(data)
    for section, keys in DERIVED_COMFORT.items():
        table = data.get(section)
        if not (isinstance(table, Mapping) and any(k in table for k in keys)):
            continue
        for key, ckey in keys.items():
            if key in table and table[key] != getattr(comfort, ckey):
                raise _derived_error(section, key, table[key], ckey, getattr(comfort, ckey), source)
        out[section] = {k: v for k, v in table.items() if k not in keys}
    return out


def load_pipeline_config(profile: str = "paper", *, config_file: str | Path | None = None, overrides: Sequence[str] = (),
                         simulator: str | None = None) -> PipelineConfig:
    """Resolve a profile, an optional user file and ``section.key=value`` overrides."""
    data, source = _profile_data(profile)
    data.setdefault("profile", profile if profile in PROFILES else Path(profile).stem)
    if numerics.requested_mode() is not None:  # $COMFORT_IRL_NUMERICS: a new run's default, below a file or --set
        data = apply_overrides(data, {"numerics": {"mode": data.get("numerics", {}).get("mode", numerics.requested_mode())}})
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
    """RUN/config.json, after RUN/config.json.bak with the same content (``comfort-irl repair``
    restores a damaged config.json from it)."""
    data = to_dict(cfg)
    write_json(Path(run_dir) / "config.json.bak", data)
    return write_json(Path(run_dir) / "config.json", data)


def read_run_config(path: str | Path) -> PipelineConfig:
    """The configuration in ``path`` (a config.json or its backup); an error naming the file and
    what is wrong (corrupt JSON at line/column, not an object, a bad or unknown field)."""
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, dict):
        raise ArtifactError(f"{path}: expected a JSON object of configuration sections (env, experts, ...), "
                            f"got {type(data).__name__}")
    for name, section in data.items():
        if name in _SECTIONS and not isinstance(section, dict):
            raise ConfigError(f"{path}: {name} = {section!r:.60}: expected an object (the [{name}] section)")
    if "experts" in data:  # written before experts.noisy_runs: that search, not the new default
        data["experts"] = saved_section(data["experts"])
    return from_dict(PipelineConfig, _check_sections(data, str(path)), source=str(path))


_SECTIONS = {f.name for f in dataclasses.fields(PipelineConfig) if f.name != "profile"}


def load_run_config(run_dir: str | Path) -> PipelineConfig:
    """RUN/config.json; when it is damaged, the error line says how to go on (``repair``)."""
    path = Path(run_dir) / "config.json"
    try:
        return read_run_config(path)
    except (ArtifactError, ConfigError) as exc:
        if not path.exists():
            raise
        raise type(exc)(f"{exc}; {_config_hint(path)}") from exc


def _config_hint(path: Path) -> str:
    bak = path.with_name(path.name + ".bak")
    try:
        read_run_config(bak)
        return f"`comfort-irl repair --run {path.parent}` restores its last good copy ({bak.name}) and keeps the finished stages"
    except (ArtifactError, ConfigError):
        pass
    if (path.parent / "manifest.json").exists():
        return (f"`comfort-irl repair --run {path.parent}` rebuilds it from the stage configurations recorded in "
                "manifest.json and keeps the finished stages")
    return "no good copy to restore: start the run again with `comfort-irl train-experts --out RUN`"


def pipeline_config_from_data(data: dict[str, Any], source: str) -> PipelineConfig:
    """``PipelineConfig`` from plain data (a run's config.json plus overrides)."""
    return from_dict(PipelineConfig, _check_sections(dict(data), source), source=source)
