"""The server as a process (``python -m comfort_irl.scr.server``, what ``comfort-irl serve``
runs): a client drives it, and ``--max-steps`` ends it."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from comfort_irl.scr.client_env import make_scr_env
from comfort_irl.scr.connection import free_udp_port
from comfort_irl.sim import EnvConfig


def test_server_process_serves_and_stops_after_max_steps():
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "comfort_irl.scr.server", "--port", str(port),
                             "--max-steps", "20", "--reply-timeout", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        env = make_scr_env(f"scr://127.0.0.1:{port}", EnvConfig(), connect_timeout_s=120.0)
        obs, _ = env.reset(seed=0)
        for _ in range(20):
            obs, _, te, tr, _ = env.step(np.zeros(1, np.float32))
            assert not (te or tr)
        env.close()
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, out
    assert f"udp://127.0.0.1:{port}" in out
