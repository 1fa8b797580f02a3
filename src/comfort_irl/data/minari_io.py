"""Expert and baseline trajectories as Minari datasets (Farama's offline-RL format).

Dataset ids name the course: ``comfort-irl/<track>/expert-v0`` and
``comfort-irl/<track>/baseline-v0`` (``<track>`` = ``EnvConfig.track``, a file path by its stem).
Layout of a run's datasets (``MINARI_DATASETS_PATH`` = ``RUN/datasets`` while writing)::

    RUN/datasets/comfort-irl/zcourse/expert-v0/data/main_data.hdf5    Minari (hdf5)
    RUN/datasets/comfort-irl/zcourse/expert-v0/data/metadata.json     Minari
    RUN/datasets/comfort-irl/zcourse/expert-v0/episodes.json          comfort-irl sidecar (below)
    RUN/datasets/comfort-irl/zcourse/baseline-v0/...                  the same for baseline

so ``MINARI_DATASETS_PATH=RUN/datasets python -c "import minari;
minari.load_dataset('comfort-irl/zcourse/expert-v0')"`` loads them. Runs written before the
course was part of the id hold ``comfort-irl/expert-v0`` (no ``<track>``); the loader reads those
too (``find_datasets``).

Each Minari episode is one ``Trajectory`` (T steps):

- ``observations`` (T+1, 31) float32: raw 31-sensor states s_0..s_T; s_T is the true final one.
- ``actions`` (T, 1) float32: steering *applied*, after noise and clipping.
- ``rewards`` (T,), ``terminations`` (T,), ``truncations`` (T,): as the env returned them.
- ``infos``: Minari's convention (as its ``DataCollector`` writes them): T+1 rows, row t
  belongs to observation t, row 0 to the reset. So a quantity measured *after* step t is in
  row t+1, and row 0 of those is NaN:

  ====================  ===========  ======================================================
  key                   shape        meaning
  ====================  ===========  ======================================================
  action_policy         (T+1, 1) f4  steering the policy chose in s_t, before noise; row T NaN
  dist_raced            (T+1,) f8    distRaced at s_t [m]; row 0 NaN
  lat_acc_g             (T+1,) f8    physical a_y at s_t [g]; row 0 NaN
  lat_acc_proxy_g       (T+1,) f8    proxy Δ speedY/Δt at s_t [g]; row 0 NaN
  label                 (T+1,) i8    η: +1 expert, −1 baseline (paper §III)
  model_index           (T+1,) i8    index of the expert model into episodes.json "models"
  noise_width           (T+1,) f8    steering-noise width w of this episode
  ====================  ===========  ======================================================

Minari keeps no per-episode metadata it returns on load (only the integer seed), so
``episodes.json`` beside the data holds, per episode id: model name, class, label, noise
width, distribution, process and correlation time (``noise_process``: white, hold or ou;
``noise_time_s``: T [s], null for white and for episodes written before there was a process:
those are white), seed, car index, success, steps, distance, max |a_y| (both measures)
and the trajectory's full ``meta``; plus the dataset's class and the list of models. It is
plain JSON (format tag ``comfort-irl/episodes-v1``).

Writing is all-or-nothing: both datasets are built in a staging folder inside
``RUN/datasets`` and swapped in at the end (the whole ``comfort-irl`` folder), so a crash leaves
the previous datasets (or none), never a half-written one, and a re-run replaces them cleanly;
a run therefore holds the datasets of one course.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
import warnings
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from ..io import write_json
from ..sim.observation import OBS_DIM
from ..rollout.schema import Trajectory

__all__ = [
    "NAMESPACE",
    "CLASSES",
    "course_name",
    "dataset_id",
    "LEGACY_DATASET_IDS",
    "find_datasets",
    "CLASS_LABELS",
    "EPISODES_SIDECAR",
    "SIDECAR_FORMAT",
    "minari_datasets_path",
    "trajectory_to_buffer",
    "write_datasets",
    "dataset_dir",
    "datasets_root",
]

NAMESPACE = "comfort-irl"
CLASSES = ("expert", "baseline")
# The ids of runs written before the course was part of them; read, never written.
LEGACY_DATASET_IDS: dict[str, str] = {cls: f"{NAMESPACE}/{cls}-v0" for cls in CLASSES}
_COURSE_RE = re.compile(r"[-_\w]+")  # one Minari namespace part
CLASS_LABELS: dict[str, int] = {"expert": 1, "baseline": -1}  # η of the paper
EPISODES_SIDECAR = "episodes.json"
SIDECAR_FORMAT = "comfort-irl/episodes-v1"
INFO_KEYS = ("action_policy", "dist_raced", "lat_acc_g", "lat_acc_proxy_g", "label", "model_index", "noise_width")


@contextlib.contextmanager
def minari_datasets_path(path: str | Path) -> Iterator[Path]:
    """Set ``MINARI_DATASETS_PATH`` to ``path`` for the block and restore it afterwards."""
    path = Path(path)
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path.resolve())
    try:
        yield path
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def datasets_root(run_dir: str | Path) -> Path:
    """``RUN/datasets``: the ``MINARI_DATASETS_PATH`` of a run."""
    return Path(run_dir) / "datasets"


def course_name(track: str | Path) -> str:
    """The ``<track>`` part of the dataset ids: a track name as is, a track file by its stem."""
    name = Path(str(track)).stem if (str(track).endswith(".toml") or len(Path(str(track)).parts) > 1) else str(track)
    if not _COURSE_RE.fullmatch(name):
        raise ValueError(f"track {str(track)!r}: the course name {name!r} in the dataset id must be letters, digits, '-' or '_'")
    return name


def dataset_id(cls: str, track: str | Path) -> str:
    """``comfort-irl/<track>/<cls>-v0``, the Minari id of one class's dataset on one course."""
    if cls not in CLASSES:
        raise ValueError(f"dataset class {cls!r} is not one of {list(CLASSES)}")
    return f"{NAMESPACE}/{course_name(track)}/{cls}-v0"


def dataset_dir(root: str | Path, cls: str, track: str | Path) -> Path:
    """Folder of one class's Minari dataset on ``track`` under a ``MINARI_DATASETS_PATH`` root."""
    return Path(root) / dataset_id(cls, track)


def find_datasets(root: str | Path) -> dict[str, tuple[str, Path]]:
    """``{class: (dataset id, folder)}`` of the datasets under ``root`` (a ``MINARI_DATASETS_PATH``):
    those of the one course in ``root/comfort-irl/<track>/``, else those with the older ids
    (``comfort-irl/expert-v0``). A class without a dataset is left out; datasets of more than
    one course raise ValueError naming them."""
    ns = Path(root) / NAMESPACE
    courses = sorted(p.name for p in ns.iterdir() if p.is_dir() and any((p / f"{c}-v0").is_dir() for c in CLASSES)) if ns.is_dir() else []
    if len(courses) > 1:
        raise ValueError(f"{ns}: datasets of several courses {courses}; expected those of one run's course")
    if courses:
        return {c: (dataset_id(c, courses[0]), ns / courses[0] / f"{c}-v0") for c in CLASSES if (ns / courses[0] / f"{c}-v0").is_dir()}
    return {c: (LEGACY_DATASET_IDS[c], Path(root) / LEGACY_DATASET_IDS[c]) for c in CLASSES
            if (Path(root) / LEGACY_DATASET_IDS[c]).is_dir()}


def _shift_after_step(x: np.ndarray) -> np.ndarray:
    """(T,) values measured after each step → (T+1,) rows aligned to observations, row 0 NaN."""
    return np.concatenate([[np.nan], np.asarray(x, dtype=np.float64)])


def trajectory_to_buffer(traj: Trajectory, episode_id: int, *, label: int, model_index: int):
    """One ``Trajectory`` as a Minari ``EpisodeBuffer`` with the infos of the module table."""
    from minari.data_collector import EpisodeBuffer

    T = traj.num_steps
    a_pol = np.full((T + 1, 1), np.nan, dtype=np.float32)
    a_pol[:T] = traj.actions_policy
    width = float(traj.meta.get("steer_noise", np.nan))
    seed = traj.meta.get("seed")
    infos = {
        "action_policy": a_pol,
        "dist_raced": _shift_after_step(traj.dist_raced),
        "lat_acc_g": _shift_after_step(traj.lat_acc_g),
        "lat_acc_proxy_g": _shift_after_step(traj.lat_acc_proxy_g),
        "label": np.full(T + 1, int(label), dtype=np.int64),
        "model_index": np.full(T + 1, int(model_index), dtype=np.int64),
        "noise_width": np.full(T + 1, width, dtype=np.float64),
    }
    return EpisodeBuffer(
        id=int(episode_id),
        seed=int(seed) if isinstance(seed, (int, np.integer)) else None,
        observations=np.asarray(traj.observations, dtype=np.float32),
        actions=np.asarray(traj.actions, dtype=np.float32),
        rewards=np.asarray(traj.rewards, dtype=np.float32),
        terminations=np.asarray(traj.terminated, dtype=bool),
        truncations=np.asarray(traj.truncated, dtype=bool),
        infos=infos,
    )


def _plain(v: Any) -> Any:
    if isinstance(v, Mapping):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return str(v)


def episode_record(traj: Trajectory, episode_id: int, cls: str, model: str, model_index: int) -> dict[str, Any]:
    """The sidecar entry of one episode (JSON-ready)."""
    return {
        "episode_id": int(episode_id),
        "model": model,
        "model_index": int(model_index),
        "class": cls,
        "label": CLASS_LABELS[cls],
        "noise_width": float(traj.meta.get("steer_noise", float("nan"))),
        "noise_distribution": traj.meta.get("noise_distribution"),
        "noise_process": traj.meta.get("noise_process", "white"),
        "noise_time_s": traj.meta.get("noise_time_s"),
        "seed": traj.meta.get("seed"),
        "car": traj.meta.get("car"),
        "steps": traj.num_steps,
        "success": bool(traj.success),
        "distance_m": traj.distance_m,
        "max_abs_lat_acc_g": traj.max_abs_lat_acc_g,
        "max_abs_lat_acc_proxy_g": traj.max_abs_lat_acc_proxy_g,
        "meta": _plain(traj.meta),
    }


def _spaces():
    import gymnasium as gym

    # Raw SCR-unit sensors are unbounded in the dataset's contract; steering is [-1, 1].
    obs = gym.spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float32)
    act = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
    return obs, act


def write_datasets(
    root: str | Path,
    episodes: Mapping[str, Sequence[tuple[Trajectory, str, int]]],
    *,
    track: str | Path,
    models: Sequence[str],
    description: str = "",
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Path]:
    """Write one Minari dataset per class under ``root`` (a ``MINARI_DATASETS_PATH``).

    episodes: ``{"expert": [(trajectory, model name, model index), ...], "baseline": [...]}``;
      episode ids are the positions in each list.
    track: the course the episodes were driven on; it names the ids (``comfort-irl/<track>/...``).
    models: the model names, indexed by ``model_index``.
    extra: JSON-ready data stored in each sidecar under ``"generation"`` (configuration, env).

    Replaces the earlier datasets under ``root/comfort-irl`` (any course, older ids included)
    atomically (staging folder, then swap). Returns ``{class: dataset folder}``.
    """
    import minari

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    unknown = sorted(set(episodes) - set(CLASSES))
    if unknown:
        raise ValueError(f"write_datasets: unknown class(es) {unknown}; expected {list(CLASSES)}")
    ids = {cls: dataset_id(cls, track) for cls in episodes}
    staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=root))
    try:
        obs_space, act_space = _spaces()
        with minari_datasets_path(staging), warnings.catch_warnings():
            # Minari warns about optional metadata (author e-mail, permalink) it does not need.
            warnings.simplefilter("ignore", UserWarning)
            for cls, items in episodes.items():
                if not items:
                    raise ValueError(f"write_datasets: no {cls} episodes to write")
                buffers = [
                    trajectory_to_buffer(t, i, label=CLASS_LABELS[cls], model_index=mi)
                    for i, (t, _, mi) in enumerate(items)
                ]
                minari.create_dataset_from_buffers(
                    ids[cls],
                    buffers,
                    observation_space=obs_space,
                    action_space=act_space,
                    algorithm_name=f"DDPG expert + uniform steering noise ({cls})",
                    author="comfort-irl",
                    description=description or f"comfort-irl {cls} trajectories (paper §IV-B)",
                    data_format="hdf5",
                )
                sidecar = {
                    "format": SIDECAR_FORMAT,
                    "dataset_id": ids[cls],
                    "track": str(track),
                    "class": cls,
                    "label": CLASS_LABELS[cls],
                    "models": list(models),
                    "info_keys": list(INFO_KEYS),
                    "generation": _plain(dict(extra or {})),
                    "episodes": [episode_record(t, i, cls, name, mi) for i, (t, name, mi) in enumerate(items)],
                }
                write_json(dataset_dir(staging, cls, track) / EPISODES_SIDECAR, sidecar)
        _swap_in(staging, root)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return {cls: dataset_dir(root, cls, track) for cls in episodes}


def _swap_in(staging: Path, root: Path) -> None:
    """Move ``staging/NAMESPACE`` onto ``root/NAMESPACE``, the old one out of the way first."""
    new = staging / NAMESPACE
    final = root / NAMESPACE
    old = None
    if final.exists():
        old = Path(tempfile.mkdtemp(prefix=".old-", dir=root)) / NAMESPACE
        os.replace(final, old)
    os.replace(new, final)
    if old is not None:
        shutil.rmtree(old.parent, ignore_errors=True)

