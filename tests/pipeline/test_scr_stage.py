"""A pipeline stage over the SCR protocol: ``env.simulator = scr://HOST:PORT`` (the CLI's
``--simulator``) makes the generate stage drive an SCR server — here this package's own, on
loopback — and gives the same datasets as the built-in simulator, to the protocol's precision."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from handmade import write_handmade_experts  # noqa: E402

from comfort_irl.data.loader import load_irl_arrays
from comfort_irl.pipeline.config import load_pipeline_config
from comfort_irl.pipeline.stages import run_generate
from comfort_irl.scr.server import SCRServer, ServerConfig
from comfort_irl.sim.env import EnvConfig


def _server(num_cars: int, env_config: EnvConfig) -> SCRServer:
    rng = np.random.default_rng()
    for _ in range(50):
        base = int(rng.integers(20000, 60000))
        try:
            return SCRServer(ServerConfig(port=base, num_cars=num_cars, reply_timeout_s=5.0, client_timeout_s=60.0),
                             env_config=env_config).start()
        except OSError:
            continue
    raise RuntimeError("no free consecutive UDP ports")


def test_generate_over_scr_matches_builtin(tmp_path):
    builtin_run, scr_run = tmp_path / "builtin", tmp_path / "scr"
    for run in (builtin_run, scr_run):
        write_handmade_experts(run, 2)
    overrides = ["generate.episodes_per_model=1", "generate.figures=false"]
    run_generate(builtin_run, load_pipeline_config("quick", overrides=overrides), progress=False)
    srv = _server(num_cars=2, env_config=load_pipeline_config("quick").env)  # the profile's simulator set-up, served
    try:
        cfg = load_pipeline_config("quick", overrides=overrides, simulator=f"scr://127.0.0.1:{srv.ports[0]}")
        assert cfg.env.simulator.startswith("scr://") and cfg.experts.env == cfg.env
        run_generate(scr_run, cfg, progress=False)
    finally:
        srv.close()
    a, b = load_irl_arrays(builtin_run), load_irl_arrays(scr_run)
    assert a.num_expert == b.num_expert and a.num_baseline == b.num_baseline
    # SCR prints sensors with a few significant digits; the trajectories agree to that precision
    # tol: empirical, as tests/scr/test_scr_client_env.py's observations (within 150 units of the
    # 6th printed digit, 1.5e-4 to 1.5e-3 of a value): the printing's half unit plus its feedback
    # through the controllers over whole episodes; atol for sensors near 0
    np.testing.assert_allclose(b.expert_s, a.expert_s, rtol=1e-3, atol=2e-3)
    np.testing.assert_allclose(b.baseline_s[:200], a.baseline_s[:200], rtol=1e-3, atol=2e-3)  # tol: above
