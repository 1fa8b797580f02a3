"""Artifact I/O: atomic writes, and models as safetensors weights with a JSON sidecar.

Every artifact is written to a temporary file in the destination folder and renamed into
place, so a crash never leaves a half-written file under the final name. Models are never
pickled: tensors go to ``NAME.safetensors``, everything else (configuration, normalisation,
metrics) to ``NAME.json`` beside it.
"""

from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np


__all__ = [
    "ArtifactError",
    "ArtifactWriteError",
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "write_json",
    "read_json",
    "save_model",
    "load_model",
    "numba_cache_ok",
    "CurveWriter",
    "tensorboard_available",
]


_UMASK = os.umask(0)
os.umask(_UMASK)


def numba_cache_ok(module_file: str) -> bool:
    """True when Numba can write its cache for ``module_file``: in NUMBA_CACHE_DIR if set, else
    in the ``__pycache__`` beside the module (a read-only install gets no caching, not an error)."""
    target = os.environ.get("NUMBA_CACHE_DIR") or str(Path(module_file).with_name("__pycache__"))
    try:
        Path(target).mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=target, prefix=".numba-probe-"):
            pass
        return True
    except OSError:
        return False


class ArtifactError(ValueError):
    """A file on disk is missing, corrupt or does not match what was expected."""


class ArtifactWriteError(OSError):
    """Writing an artifact failed (a full disk, no permission...): the message names the file
    and the cause, and says the previous file, if any, is unchanged. An OSError, so code that
    handles failed writes still does; ``errno`` is the cause's."""

    def __init__(self, path: Path, cause: OSError):
        super().__init__(cause.errno, cause.strerror or str(cause))
        self.path, self.cause = path, cause

    def __str__(self) -> str:
        import errno as _errno

        code = _errno.errorcode.get(self.errno or 0, "")
        kept = f"the previous {self.path.name} is unchanged" if self.path.exists() else "nothing was written"
        return f"{self.path}: could not write it ({self.strerror}{', ' + code if code else ''}); {kept}"


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    Use for writers that want a file name (savefig, h5py, safetensors)::

        with atomic_path("fig.png") as tmp:
            fig.savefig(tmp)

    An OSError on the way (ENOSPC from the writer, the fsync or the temporary file itself) is
    raised as ``ArtifactWriteError`` naming ``path``, never the temporary name; the temporary
    file is removed and ``path`` keeps its previous content.
    """
    path = Path(path)
    tmp_path: Path | None = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
        os.close(fd)
        tmp_path = Path(tmp)
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp makes 0600; artifacts get the usual mode
        os.replace(tmp_path, path)
    except ArtifactWriteError:
        raise
    except OSError as exc:
        raise ArtifactWriteError(path, exc) from exc
    finally:
        if tmp_path is not None and tmp_path.exists():
            tmp_path.unlink()


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented JSON, atomically (NumPy values become plain numbers)."""
    return atomic_write_text(path, json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n")


def read_json(path: str | Path) -> Any:
    """Read JSON; a missing or corrupt file raises ``ArtifactError`` naming it."""
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except FileNotFoundError as exc:
        raise ArtifactError(f"{path}: file not found") from exc
    except json.JSONDecodeError as exc:
        raise ArtifactError(f"{path}: corrupt JSON ({exc})") from exc


def save_model(stem: str | Path, tensors: Mapping[str, Any], meta: Mapping[str, Any]) -> tuple[Path, Path]:
    """Save ``tensors`` (name → torch tensor or NumPy array) to ``STEM.safetensors`` and
    ``meta`` to ``STEM.json``, both atomically. The JSON is written last, so its presence
    marks a complete model."""
    from safetensors.numpy import save

    stem = Path(stem)
    arrays = {}
    for k, v in tensors.items():
        if hasattr(v, "detach"):
            v = v.detach().cpu().numpy()
        arrays[k] = np.ascontiguousarray(v)
    weights = stem.with_suffix(".safetensors")
    # serialised in memory, written by atomic_write_bytes: a failed write (a full disk) is an
    # ArtifactWriteError naming the file, not safetensors' own error around an IoError
    atomic_write_bytes(weights, save(arrays))
    sidecar = write_json(stem.with_suffix(".json"), dict(meta))
    return weights, sidecar


def load_model(stem: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Load ``STEM.safetensors`` and ``STEM.json``; errors name the file and the problem."""
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    stem = Path(stem)
    weights = stem.with_suffix(".safetensors")
    meta = read_json(stem.with_suffix(".json"))
    if not weights.exists():
        raise ArtifactError(f"{weights}: weights file not found (the sidecar {stem.with_suffix('.json')} exists)")
    try:
        arrays = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as exc:
        raise ArtifactError(f"{weights}: corrupt safetensors file ({exc})") from exc
    return arrays, meta


# ---------------------------------------------------------------------------- TensorBoard curves


def tensorboard_available() -> bool:
    """True when the optional ``tensorboard`` package (the ``[tensorboard]`` extra) is installed."""
    import importlib.util

    return importlib.util.find_spec("tensorboard") is not None


# the scalars of a DDPG run's episode and evaluation events (agents.ddpg's callback), by tag
_EPISODE_SCALARS = ("episode_return", "env_return", "length", "max_abs_lat_acc_g", "max_abs_lat_acc_proxy_g", "distance_m")
_EVAL_SCALARS = ("max_abs_lat_acc_g", "max_abs_lat_acc_proxy_g", "course_return", "distance_m", "critic_loss", "actor_loss")


class CurveWriter:
    """Learning curves as TensorBoard event files in ``folder`` when tensorboard is installed, and
    nothing otherwise (the CSV curves are written either way). ``scalar`` writes one value;
    ``ddpg_event`` takes the events of ``train_ddpg``'s callback (episode returns, lengths
    and a_y; evaluation a_y, course return, critic and actor losses), stepped by env steps.
    Non-finite and non-numeric values are left out."""

    def __init__(self, folder: str | Path, enabled: bool | None = None):
        self.folder = Path(folder)
        self._writer = None
        if tensorboard_available() if enabled is None else enabled:
            from torch.utils.tensorboard import SummaryWriter

            self.folder.mkdir(parents=True, exist_ok=True)
            self._writer = SummaryWriter(log_dir=str(self.folder))

    @property
    def enabled(self) -> bool:
        return self._writer is not None

    def scalar(self, tag: str, value: Any, step: int) -> None:
        if self._writer is None or isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
            return
        if np.isfinite(value):
            self._writer.add_scalar(tag, float(value), int(step))

    def ddpg_event(self, event: Any) -> None:
        """One ``agents.events.TrainingEvent`` (its kind, env steps and values; read by duck type:
        the base layer imports no layer above it)."""
        kind, values = event.kind, event.values
        if self._writer is None or kind not in ("episode", "eval"):
            return
        for key in _EPISODE_SCALARS if kind == "episode" else _EVAL_SCALARS:
            self.scalar(f"{kind}/{key}", values.get(key), event.env_steps)
        for key in ("success", "passed"):
            if key in values:
                self.scalar(f"{kind}/{key}", float(bool(values[key])), event.env_steps)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
