"""``--simulator torcs[:PORT]`` without TORCS: the option's parsing, the cars it asks for, that the
races it starts are stopped however the command ends, and the one-line errors. The run in a real
TORCS is tests/torcs/test_torcs_pipeline.py (the TORCS CI step)."""

from __future__ import annotations

import pytest

from comfort_irl.cli import torcs_session as torcs_sim
from comfort_irl.cli import main
from comfort_irl.pipeline.config import load_pipeline_config


@pytest.mark.parametrize("spec, port", [("torcs", 3001), ("torcs:3100", 3100), ("builtin", None),
                                        ("scr://127.0.0.1:3001", None), (None, None)])
def test_torcs_port(spec, port):
    assert torcs_sim.torcs_port(spec) == port


@pytest.mark.parametrize("spec", ["torcs:0", "torcs:70000", "torcs:x"])
def test_torcs_port_rejects(spec):
    with pytest.raises(ValueError, match="torcs:PORT"):
        torcs_sim.torcs_port(spec)


def test_cars_needed_is_the_widest_stage():
    cfg = load_pipeline_config("quick", overrides=["shaped.ddpg.num_envs=6"])
    assert cfg.experts.ddpg.num_envs == 4 and cfg.experts.k * cfg.generate.episodes_per_model <= 7
    assert torcs_sim.cars_needed(cfg) == 7  # 6 training envs + the evaluations' car
    paper = load_pipeline_config("paper")
    assert torcs_sim.cars_needed(paper) == 10  # generate drives K = 10 experts x M = 1 at once


class _FakeGroup:
    made: list["_FakeGroup"] = []

    def __init__(self, inst, run_dir, track, *, port, cars, reply_timeout_ms):
        self.args = (run_dir, track, port, cars, reply_timeout_ms)
        self.started = self.stopped = False
        _FakeGroup.made.append(self)

    def start(self):
        self.started = True
        return self

    def stop(self):
        self.stopped = True


@pytest.fixture
def fake_torcs(monkeypatch):
    import types

    from comfort_irl.torcs import install, race, trackxml

    _FakeGroup.made = []
    monkeypatch.setattr(install, "load_install", lambda root=None: types.SimpleNamespace(data="DATA"))
    monkeypatch.setattr(trackxml, "export_track", lambda track, data: (None, types.SimpleNamespace(name=track)))
    monkeypatch.setattr(race, "TorcsServerGroup", _FakeGroup)
    return _FakeGroup.made


def test_session_starts_the_races_and_stops_them_on_an_error(fake_torcs, tmp_path):
    cfg = load_pipeline_config("quick")
    with pytest.raises(RuntimeError, match="stage failed"):
        with torcs_sim.torcs_simulator(cfg, tmp_path, 3200, log=lambda line: None) as address:
            assert address == "scr://127.0.0.1:3200"
            raise RuntimeError("stage failed")
    (g,) = fake_torcs
    assert g.args == (tmp_path / "torcs", "zcourse", 3200, 5, torcs_sim.REPLY_TIMEOUT_MS)
    assert g.started and g.stopped


def test_too_many_envs_for_the_robot(fake_torcs, tmp_path):
    cfg = load_pipeline_config("quick", overrides=["experts.ddpg.num_envs=10"])
    with pytest.raises(ValueError, match="11 cars .* the robot has 10"):
        with torcs_sim.torcs_simulator(cfg, tmp_path, 3200):
            pass
    assert not fake_torcs


def test_cli_without_a_local_torcs_is_one_line(tmp_path, capsys):
    rc = main(["train-experts", "--profile", "quick", "--simulator", "torcs", "--torcs-dir", str(tmp_path / "none"),
               "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err
    assert err.startswith("comfort-irl: error: --simulator torcs: no robot at") and "comfort-irl torcs build" in err


def test_cli_rejects_a_bad_torcs_spec(capsys):
    assert main(["reproduce", "--simulator", "torcs:abc", "--out", "x"]) == 2
    assert "torcs:PORT" in capsys.readouterr().err


def test_config_shows_the_address_the_stages_drive(capsys):
    import json

    assert main(["config", "--profile", "quick", "--simulator", "torcs:3300"]) == 0
    assert json.loads(capsys.readouterr().out)["env"]["simulator"] == "scr://127.0.0.1:3300"
