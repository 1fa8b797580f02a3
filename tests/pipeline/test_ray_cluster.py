"""On a real Ray cluster (``make test-ray``: a head and a worker on 127.0.0.1, RAY_ADDRESS set):
the quick profile's shaped stage and a 2-point sweep with ``--executor ray`` give the local
executor's results, and a stage started on one executor finishes on the other."""

import csv
import json
import os
import shutil
from pathlib import Path

import pytest

from comfort_irl.pipeline.cli import main
from comfort_irl.pipeline.config import load_pipeline_config, save_run_config
from comfort_irl.pipeline.manifest import run_stages
from comfort_irl.pipeline.stages import STAGE_NAMES, pipeline_stages

pytestmark = pytest.mark.ray
WALL = ("train_wall_s", "selected_wall_s")


@pytest.fixture(scope="module")
def cluster():
    address = os.environ.get("RAY_ADDRESS", "")
    if not address.startswith("127.0.0.1:"):
        pytest.fail("these tests need a Ray cluster on 127.0.0.1 in RAY_ADDRESS: run `make test-ray`")
    import ray

    ray.init(address=address, log_to_driver=False)
    nodes = [n for n in ray.nodes() if n["Alive"]]
    ray.shutdown()
    assert len(nodes) == 2 and {n["NodeManagerAddress"] for n in nodes} == {"127.0.0.1"}
    return address


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory, cluster):
    """The quick profile's experts, datasets and reward model, trained locally."""
    run = tmp_path_factory.mktemp("ray") / "quick"
    cfg = load_pipeline_config("quick")
    save_run_config(run, cfg)
    run_stages(run, pipeline_stages(cfg, progress=False, only=STAGE_NAMES[:3]), log=lambda s: None)
    return run


def _metrics(folder: Path) -> dict:
    out = {}
    for p in sorted(folder.glob("seed*.json")):
        out[p.stem] = {k: v for k, v in json.loads(p.read_text())["metrics"].items() if k not in WALL}
    return out


def test_shaped_stage_on_ray_equals_local_and_finishes_a_local_start(quick_run, tmp_path, capfd):
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    shutil.copytree(quick_run, local)
    shutil.copytree(quick_run, on_ray)
    assert main(["train-shaped", "--run", str(local), "--no-progress"]) == 0
    seeds = sorted(_metrics(local / "shaped"))
    assert seeds == ["seed100", "seed101"]
    # started locally: the first seed's record is there; Ray trains only the other one
    (on_ray / "shaped").mkdir()
    shutil.copy2(local / "shaped" / "seed100.json", on_ray / "shaped" / "seed100.json")
    capfd.readouterr()
    assert main(["train-shaped", "--run", str(on_ray), "--no-progress", "--executor", "ray"]) == 0
    err = capfd.readouterr().err
    assert "seed101: finished=" in err and "seed100: finished=" not in err
    assert _metrics(on_ray / "shaped") == _metrics(local / "shaped")
    assert (on_ray / "shaped" / "tb" / "seed101").is_dir()  # its TensorBoard curves, written on a Ray worker


GRID = """
name = "budget"
seeds = [100]
[axes]
"shaped.ddpg.total_env_steps" = [4000, 8000]
[set]
"controls.rewards" = ["learned"]
"controls.trainers" = ["constrained"]
"""


def test_two_point_sweep_on_ray_equals_local(quick_run, tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text(GRID)
    tables = {}
    for name, extra in (("local", []), ("ray", ["--executor", "ray"])):
        run = tmp_path / name
        shutil.copytree(quick_run, run)
        assert main(["sweep", "--run", str(run), "--grid", str(grid), "--no-progress", *extra]) == 0
        rows = list(csv.DictReader((run / "sweep" / "results.csv").open()))
        tables[name] = [{k: v for k, v in r.items() if k not in WALL} for r in rows]
    assert [r["shaped.ddpg.total_env_steps"] for r in tables["local"]] == ["4000", "8000"]
    assert tables["ray"] == tables["local"]


def test_expert_search_on_ray_accepts_the_local_experts(quick_run, tmp_path):
    """The quick profile's expert search as Ray tasks: the same accepted seeds and metrics as the
    fixture's local search (attempts above the K-th passing seed are stopped through STOP files)."""
    run = tmp_path / "experts"
    assert main(["train-experts", "--profile", "quick", "--out", str(run), "--no-progress", "--executor", "ray"]) == 0
    mine, local = (json.loads((d / "experts" / "summary.json").read_text()) for d in (run, quick_run))
    keep = ("seed", "max_abs_lat_acc_g", "max_abs_lat_acc_proxy_g", "distance_m", "time_s", "env_steps")
    assert [{k: e[k] for k in keep} for e in mine["accepted"]] == [{k: e[k] for k in keep} for e in local["accepted"]]
    assert mine["reached_k"] and mine["workers"] == 2
