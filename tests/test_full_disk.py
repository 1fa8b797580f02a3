"""A full disk while writing an artifact (issue 23, item 5): the previous file stays intact, the
temporary file is removed, and the command ends with one line naming the file.

Faults: the in-process tests inject ENOSPC with a patched os.fsync (3 faults: write_json,
save_model, one CLI command); the real test fills a 64 KiB tmpfs in a private mount namespace
(3 faults: an overwrite too big for it, a model, one CLI command on a run there). Lost in
each: nothing; every test asserts the old file's bytes."""

import errno
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from comfort_irl.io import ArtifactWriteError, save_model, write_json

SRC = Path(__file__).resolve().parents[1] / "src"


def _enospc(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_enospc_keeps_the_old_file_and_names_it(tmp_path, monkeypatch):
    target = tmp_path / "a.json"
    write_json(target, {"old": 1})
    old = target.read_bytes()
    stem = tmp_path / "model"
    save_model(stem, {"w": np.arange(4, dtype=np.float32)}, {"v": 1})
    old_model = {p.name: p.read_bytes() for p in tmp_path.glob("model.*")}

    monkeypatch.setattr(os, "fsync", _enospc)
    faults = 0
    with pytest.raises(ArtifactWriteError) as info:
        write_json(target, {"new": list(range(1000))})
    faults += 1  # reached only when it raised
    assert str(info.value) == f"{target}: could not write it (No space left on device, ENOSPC); the previous a.json is unchanged"
    assert info.value.errno == errno.ENOSPC and isinstance(info.value, OSError)
    with pytest.raises(ArtifactWriteError, match=r"model\.safetensors: could not write it \(No space left on device, ENOSPC\)"):
        save_model(stem, {"w": np.zeros(1000, dtype=np.float32)}, {"v": 2})
    faults += 1
    monkeypatch.undo()
    assert faults == 2
    # nothing lost: the old bytes, and no temporary file left beside them
    assert target.read_bytes() == old
    assert {p.name: p.read_bytes() for p in tmp_path.glob("model.*")} == old_model
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "model.json", "model.safetensors"]


def test_a_command_on_a_full_disk_ends_with_one_line_naming_the_file(tmp_path, monkeypatch, capsys):
    from comfort_irl.cli import main
    from comfort_irl.pipeline.config import load_pipeline_config, save_run_config

    run = tmp_path / "run"
    save_run_config(run, load_pipeline_config("quick"))
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    monkeypatch.setattr(os, "fsync", _enospc)  # 1 fault: the first artifact the command writes
    assert main(["analyse", "--run", str(run), "--no-progress"]) == 2
    monkeypatch.undo()
    err = capsys.readouterr().err.splitlines()
    assert err == [f"comfort-irl: error: {run / 'config.json.bak'}: could not write it (No space left on device, ENOSPC); "
                   "the previous config.json.bak is unchanged"]
    after = {p.name: p.read_bytes() for p in run.iterdir() if p.name != ".lock"}
    assert after == before  # config.json and its backup as they were, no temporary file


# The real thing, in a private mount namespace (`unshare --mount`, root): a 64 KiB tmpfs.
CHILD = textwrap.dedent("""
    import json, os, subprocess, sys
    from pathlib import Path
    import numpy as np
    d = Path(sys.argv[1])
    m = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(d)], capture_output=True, text=True)
    if m.returncode:
        print("mount failed: " + m.stderr.strip(), file=sys.stderr)
        sys.exit(3)
    from comfort_irl.io import ArtifactWriteError, atomic_write_bytes, save_model
    from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
    out = {"faults": 0, "errors": []}
    target = d / "a.bin"
    atomic_write_bytes(target, b"old" * 1000)
    try:
        atomic_write_bytes(target, b"new" * 100_000)  # 300 kB into 64 KiB
    except ArtifactWriteError as exc:
        out["faults"] += 1
        out["errors"].append(str(exc))
    out["kept"] = target.read_bytes() == b"old" * 1000
    save_model(d / "m", {"w": np.ones(100, np.float32)}, {"v": 1})
    old_model = (d / "m.safetensors").read_bytes()
    try:
        save_model(d / "m", {"w": np.ones(100_000, np.float32)}, {"v": 2})  # 400 kB
    except ArtifactWriteError as exc:
        out["faults"] += 1
        out["errors"].append(str(exc))
    out["model_kept"] = (d / "m.safetensors").read_bytes() == old_model and json.loads((d / "m.json").read_text()) == {"v": 1}
    run = d / "run"
    save_run_config(run, load_pipeline_config("quick"))
    (run / ".lock").write_text("{}")  # the lock's record reuses its own block
    config = (run / "config.json").read_bytes()
    try:
        with open(d / "filler", "wb") as fh:  # the rest of the tmpfs
            fh.write(b"f" * 1_000_000)
    except OSError:
        pass
    cli = subprocess.run([sys.executable, "-m", "comfort_irl.cli", "analyse", "--run", str(run), "--no-progress"],
                         capture_output=True, text=True, timeout=300)
    out["faults"] += cli.returncode == 2
    out["cli"] = {"rc": cli.returncode, "stderr": cli.stderr, "stdout": cli.stdout}
    out["config_kept"] = (run / "config.json").read_bytes() == config
    out["listing"] = sorted(p.name for p in d.iterdir()) + sorted("run/" + p.name for p in run.iterdir())
    print(json.dumps(out))
""")


def _no_tmpfs(reason: str) -> None:
    """Without root (or unshare) the real test cannot run: a failure on CI (any CI value but empty,
    0 or false, as .ci/skip.sh reads it), else a skip."""
    if os.environ.get("CI", "").strip().lower() not in ("", "0", "false"):
        pytest.fail(f"CI=true: the full-disk tmpfs test cannot run here: {reason}")
    pytest.skip(reason)


def test_a_real_full_tmpfs_loses_nothing(tmp_path):
    if os.geteuid() != 0:
        _no_tmpfs("mounting a tmpfs needs root")
    if shutil.which("unshare") is None:
        _no_tmpfs("no unshare(1) to make a private mount namespace")
    d = tmp_path / "small"
    d.mkdir()
    res = subprocess.run(["unshare", "--mount", "--propagation", "private", sys.executable, "-c", CHILD, str(d)],
                         capture_output=True, text=True, timeout=600, env=dict(os.environ, PYTHONPATH=str(SRC)))
    if res.returncode == 3 and res.stderr.startswith("mount failed"):
        _no_tmpfs(res.stderr.strip())
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["faults"] == 3, out
    assert out["errors"] == [
        f"{d / 'a.bin'}: could not write it (No space left on device, ENOSPC); the previous a.bin is unchanged",
        f"{d / 'm.safetensors'}: could not write it (No space left on device, ENOSPC); the previous m.safetensors is unchanged"]
    assert out["kept"] and out["model_kept"] and out["config_kept"], out
    run = d / "run"
    assert out["cli"]["rc"] == 2 and out["cli"]["stdout"] == ""
    assert out["cli"]["stderr"].splitlines() == [
        f"comfort-irl: error: {run / 'config.json.bak'}: could not write it (No space left on device, ENOSPC); "
        "the previous config.json.bak is unchanged"], out["cli"]
    # no temporary file anywhere: only what was written whole
    assert out["listing"] == ["a.bin", "filler", "m.json", "m.safetensors", "run",
                              "run/.lock", "run/config.json", "run/config.json.bak"], out["listing"]
