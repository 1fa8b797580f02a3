import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from comfort_irl.io import ArtifactError
from comfort_irl.jobs.manifest import Manifest, Stage, run_stages


def _counting_stage(name, config, calls, depends=()):
    def run(run_dir: Path):
        calls.append(name)
        out = run_dir / f"{name}.txt"
        out.write_text(json.dumps(config))
        return [out.name], {"value": config.get("v")}

    return Stage(name, config, run, tuple(depends))


def _pipeline(calls, a=1, b=2, c=3):
    return [
        _counting_stage("a", {"v": a}, calls),
        _counting_stage("b", {"v": b}, calls, ["a"]),
        _counting_stage("c", {"v": c}, calls, ["b"]),
    ]


def test_second_run_skips_everything(tmp_path):
    calls = []
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    assert calls == ["a", "b", "c"]
    calls.clear()
    rep = run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    assert calls == []
    assert all(r["skipped"] for r in rep.values())


def test_changed_config_reruns_that_stage_and_downstream_only(tmp_path):
    calls = []
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    calls.clear()
    run_stages(tmp_path, _pipeline(calls, b=20), log=lambda s: None)
    assert calls == ["b", "c"]
    calls.clear()
    run_stages(tmp_path, _pipeline(calls, b=20, c=30), log=lambda s: None)
    assert calls == ["c"]


def test_missing_output_reruns(tmp_path):
    calls = []
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    (tmp_path / "b.txt").unlink()
    calls.clear()
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    assert calls == ["b", "c"]


def test_failure_keeps_completed_stages(tmp_path):
    calls = []

    def boom(run_dir):
        raise RuntimeError("disk full")

    stages = _pipeline(calls)
    stages[1] = Stage("b", {"v": 2}, boom, ("a",))
    with pytest.raises(RuntimeError):
        run_stages(tmp_path, stages, log=lambda s: None)
    m = Manifest.open(tmp_path)
    assert m.entry("a")["status"] == "complete"
    assert m.entry("b")["status"] == "failed" and "disk full" in m.entry("b")["error"]
    calls.clear()
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    assert calls == ["b", "c"]


def test_corrupt_manifest_names_file(tmp_path):
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(ArtifactError, match="manifest.json"):
        Manifest.open(tmp_path)
    (tmp_path / "manifest.json").write_text('{"foo": 1}')
    with pytest.raises(ArtifactError, match="not a comfort-irl manifest"):
        Manifest.open(tmp_path)


SCRIPT = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from comfort_irl.jobs.manifest import Stage, run_stages

    run_dir = Path(sys.argv[1])

    def make(name, sleep):
        def run(d):
            with open(d / "calls.log", "a") as fh:
                fh.write(name + "\\n")
            (d / f"{name}.started").write_text("")
            time.sleep(sleep)
            (d / f"{name}.out").write_text(name)
            return [f"{name}.out"], {}
        return run

    sleep_b = float(sys.argv[2])
    run_stages(run_dir, [Stage("a", {}, make("a", 0)), Stage("b", {}, make("b", sleep_b), ("a",))], log=lambda s: None)
    """
)


def test_killed_run_resumes_without_redoing_finished_stages(tmp_path):
    script = tmp_path / "pipe.py"
    script.write_text(SCRIPT)
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    proc = subprocess.Popen([sys.executable, str(script), str(run_dir), "60"])
    deadline = time.time() + 60
    while not (run_dir / "b.started").exists():
        assert time.time() < deadline and proc.poll() is None
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert Manifest.open(run_dir).entry("b")["status"] == "running"
    subprocess.run([sys.executable, str(script), str(run_dir), "0"], check=True, timeout=60)
    assert (run_dir / "calls.log").read_text().split() == ["a", "b", "b"]
    assert Manifest.open(run_dir).entry("b")["status"] == "complete"


def test_single_stage_requires_its_inputs(tmp_path):
    from comfort_irl.jobs.manifest import StageNotComplete

    calls = []
    with pytest.raises(StageNotComplete, match="stage 'a' must be complete first"):
        run_stages(tmp_path, _pipeline(calls), log=lambda s: None, targets=["c"])
    run_stages(tmp_path, _pipeline(calls)[:1], log=lambda s: None)
    run_stages(tmp_path, _pipeline(calls)[:2], log=lambda s: None, targets=["b"])
    assert calls == ["a", "b"]


# --- the manifest notices changed files -------------------------------------------------------


def _log():
    lines = []
    return lines, lines.append


def _ran(lines):
    """Stage names that ran, in order, from the log lines of ``run_stages``."""
    return [ln.split("]")[0][1:] for ln in lines if "] running" in ln]


def test_untouched_run_skips_everything_and_records_digests(tmp_path):
    calls = []
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    e = Manifest.open(tmp_path).entry("b")
    # b's own output, with the digest of its bytes; its input is a's output as a recorded it
    assert set(e["files"]) == {"b.txt"}
    assert e["files"]["b.txt"]["size"] == len('{"v": 2}')
    assert e["files"]["b.txt"]["sha256"] == hashlib.sha256(b'{"v": 2}').hexdigest()
    assert e["inputs"] == {"a.txt": {"size": 8, "sha256": hashlib.sha256(b'{"v": 1}').hexdigest()}}
    calls.clear()
    lines, log = _log()
    rep = run_stages(tmp_path, _pipeline(calls), log=log)
    assert calls == [] and all(r["skipped"] for r in rep.values())
    assert lines == [f"[{n}] complete with the same configuration: skipped (outputs and inputs unchanged)" for n in "abc"]


def test_truncated_output_reruns_the_stage_and_its_dependants(tmp_path):
    calls = []
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    (tmp_path / "b.txt").write_text('{"v"')
    calls.clear()
    lines, log = _log()
    run_stages(tmp_path, _pipeline(calls), log=log)
    assert calls == ["b", "c"]
    assert "[b] running (its output b.txt: size 8 → 4 bytes)" in lines
    assert "[c] running (b, which it reads, ran again)" in lines
    assert (tmp_path / "b.txt").read_text() == '{"v": 2}'  # b wrote it again
    calls.clear()
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    assert calls == []


def test_deleted_output_reruns_the_stage_and_its_dependants(tmp_path):
    calls = []
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    (tmp_path / "a.txt").unlink()
    calls.clear()
    lines, log = _log()
    run_stages(tmp_path, _pipeline(calls), log=log)
    assert calls == ["a", "b", "c"]
    assert "[a] running (its output a.txt: vanished)" in lines


def test_same_size_edit_is_found_by_its_digest_and_a_touch_is_not_a_change(tmp_path):
    calls = []
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    c = tmp_path / "c.txt"
    st = c.stat()
    os.utime(c, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # same bytes, new mtime
    calls.clear()
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    assert calls == []
    assert Manifest.open(tmp_path).entry("c")["files"]["c.txt"]["mtime_ns"] == st.st_mtime_ns + 10**9
    c.write_text('{"v": 4}')  # same size, other bytes
    os.utime(c, ns=(st.st_atime_ns, st.st_mtime_ns + 2 * 10**9))
    lines, log = _log()
    run_stages(tmp_path, _pipeline(calls), log=log)
    assert calls == ["c"]
    assert any(ln.startswith("[c] running (its output c.txt: content changed (sha256 ") and "same size" in ln for ln in lines)


def _dataset_stage(calls):
    """A stage whose output is a directory (as a Minari dataset is), then one that reads it."""
    def gen(run_dir: Path):
        calls.append("gen")
        d = run_dir / "datasets" / "ns" / "expert-v0"
        (d / "data").mkdir(parents=True, exist_ok=True)
        (d / "data" / "main_data.hdf5").write_bytes(b"x" * 100)
        (d / "episodes.json").write_text("[]")
        return ["datasets/ns/expert-v0"], {}

    def fit(run_dir: Path):
        calls.append("fit")
        (run_dir / "model.bin").write_bytes(b"m")
        return ["model.bin"], {}

    return [Stage("gen", {}, gen), Stage("fit", {}, fit, ("gen",))]


def test_directory_outputs_are_recorded_file_by_file(tmp_path):
    calls = []
    run_stages(tmp_path, _dataset_stage(calls), log=lambda s: None)
    e = Manifest.open(tmp_path).entry("gen")
    assert e["outputs"] == ["datasets/ns/expert-v0"]
    assert sorted(e["files"]) == ["datasets/ns/expert-v0/data/main_data.hdf5", "datasets/ns/expert-v0/episodes.json"]
    assert sorted(Manifest.open(tmp_path).entry("fit")["inputs"]) == sorted(e["files"])
    h5 = tmp_path / "datasets/ns/expert-v0/data/main_data.hdf5"
    h5.write_bytes(b"x" * 50)
    calls.clear()
    lines, log = _log()
    run_stages(tmp_path, _dataset_stage(calls), log=log)
    assert calls == ["gen", "fit"]
    assert "[gen] running (its output datasets/ns/expert-v0/data/main_data.hdf5: size 100 → 50 bytes)" in lines


def test_single_stage_command_after_an_input_was_truncated_names_the_file(tmp_path):
    """`comfort-irl irl --run RUN` after truncating the dataset: an error, not a skip."""
    from comfort_irl.jobs.manifest import StageNotComplete

    calls = []
    run_stages(tmp_path, _dataset_stage(calls), log=lambda s: None)
    (tmp_path / "datasets/ns/expert-v0/data/main_data.hdf5").write_bytes(b"x" * 10)
    calls.clear()
    with pytest.raises(StageNotComplete, match=r"stage 'gen' must be complete first \(its output "
                                               r"datasets/ns/expert-v0/data/main_data.hdf5: size 100 → 10 bytes\)"):
        run_stages(tmp_path, _dataset_stage(calls), log=lambda s: None, targets=["fit"])
    assert calls == []


def test_input_changed_by_an_earlier_command_reruns_the_reader(tmp_path):
    """a is re-run on its own (its output was edited) and writes other bytes; b and c, which read
    it, are not in that call, so the next full run must notice that b's input changed."""
    counter = []

    def a_run(run_dir: Path):
        counter.append(1)
        (run_dir / "a.txt").write_text(f"a written {len(counter)} time(s)")
        return ["a.txt"], {}

    calls = []
    stages = lambda: [Stage("a", {"v": 1}, a_run)] + _pipeline(calls)[1:]  # noqa: E731
    run_stages(tmp_path, stages(), log=lambda s: None)
    (tmp_path / "a.txt").write_text("edited by hand")
    run_stages(tmp_path, stages()[:1], log=lambda s: None, targets=["a"])
    assert (tmp_path / "a.txt").read_text() == "a written 2 time(s)"
    calls.clear()
    lines, log = _log()
    run_stages(tmp_path, stages(), log=log)
    assert calls == ["b", "c"]
    assert any(ln.startswith("[b] running (its input a.txt: content changed (sha256 ") and ln.endswith("since it ran)")
               for ln in lines), lines


def test_old_manifest_without_digests_is_trusted_then_digested(tmp_path):
    calls = []
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    data = json.loads((tmp_path / "manifest.json").read_text())
    for e in data["stages"].values():  # as a manifest written before file digests looks
        del e["files"], e["inputs"]
    (tmp_path / "manifest.json").write_text(json.dumps(data))
    calls.clear()
    lines, log = _log()
    run_stages(tmp_path, _pipeline(calls), log=log)
    assert calls == []
    assert lines[0] == "[a] complete with the same configuration: skipped (recorded without file digests: trusted; digests recorded now)"
    assert set(Manifest.open(tmp_path).entry("c")["files"]) == {"c.txt"}
    (tmp_path / "c.txt").write_text("")
    run_stages(tmp_path, _pipeline(calls), log=lambda s: None)
    assert calls == ["c"]


def test_an_output_a_stage_did_not_write_fails_it(tmp_path):
    def liar(run_dir):
        return ["never_written.txt"], {}

    with pytest.raises(ArtifactError, match="never_written.txt: listed as an output but does not exist"):
        run_stages(tmp_path, [Stage("a", {}, liar)], log=lambda s: None)
    assert Manifest.open(tmp_path).entry("a")["status"] == "failed"
