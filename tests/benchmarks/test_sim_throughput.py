"""benchmarks/sim_throughput.py --pair-dynamics runs: both set-ups of env.dynamics stepped in
adjacent blocks, one rate per set-up and a ratio per batch size, as JSON."""

from __future__ import annotations

import json
import math


def test_pair_dynamics_times_both_set_ups_at_every_batch_size(load_benchmark, capsys):
    st = load_benchmark("sim_throughput")
    out = st.main(["--pair-dynamics", "--rounds", "2", "--quick"])
    assert json.loads(capsys.readouterr().out)["vector_env"] == out["vector_env"]
    assert list(out["vector_env"]) == ["1", "64", "1024", "4096"] and out["rounds"] == 2
    for x in out["vector_env"].values():
        assert x["nominal_wall"] > 0 and x["torcs_wall"] > 0
        lo, hi = x["ratio_range"]
        assert lo <= x["ratio_torcs_over_nominal"] <= hi and math.isfinite(hi)
