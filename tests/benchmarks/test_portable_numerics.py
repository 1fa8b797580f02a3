"""benchmarks/portable_numerics.py's bookkeeping on a hand-made run: the digest of a network is
its tensors' bytes (a changed byte changes it, a rewrite of the same values does not), and
``compare --run`` names every artifact or comfort number that differs from the committed file."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from comfort_irl.io import save_model, write_json



@pytest.fixture(scope="module")
def pn(load_benchmark):
    return load_benchmark("portable_numerics")


def _run(root: Path, w: np.ndarray, lat: float) -> Path:
    """A run with one expert and one controls cell (its policy and its comfort numbers)."""
    save_model(root / "experts" / "expert_00", {"w": w, "b": np.zeros(2, np.float32)}, {"kind": "expert"})
    save_model(root / "controls" / "policy_kai_plain_seed100", {"w": w * 2}, {"kind": "policy"})
    write_json(root / "controls" / "kai_plain_seed100.json",
               {"metrics": {"max_lat_acc_g": lat, "max_lat_acc_proxy_g": 0.1, "success": True, "passed": True,
                            "selected_env_steps": 4000, "wall_s": 12.3}})
    write_json(root / "controls" / "summary.json", {"ignored": True})
    return root


def test_digests_follow_the_bytes_and_only_the_bytes(pn, tmp_path):
    w = np.arange(6, dtype=np.float32).reshape(2, 3)
    a = pn.run_digests(_run(tmp_path / "a", w, 0.2))
    assert set(a["experts"]) == {"expert_00"} and set(a["controls"]) == {"kai_plain_seed100"}
    assert a["controls"]["kai_plain_seed100"]["max_lat_acc_g"] == 0.2 and "wall_s" not in a["controls"]["kai_plain_seed100"]
    assert pn.run_digests(_run(tmp_path / "b", w.copy(), 0.2)) == a  # the same values written again
    w2 = w.copy()
    w2.view(np.uint32)[1, 2] ^= 1  # one bit of one weight: the last place of 5.0
    b = pn.run_digests(_run(tmp_path / "c", w2, 0.2))
    assert b["experts"]["expert_00"] != a["experts"]["expert_00"]
    assert b["controls"]["kai_plain_seed100"]["policy"] != a["controls"]["kai_plain_seed100"]["policy"]


def test_compare_names_each_difference_and_fails(pn, tmp_path, monkeypatch, capsys):
    w = np.arange(6, dtype=np.float32).reshape(2, 3)
    ref = tmp_path / "paper_portable.json"
    monkeypatch.setattr(pn, "DIGESTS", ref)
    monkeypatch.setattr(pn, "_machine", lambda mode: {"cpu_model": "test CPU"})
    assert pn.cmd_record(SimpleNamespace(run=str(_run(tmp_path / "a", w, 0.2)), out=None, profile="paper", set=[])) == 0
    capsys.readouterr()
    same = SimpleNamespace(run=str(_run(tmp_path / "b", w, 0.2)), out=None)
    assert pn.cmd_compare(same) == 0
    assert json.loads(capsys.readouterr().out)["same"] is True
    other = SimpleNamespace(run=str(_run(tmp_path / "c", w + 1, 0.25)), out=None)
    assert pn.cmd_compare(other) == 1
    got = json.loads(capsys.readouterr().out)
    assert got["same"] is False and got["differences"] == 3
    paths = sorted(d.split(":")[0] for d in got["first_differences"])
    assert paths == ["/controls/kai_plain_seed100/max_lat_acc_g", "/controls/kai_plain_seed100/policy", "/experts/expert_00"]


def test_the_digests_name_the_commit_that_made_the_run(pn, tmp_path):
    """record names the commit in the run's manifest (the code that trained it), not HEAD when it ends."""
    write_json(tmp_path / "manifest.json", {"stages": {"train-experts": {"code": {"commit": "abcdef0123456789", "dirty": False}}}})
    assert pn._run_commit(tmp_path) == "abcdef0"
    write_json(tmp_path / "manifest.json", {"stages": {}})
    assert pn._run_commit(tmp_path) is None
