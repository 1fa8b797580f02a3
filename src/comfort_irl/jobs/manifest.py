"""The run directory's manifest: which stage ran with which configuration, and what it wrote.

``RUN/manifest.json`` records, per stage, a *key* — the hash of the stage's own configuration
together with the keys of the stages it reads from — its status, outputs and wall time, and
the files behind them: ``files``, every output file (a directory output such as a Minari dataset
is recorded file by file) with size, mtime and sha256, and ``inputs``, the size and sha256 of
every file it read (the ``files`` of the stages it depends on) when it ran.

A stage is skipped when its recorded key equals the current one, its status is ``complete``,
no stage it reads from ran again in this call, every recorded output file is as recorded and
every input is what it read. A changed configuration changes the key of that stage and, through
the chain, of every stage downstream; a changed or vanished output re-runs the stage that wrote
it and so its dependants; an input that differs from what the stage read (its upstream stage
was re-run by an earlier command) re-runs the stage. Each such re-run logs the reason, naming
the file. A file is hashed again only when its size is the same and its mtime is not.
Entries written before file digests existed (no ``files``) are trusted, as before, if their
outputs exist; their digests are recorded then, so later changes are noticed.
The file is rewritten atomically after every change, so a kill at any point leaves the last
completed stage recorded; each save writes ``manifest.json.bak`` first, the same content, so a
``manifest.json`` damaged afterwards (a crash of the disk, a hand edit) is refused with one line
naming what is wrong and ``comfort-irl repair --run RUN`` puts the good copy back (``repair``).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import hashlib
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from .. import numerics, provenance
from ..config import config_hash
from ..io import ArtifactError, read_json, write_json

__all__ = ["Manifest", "Stage", "StageNotComplete", "run_stages", "stage_key", "fingerprint", "output_files",
           "backup_path", "check_manifest", "load_manifest_data", "stage_states"]

MANIFEST_NAME = "manifest.json"
MANIFEST_VERSION = 1  # "files" and "inputs" are optional additions: old entries still load


STATUSES = ("running", "complete", "failed")
# the optional fields of a stage entry and the JSON types they must have
_ENTRY_TYPES: dict[str, tuple[type, ...]] = {"key": (str,), "outputs": (list,), "files": (dict,), "inputs": (dict,),
                                             "wall_s": (int, float), "summary": (dict,), "started": (str,),
                                             "finished": (str,), "error": (str,), "machine": (dict,)}


def backup_path(path: str | Path) -> Path:
    """Where the last good copy of ``path`` (manifest.json, config.json) is kept: ``PATH.bak``."""
    path = Path(path)
    return path.with_name(path.name + ".bak")


def check_manifest(data: Any, path: Path) -> dict[str, Any]:
    """``data`` if it is a manifest this version reads; else ``ArtifactError`` naming the first
    thing wrong (the field, its value, what was expected)."""
    if not isinstance(data, dict):
        raise ArtifactError(f"{path}: expected a JSON object with keys 'version' and 'stages', got {type(data).__name__}")
    if data.get("version") != MANIFEST_VERSION:
        raise ArtifactError(f"{path}: version = {data.get('version')!r}: expected {MANIFEST_VERSION} (not a comfort-irl manifest of this version)")
    stages = data.get("stages")
    if not isinstance(stages, dict):
        raise ArtifactError(f"{path}: stages = {stages!r:.60}: expected an object of stage entries")
    for name, e in stages.items():
        if not isinstance(e, dict):
            raise ArtifactError(f"{path}: stages.{name} = {e!r:.60}: expected an object (status, key, files...)")
        if e.get("status") not in STATUSES:
            raise ArtifactError(f"{path}: stages.{name}.status = {e.get('status')!r}: expected one of {list(STATUSES)}")
        for field_, types in _ENTRY_TYPES.items():
            if field_ in e and (not isinstance(e[field_], types) or isinstance(e[field_], bool)):
                raise ArtifactError(f"{path}: stages.{name}.{field_} = {e[field_]!r:.60}: expected "
                                    f"{' or '.join(t.__name__ for t in types)}")
        for field_ in ("files", "inputs"):
            bad = [rel for rel, rec in (e.get(field_) or {}).items() if not isinstance(rec, dict)]
            if bad:
                raise ArtifactError(f"{path}: stages.{name}.{field_}[{bad[0]!r}]: expected an object with size and sha256")
        if not all(isinstance(o, str) for o in e.get("outputs", [])):
            raise ArtifactError(f"{path}: stages.{name}.outputs: expected a list of paths (strings)")
    return data


def load_manifest_data(path: str | Path) -> dict[str, Any]:
    """A manifest file's data, checked (``check_manifest``); ``ArtifactError`` naming what is wrong."""
    path = Path(path)
    return check_manifest(read_json(path), path)


def _saved(path: Path) -> str:
    return _dt.datetime.fromtimestamp(path.stat().st_mtime).astimezone().isoformat(timespec="seconds")


def _recovery_hint(path: Path) -> str:
    """How to go on from a damaged manifest.json, for its error line."""
    bak, run = backup_path(path), path.parent
    try:
        load_manifest_data(bak)
    except (ArtifactError, OSError) as exc:
        why = "there is none" if not bak.exists() else f"it is damaged too ({str(exc).removeprefix(str(bak) + ': ')})"
        return (f"no good copy {bak.name} to restore ({why}): move {path.name} away to start afresh "
                "(finished stages then run again)")
    return f"`comfort-irl repair --run {run}` restores its last good copy ({bak.name}, saved {_saved(bak)}) and keeps the finished stages"


def stage_key(config: Any, upstream_keys: Sequence[str]) -> str:
    """Hash of a stage's configuration and the keys of the stages it depends on."""
    return config_hash({"config": config, "upstream": list(upstream_keys)})


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def fingerprint(path: str | Path) -> dict[str, Any]:
    """``{"size", "mtime_ns", "sha256"}`` of one file."""
    path = Path(path)
    st = path.stat()
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": _sha256(path)}


def output_files(run_dir: str | Path, outputs: Sequence[str]) -> list[str]:
    """The files behind a stage's outputs, relative to ``run_dir``: a file as is, a directory
    as every file under it (hidden names, such as temporary files of atomic writes, left out).
    A missing output raises ``ArtifactError`` naming it."""
    run_dir = Path(run_dir)
    files: list[str] = []
    for rel in outputs:
        p = run_dir / rel
        if p.is_file():
            files.append(Path(rel).as_posix())
        elif p.is_dir():
            files.extend(sorted(q.relative_to(run_dir).as_posix() for q in p.rglob("*")
                                if q.is_file() and not any(part.startswith(".") for part in q.relative_to(p).parts)))
        else:
            raise ArtifactError(f"{p}: listed as an output but does not exist")
    return list(dict.fromkeys(files))


def _file_change(run_dir: Path, rel: str, rec: Mapping[str, Any]) -> str | None:
    """How ``run_dir/rel`` differs from its record, or None. Hashes only when the size is equal
    and the mtime is not; same bytes under a new mtime updates the record's mtime (``rec``)."""
    p = run_dir / rel
    if not p.is_file():
        return "vanished"
    st = p.stat()
    if st.st_size != rec.get("size"):
        return f"size {rec.get('size')} → {st.st_size} bytes"
    if st.st_mtime_ns == rec.get("mtime_ns"):
        return None
    digest = _sha256(p)
    if digest != rec.get("sha256"):
        return f"content changed (sha256 {str(rec.get('sha256'))[:12]}… → {digest[:12]}…, same size)"
    if isinstance(rec, dict):
        rec["mtime_ns"] = st.st_mtime_ns  # touched, not changed: the next check needn't hash it
    return None


@dataclasses.dataclass
class Manifest:
    """In-memory view of ``RUN/manifest.json``; every mutation is saved at once."""

    path: Path
    data: dict[str, Any]

    @classmethod
    def open(cls, run_dir: str | Path) -> "Manifest":
        path = Path(run_dir) / MANIFEST_NAME
        if path.exists():
            try:
                data = load_manifest_data(path)
            except ArtifactError as exc:
                raise ArtifactError(f"{exc}; {_recovery_hint(path)}") from exc
        else:
            data = {"version": MANIFEST_VERSION, "stages": {}}
        return cls(path, data)

    def save(self) -> None:
        """The backup first, then the manifest, both atomic: one of them is whole at any kill."""
        write_json(backup_path(self.path), self.data)
        write_json(self.path, self.data)

    def entry(self, name: str) -> dict[str, Any] | None:
        return self.data["stages"].get(name)

    def is_complete(self, name: str, key: str) -> bool:
        """Complete with ``key`` and every recorded output as recorded (inputs not checked)."""
        e = self.entry(name)
        return bool(e) and e.get("status") == "complete" and e.get("key") == key and self.output_change(name) is None

    def output_change(self, name: str) -> str | None:
        """The first recorded output of ``name`` that is gone or differs, as "FILE: what", or None.
        An entry without file digests (an older manifest) only needs its outputs to exist."""
        e = self.entry(name) or {}
        run_dir = self.path.parent
        files = e.get("files")
        if files is None:
            for rel in e.get("outputs", []):
                if not (run_dir / rel).exists():
                    return f"{rel}: vanished"
            return None
        for rel, rec in files.items():
            change = _file_change(run_dir, rel, rec)
            if change:
                return f"{rel}: {change}"
        return None

    def input_change(self, name: str, depends: Sequence[str]) -> str | None:
        """The first file ``name`` read that its upstream stages' records no longer match, or None
        (also None for an entry without recorded inputs: an older manifest, trusted)."""
        inputs = (self.entry(name) or {}).get("inputs")
        if inputs is None:
            return None
        now = self.upstream_files(depends)
        for rel, rec in inputs.items():
            cur = now.get(rel)
            if cur is None:
                return f"{rel}: no longer an output of {', '.join(depends)}"
            if cur.get("size") != rec.get("size"):
                return f"{rel}: size {rec.get('size')} → {cur.get('size')} bytes"
            if cur.get("sha256") != rec.get("sha256"):
                return f"{rel}: content changed (sha256 {str(rec.get('sha256'))[:12]}… → {str(cur.get('sha256'))[:12]}…)"
        return None

    def upstream_files(self, depends: Sequence[str]) -> dict[str, dict[str, Any]]:
        """``{file: {"size", "sha256"}}`` over the recorded outputs of the stages ``depends``."""
        out: dict[str, dict[str, Any]] = {}
        for d in depends:
            for rel, rec in ((self.entry(d) or {}).get("files") or {}).items():
                out[rel] = {"size": rec.get("size"), "sha256": rec.get("sha256")}
        return out

    def record_files(self, name: str, depends: Sequence[str]) -> None:
        """Digest the outputs of ``name`` now and record them and its inputs (an older entry)."""
        e = self.data["stages"][name]
        run_dir = self.path.parent
        e["files"] = {rel: fingerprint(run_dir / rel) for rel in output_files(run_dir, e.get("outputs", []))}
        e["inputs"] = self.upstream_files(depends)
        self.save()

    def mark_started(self, name: str, key: str, config: Any) -> None:
        self.data["stages"][name] = {
            "status": "running",
            "key": key,
            "config": config,
            "started": _now(),
            "machine": numerics.machine(),  # which CPU, mode and library versions made its numbers
            "code": provenance.code_version(),  # and which commit
        }
        self.save()

    def mark_complete(self, name: str, outputs: Sequence[str], wall_s: float, summary: Mapping[str, Any] | None = None,
                      depends: Sequence[str] = ()) -> None:
        """Record ``name`` as complete with its outputs' digests and those of its inputs (the
        recorded outputs of ``depends``). An output that does not exist raises ``ArtifactError``."""
        run_dir = self.path.parent
        files = {rel: fingerprint(run_dir / rel) for rel in output_files(run_dir, outputs)}
        e = self.data["stages"][name]
        e.update(status="complete", outputs=list(outputs), files=files, inputs=self.upstream_files(depends),
                 finished=_now(), wall_s=round(wall_s, 3))
        if summary is not None:
            e["summary"] = dict(summary)
        self.save()

    def mark_failed(self, name: str, error: str) -> None:
        e = self.data["stages"].setdefault(name, {})
        e.update(status="failed", error=error, finished=_now())
        self.save()


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


@dataclasses.dataclass(frozen=True)
class Stage:
    """One pipeline stage.

    name: manifest name. config: JSON-ready configuration of this stage (hashed).
    depends: names of upstream stages. run: ``run(run_dir) -> (outputs relative to run_dir,
    summary dict)``; it must write its outputs atomically and may resume its own partial work.
    """

    name: str
    config: Any
    run: Callable[[Path], tuple[Sequence[str], Mapping[str, Any]]]
    depends: tuple[str, ...] = ()


class StageNotComplete(RuntimeError):
    """A stage that must already be complete (an input of the one asked for) is not."""


def _why_not_current(manifest: Manifest, st: Stage, key: str, ran: set[str]) -> str | None:
    """Why ``st`` must run (a phrase for the log), or None when it may be skipped."""
    e = manifest.entry(st.name)
    if not e:
        return "not run yet"
    status = e.get("status")
    if status == "running":
        return "its last run was interrupted"
    if status != "complete":
        return f"its last run {status}"
    if e.get("key") != key:
        return "its configuration or an upstream one changed"
    again = [d for d in st.depends if d in ran]
    if again:
        return f"{', '.join(again)}, which it reads, ran again"
    change = manifest.output_change(st.name)
    if change:
        return f"its output {change}"
    change = manifest.input_change(st.name, st.depends)
    if change:
        return f"its input {change} since it ran"
    return None


def run_stages(run_dir: str | Path, stages: Sequence[Stage], *, log: Callable[[str], None] = print,
               targets: Sequence[str] | None = None) -> dict[str, dict[str, Any]]:
    """Run ``stages`` in order, skipping those already complete with the same key and files.

    targets: if given, only these stages may run; every other stage in ``stages`` must already
    be complete with its current key and unchanged files (else ``StageNotComplete`` names it and
    why). This is how a single stage command (``comfort-irl irl --run RUN``) checks its inputs.

    Returns per stage ``{"key", "skipped", "wall_s", "summary"}``.
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    manifest = Manifest.open(run_dir)
    keys: dict[str, str] = {}
    ran: set[str] = set()  # stages that ran in this call: their outputs are new
    report: dict[str, dict[str, Any]] = {}
    for st in stages:
        missing = [d for d in st.depends if d not in keys]
        if missing:
            raise ValueError(f"stage {st.name!r} depends on {missing}, which do not run before it")
        key = stage_key(st.config, [keys[d] for d in st.depends])
        keys[st.name] = key
        why = _why_not_current(manifest, st, key, ran)
        if why is None:
            e = manifest.entry(st.name) or {}
            if e.get("files") is None:  # an entry from before file digests: trusted, digested now
                manifest.record_files(st.name, st.depends)
                log(f"[{st.name}] complete with the same configuration: skipped (recorded without file digests: "
                    "trusted; digests recorded now)")
            else:
                manifest.save()  # keeps mtimes refreshed by the checks, so the next check needn't hash
                log(f"[{st.name}] complete with the same configuration: skipped (outputs and inputs unchanged)")
            report[st.name] = {"key": key, "skipped": True, "wall_s": e.get("wall_s"), "summary": e.get("summary", {})}
            continue
        if targets is not None and st.name not in targets:
            raise StageNotComplete(
                f"{run_dir}: stage {st.name!r} must be complete first ({why}); "
                f"run `comfort-irl {st.name} --run {run_dir}` or `comfort-irl reproduce`"
            )
        log(f"[{st.name}] running ({why})")
        manifest.mark_started(st.name, key, st.config)
        t0 = time.perf_counter()
        try:
            outputs, summary = st.run(run_dir)
            wall = time.perf_counter() - t0
            manifest.mark_complete(st.name, outputs, wall, summary, depends=st.depends)
        except BaseException as exc:
            try:
                manifest.mark_failed(st.name, f"{type(exc).__name__}: {exc}")
            except OSError:  # e.g. the disk that ended the stage is full: "running" is resumed all the same
                pass
            raise
        ran.add(st.name)
        log(f"[{st.name}] done in {wall:.1f} s")
        report[st.name] = {"key": key, "skipped": False, "wall_s": wall, "summary": dict(summary)}
    return report


def stage_states(run_dir: str | Path, stages: Sequence[Stage]) -> dict[str, str | None]:
    """What ``run_stages(run_dir, stages)`` would do, running nothing: per stage None (complete
    and current: skipped) or why it would run; a stage after one that would run runs too."""
    manifest = Manifest.open(run_dir)
    keys: dict[str, str] = {}
    would: set[str] = set()
    out: dict[str, str | None] = {}
    for st in stages:
        keys[st.name] = stage_key(st.config, [keys[d] for d in st.depends])
        out[st.name] = _why_not_current(manifest, st, keys[st.name], would)
        if out[st.name] is not None:
            would.add(st.name)
    return out
