"""Repair a run (``comfort-irl repair --run RUN``): go on from a damaged manifest.json or config.json, keeping
the finished stages.

- ``manifest.json`` damaged (corrupt JSON, not a manifest, a field of the wrong type): restored
  from ``manifest.json.bak``, the copy every save writes first (``Manifest.save``).
- ``config.json`` damaged (the stage keys are computed from it): restored from
  ``config.json.bak`` (``save_run_config``); a run without one (written before backups existed)
  gets it rebuilt from the stage configurations the manifest recorded, sections no stage recorded
  left at the paper defaults (the report lists them).

The damaged file is kept beside as ``NAME.corrupt`` to look at; nothing else is touched. The
report then says, per stage, whether the next command skips it (complete: kept) or would run it
and why, as ``run_stages`` decides; a finished stage whose key the restored files do not give
back is named there, so a repair that would lose work is never silent.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ..config import ConfigError, to_dict
from ..io import ArtifactError, atomic_write_bytes
from ..jobs.manifest import MANIFEST_NAME, backup_path, load_manifest_data, stage_states

__all__ = ["run_repair", "config_from_manifest"]

CONFIG_NAME = "config.json"


def _what(exc: Exception, path: Path) -> str:
    return str(exc).removeprefix(f"{path}: ")


def _put_back(path: Path, good: Path) -> None:
    """``path`` := the bytes of ``good``; a damaged ``path`` is kept as ``path.corrupt``."""
    data = good.read_bytes()
    if path.exists():
        os.replace(path, path.with_name(path.name + ".corrupt"))
    atomic_write_bytes(path, data)


def _repair_manifest(run: Path) -> str:
    path, bak = run / MANIFEST_NAME, backup_path(run / MANIFEST_NAME)
    if not path.exists() and not bak.exists():
        return "none yet (no stage has run)"
    try:
        load_manifest_data(path)
        return "ok"
    except (ArtifactError, OSError) as exc:
        damage = _what(exc, path) if path.exists() else "missing"
    try:
        load_manifest_data(bak)
    except (ArtifactError, OSError) as exc:
        raise ArtifactError(f"{path}: {damage}; its backup {bak.name}: {_what(exc, bak) if bak.exists() else 'missing'}: "
                            f"nothing to restore; move {path.name} away to start afresh (finished stages then run again)") from None
    _put_back(path, bak)
    return f"{damage}: restored from {bak.name} (the damaged file kept as {path.name}.corrupt)"


def config_from_manifest(run: Path) -> tuple[Any, list[str]]:
    """(the PipelineConfig rebuilt from the stage configurations in RUN/manifest.json, the
    sections no stage recorded, left at the defaults)."""
    from .config import DERIVED_COMFORT, PipelineConfig, pipeline_config_from_data
    from .stages import STAGE_NAMES

    stages = load_manifest_data(run / MANIFEST_NAME)["stages"]
    data = to_dict(PipelineConfig())
    given: set[str] = set()
    # complete entries last, so that what a finished stage ran with wins
    order = sorted((n for n in STAGE_NAMES if isinstance((stages.get(n) or {}).get("config"), dict)),
                   key=lambda n: stages[n].get("status") == "complete")
    for name in order:
        for section, value in stages[name]["config"].items():
            if section in data and isinstance(value, dict):
                data[section] = value
                given.add(section)
    if not given:
        raise ArtifactError(f"{run / MANIFEST_NAME}: records no stage configuration to rebuild {CONFIG_NAME} from")
    # [comfort] is recorded through its former copies in the stages' sections (the stage keys
    # carry them under those names: config.key_data)
    for section, keys in DERIVED_COMFORT.items():
        if section in given and all(k in data[section] for k in keys):
            data["comfort"] = {ckey: data[section][key] for key, ckey in keys.items()}
            given.add("comfort")
            break
    if "experts" in given:  # a section recorded before experts.noisy_runs (or at 0, left out of the key): 0
        from .experts import saved_section

        data["experts"] = saved_section(data["experts"])
    data["profile"] = "rebuilt from manifest.json"
    cfg = pipeline_config_from_data(data, source=f"{run / MANIFEST_NAME} (stage configurations)")
    return cfg, sorted(set(data) - given - {"profile"})


def _repair_config(run: Path) -> str:
    from .config import read_run_config, save_run_config

    path, bak = run / CONFIG_NAME, backup_path(run / CONFIG_NAME)
    try:
        read_run_config(path)
        return "ok"
    except (ArtifactError, ConfigError, OSError) as exc:
        damage = _what(exc, path) if path.exists() else "missing"
    try:
        read_run_config(bak)
        _put_back(path, bak)
        return f"{damage}: restored from {bak.name} (the damaged file kept as {path.name}.corrupt)"
    except (ArtifactError, ConfigError, OSError):
        pass
    if not (run / MANIFEST_NAME).exists():
        raise ArtifactError(f"{path}: {damage}; no good backup ({bak.name}) and no manifest.json to rebuild it from: "
                            "start the run again with `comfort-irl train-experts --out RUN`")
    cfg, defaults = config_from_manifest(run)
    if path.exists():
        os.replace(path, path.with_name(path.name + ".corrupt"))
    save_run_config(run, cfg)
    left = f"; sections no stage recorded, left at the paper defaults: {', '.join(defaults)}" if defaults else ""
    return (f"{damage}: rebuilt from the stage configurations in {MANIFEST_NAME} (the damaged file kept as "
            f"{path.name}.corrupt){left}")


def run_repair(run_dir: str | Path) -> dict[str, Any]:
    """Repair what is damaged in ``run_dir`` (manifest first: the config may be rebuilt from it),
    then say per stage what the next command does: ``{"manifest", "config", "stages"}``."""
    from .config import read_run_config
    from .stages import pipeline_stages

    run = Path(run_dir)
    report: dict[str, Any] = {"manifest": _repair_manifest(run), "config": _repair_config(run)}
    cfg = read_run_config(run / CONFIG_NAME)
    states = stage_states(run, pipeline_stages(cfg, progress=False, run_dir=run))
    report["stages"] = {name: "complete: kept (the next command skips it)" if why is None else f"runs next: {why}"
                        for name, why in states.items()}
    return report

