"""Read a run's Minari datasets back: as ``Trajectory`` objects, or as the (s, s′) arrays and
labels LogReg-IRL trains on, checked on the way.

Every check names the dataset, the episode and the field that is wrong (a missing or
truncated file, a wrong shape, a non-finite state, a missing or wrong label), so a bad dataset
fails here and not deep inside training.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from ..io import ArtifactError, read_json
from ..sim.frames import check_frames, stack_episode
from ..sim.observation import OBS_DIM
from .minari_io import CLASS_LABELS, EPISODES_SIDECAR, NAMESPACE, SIDECAR_FORMAT, find_datasets
from ..rollout.schema import SchemaError, Trajectory

__all__ = ["DatasetError", "IRLArrays", "load_irl_arrays", "read_episodes", "read_trajectories", "resolve_datasets_root"]


class DatasetError(ArtifactError):
    """A dataset is missing, truncated or malformed; the message names dataset, episode, field."""


@dataclasses.dataclass(frozen=True)
class IRLArrays:
    """Transitions (s, s′) of both classes, as LogReg-IRL reads them (paper eqs. 21 and 23).

    Fields (N* expert and N̄ baseline transitions):
      expert_s, expert_s_next          (N*, K·31) float32  raw states s and s′ (SCR units): the last
                                                        K frames, oldest first (``sim.frames``)
      baseline_s, baseline_s_next      (N̄, K·31) float32
      expert_episode, baseline_episode (N*,), (N̄,) int64  Minari episode id of each transition
      expert_model, baseline_model     (N*,), (N̄,) int64  expert model index (into ``models``)
      expert_terminated, baseline_terminated  (N*,), (N̄,) bool  s′ ends a terminated episode
      expert_lat_acc_g, baseline_lat_acc_g    (N*,), (N̄,) float64  physical a_y of the step s → s′ [g]
                                                        (what the oracle control prices; no state holds it)
      labels                           (N* + N̄,) int8   η: +1 for expert rows then −1 for
                                                        baseline rows, the order of ``s``/``s_next``
      models                           tuple[str]        model names
      source                           str               the datasets folder read
      frames, frame_encoding           int, str          K and the encoding of the states
    """

    expert_s: np.ndarray
    expert_s_next: np.ndarray
    baseline_s: np.ndarray
    baseline_s_next: np.ndarray
    expert_episode: np.ndarray
    baseline_episode: np.ndarray
    expert_model: np.ndarray
    baseline_model: np.ndarray
    expert_terminated: np.ndarray
    baseline_terminated: np.ndarray
    labels: np.ndarray
    models: tuple[str, ...] = ()
    source: str = ""
    frames: int = 1
    frame_encoding: str = "stack"
    expert_lat_acc_g: np.ndarray | None = None
    baseline_lat_acc_g: np.ndarray | None = None

    def __post_init__(self) -> None:
        dim = self.frames * OBS_DIM
        for cls in ("expert", "baseline"):
            n = getattr(self, f"{cls}_s").shape[0]
            for name in ("s", "s_next"):
                arr = getattr(self, f"{cls}_{name}")
                if arr.ndim != 2 or arr.shape != (n, dim):
                    raise SchemaError(f"IRLArrays.{cls}_{name}: expected shape ({n}, {dim}) ({self.frames} frame(s) of "
                                      f"{OBS_DIM} sensors), got {arr.shape}")
            for name in ("episode", "model", "terminated"):
                arr = getattr(self, f"{cls}_{name}")
                if arr.shape != (n,):
                    raise SchemaError(f"IRLArrays.{cls}_{name}: expected shape ({n},), got {arr.shape}")
        n_all = self.num_expert + self.num_baseline
        if self.labels.shape != (n_all,):
            raise SchemaError(f"IRLArrays.labels: expected shape ({n_all},), got {self.labels.shape}")

    @property
    def num_expert(self) -> int:
        """N*, the number of expert transitions."""
        return int(self.expert_s.shape[0])

    @property
    def num_baseline(self) -> int:
        """N̄, the number of baseline transitions."""
        return int(self.baseline_s.shape[0])

    @property
    def s(self) -> np.ndarray:
        """All states, expert rows first (matches ``labels``)."""
        return np.concatenate([self.expert_s, self.baseline_s])

    @property
    def s_next(self) -> np.ndarray:
        """All next states, expert rows first (matches ``labels``)."""
        return np.concatenate([self.expert_s_next, self.baseline_s_next])


def resolve_datasets_root(path: str | Path) -> Path:
    """The ``MINARI_DATASETS_PATH`` root for a run folder, its ``datasets`` folder, or the
    ``datasets/comfort-irl`` namespace folder."""
    p = Path(path)
    if (p / "datasets" / NAMESPACE).is_dir():
        return p / "datasets"
    if (p / NAMESPACE).is_dir():
        return p
    if p.name == NAMESPACE and p.is_dir():
        return p.parent
    raise DatasetError(
        f"{p}: no datasets found (expected {p}/datasets/{NAMESPACE}/<track>/ or {p}/{NAMESPACE}/<track>/); "
        "run `comfort-irl generate --run RUN` first"
    )


def _open(root: Path, cls: str):
    import minari

    try:
        found = find_datasets(root)
    except ValueError as exc:
        raise DatasetError(str(exc)) from None
    if cls in found:
        name, ddir = found[cls]
    else:  # name the id and folder it would have: beside the other class's, else on "<track>"
        other_id, other_dir = next(iter(found.values()), (f"{NAMESPACE}/<track>/-", root / NAMESPACE / "<track>" / "-"))
        name, ddir = f"{other_id.rsplit('/', 1)[0]}/{cls}-v0", other_dir.parent / f"{cls}-v0"
    if not (ddir / "data").is_dir():
        raise DatasetError(f"dataset {name} ({ddir}): missing (no data folder)")
    try:
        ds = minari.MinariDataset(str(ddir / "data"))
        _ = ds.episode_indices
    except Exception as exc:  # h5py/OSError for a truncated file, KeyError/JSON for metadata
        raise DatasetError(f"dataset {name} ({ddir / 'data'}): cannot be opened ({type(exc).__name__}: {exc})") from exc
    sidecar_path = ddir / EPISODES_SIDECAR
    try:
        sidecar = read_json(sidecar_path)
    except ArtifactError as exc:
        raise DatasetError(f"dataset {name}: {exc}") from exc
    if not isinstance(sidecar, dict) or sidecar.get("format") != SIDECAR_FORMAT:
        raise DatasetError(f"dataset {name} ({sidecar_path}): not a {SIDECAR_FORMAT} sidecar")
    return ds, sidecar, name


def _iter_episodes(ds: Any, name: str):
    """Minari episodes, turning read errors of a damaged file into ``DatasetError``."""
    ids = [int(e) for e in ds.episode_indices]
    it = iter(ds.storage.get_episodes(ids))  # one open of the file for all episodes
    for eid in ids:
        try:
            ep = next(it)
        except Exception as exc:
            raise DatasetError(f"dataset {name}, episode {eid}: cannot be read ({type(exc).__name__}: {exc})") from exc
        yield eid, ep


def _check_episode(ep: dict, eid: int, name: str, expected_label: int) -> dict[str, np.ndarray]:
    where = f"dataset {name}, episode {eid}"
    obs = np.asarray(ep["observations"])
    act = np.asarray(ep["actions"])
    if obs.ndim != 2 or obs.shape[1] != OBS_DIM:
        raise DatasetError(f"{where}, field observations: expected shape (T+1, {OBS_DIM}), got {obs.shape}")
    T = obs.shape[0] - 1
    if T < 1:
        raise DatasetError(f"{where}, field observations: an episode needs at least 2 observations, got {obs.shape[0]}")
    if act.shape != (T, 1):
        raise DatasetError(f"{where}, field actions: expected shape ({T}, 1) for {T + 1} observations, got {act.shape}")
    for key in ("rewards", "terminations", "truncations"):
        if np.shape(ep[key]) != (T,):
            raise DatasetError(f"{where}, field {key}: expected shape ({T},), got {np.shape(ep[key])}")
    if not np.all(np.isfinite(obs)):
        step, feat = np.argwhere(~np.isfinite(obs))[0]
        raise DatasetError(f"{where}, field observations: non-finite value at step {step}, sensor {feat}")
    infos = ep.get("infos") or {}
    if "label" not in infos:
        raise DatasetError(f"{where}, field infos/label: missing (expected η = {expected_label:+d} on every row)")
    out = {"observations": obs.astype(np.float32), "actions": act.astype(np.float32)}
    for key in ("label", "model_index", "action_policy", "dist_raced", "lat_acc_g", "lat_acc_proxy_g"):
        if key not in infos:
            raise DatasetError(f"{where}, field infos/{key}: missing")
        arr = np.asarray(infos[key])
        want = (T + 1, 1) if key == "action_policy" else (T + 1,)
        if arr.shape != want:
            raise DatasetError(f"{where}, field infos/{key}: expected shape {want}, got {arr.shape}")
        out[key] = arr
    if not np.all(out["label"] == expected_label):
        bad = np.unique(out["label"])
        raise DatasetError(f"{where}, field infos/label: expected {expected_label:+d} everywhere, found {bad.tolist()}")
    for key in ("rewards", "terminations", "truncations"):
        out[key] = np.asarray(ep[key])
    return out


def load_irl_arrays(path: str | Path, frames: int = 1, frame_encoding: str = "stack") -> IRLArrays:
    """The (s, s′) arrays and labels of a run's expert and baseline datasets, checked.

    The datasets hold 31-sensor frames; ``frames`` = K > 1 builds the K-frame states of
    ``sim.frames`` from each episode (``stack_episode``: the state the env returned at each
    step), so one dataset serves every K.

    ``path`` is a run folder, its ``datasets`` folder or the ``datasets/comfort-irl`` folder.
    Checks: both datasets exist and open; every episode has (T+1, 31) finite observations,
    (T, 1) actions, (T,) rewards/terminations/truncations and the infos of
    ``comfort_irl.data.minari_io`` with the class's label η on every row; the sidecar lists
    the same episodes. Raises ``DatasetError`` naming dataset, episode and field otherwise.
    """
    check_frames(frames, frame_encoding)
    root = resolve_datasets_root(path)
    parts: dict[str, dict[str, list[np.ndarray]]] = {}
    models: tuple[str, ...] = ()
    for cls in ("expert", "baseline"):
        ds, sidecar, name = _open(root, cls)
        models = tuple(sidecar.get("models", models))
        acc: dict[str, list[np.ndarray]] = {k: [] for k in ("s", "s_next", "episode", "model", "terminated", "lat_acc_g")}
        seen = []
        for eid, ep in _iter_episodes(ds, name):
            d = _check_episode(ep, eid, name, CLASS_LABELS[cls])
            T = d["actions"].shape[0]
            states = stack_episode(d["observations"], frames, frame_encoding)
            acc["s"].append(states[:-1])
            acc["s_next"].append(states[1:])
            acc["episode"].append(np.full(T, eid, dtype=np.int64))
            acc["model"].append(d["model_index"][:-1].astype(np.int64))
            acc["terminated"].append(np.asarray(d["terminations"], dtype=bool))
            acc["lat_acc_g"].append(d["lat_acc_g"][1:].astype(np.float64))  # row t+1: a_y over step t
            seen.append(eid)
        if not seen:
            raise DatasetError(f"dataset {name}: holds no episodes")
        listed = [e.get("episode_id") for e in sidecar.get("episodes", [])]
        if listed != seen:
            raise DatasetError(
                f"dataset {name}: the sidecar {EPISODES_SIDECAR} lists episodes {listed[:10]}..., "
                f"the Minari data holds {seen[:10]}... ({len(listed)} vs {len(seen)})"
            )
        parts[cls] = acc
    cat = {cls: {k: np.concatenate(v) for k, v in acc.items()} for cls, acc in parts.items()}
    n_e, n_b = cat["expert"]["s"].shape[0], cat["baseline"]["s"].shape[0]
    return IRLArrays(
        expert_s=cat["expert"]["s"],
        expert_s_next=cat["expert"]["s_next"],
        baseline_s=cat["baseline"]["s"],
        baseline_s_next=cat["baseline"]["s_next"],
        expert_episode=cat["expert"]["episode"],
        baseline_episode=cat["baseline"]["episode"],
        expert_model=cat["expert"]["model"],
        baseline_model=cat["baseline"]["model"],
        expert_terminated=cat["expert"]["terminated"],
        baseline_terminated=cat["baseline"]["terminated"],
        expert_lat_acc_g=cat["expert"]["lat_acc_g"],
        baseline_lat_acc_g=cat["baseline"]["lat_acc_g"],
        labels=np.concatenate([np.ones(n_e, np.int8), -np.ones(n_b, np.int8)]),
        models=models,
        source=str(root),
        frames=int(frames),
        frame_encoding=frame_encoding,
    )


def read_trajectories(path: str | Path, cls: str) -> list[Trajectory]:
    """The episodes of one class's dataset as ``Trajectory`` objects (the inverse of writing)."""
    return [t for _, t in read_episodes(path, cls)]


def read_episodes(path: str | Path, cls: str) -> list[tuple[int, Trajectory]]:
    """``read_trajectories`` with each episode's Minari id (the ids ``IRLArrays`` and the IRL
    stage's held-out record use)."""
    root = resolve_datasets_root(path)
    ds, sidecar, name = _open(root, cls)
    records = {e.get("episode_id"): e for e in sidecar.get("episodes", [])}
    out = []
    for eid, ep in _iter_episodes(ds, name):
        d = _check_episode(ep, eid, name, CLASS_LABELS[cls])
        rec = records.get(eid)
        if rec is None:
            raise DatasetError(f"dataset {name}, episode {eid}: not listed in {EPISODES_SIDECAR}")
        out.append((int(eid), Trajectory(
            observations=d["observations"],
            actions_policy=d["action_policy"][:-1].astype(np.float32),
            actions=d["actions"],
            rewards=np.asarray(d["rewards"], dtype=np.float32),
            terminated=np.asarray(d["terminations"], dtype=bool),
            truncated=np.asarray(d["truncations"], dtype=bool),
            dist_raced=d["dist_raced"][1:].astype(np.float64),
            lat_acc_g=d["lat_acc_g"][1:].astype(np.float64),
            lat_acc_proxy_g=d["lat_acc_proxy_g"][1:].astype(np.float64),
            success=bool(rec.get("success", False)),
            meta=dict(rec.get("meta", {})),
        )))
    return out
