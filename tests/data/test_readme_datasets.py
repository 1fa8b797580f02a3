"""The dataset snippet of the README (and its copy in docs/extending.md), run as written against a
tiny generated run."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from comfort_irl.data.generate import GenerateConfig, generate_trajectories
from comfort_irl.rollout.comfort import ComfortConfig
from comfort_irl.data.minari_io import dataset_id

from toy_data_env import ToyVectorEnv

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
EXTENDING = ROOT / "docs" / "extending.md"


def _dataset_blocks(page: Path) -> list[str]:
    blocks = re.findall(r"```python\n(.*?)```", page.read_text(encoding="utf-8"), flags=re.S)
    return [b for b in blocks if "minari.load_dataset" in b]


@pytest.mark.parametrize("page", [README, EXTENDING], ids=lambda p: p.name)
def test_readme_dataset_snippet_runs_against_a_generated_run(page, tmp_path, monkeypatch, toy_policies):
    blocks = _dataset_blocks(page)
    assert len(blocks) == 1, f"expected one code block in {page.name} that loads the datasets"
    code = blocks[0]
    # The ids the README shows are the ones generation writes for the course it names.
    shown = set(re.findall(r'load_dataset\("([^"]+)"\)', code))
    assert shown == {dataset_id("expert", "zcourse"), dataset_id("baseline", "zcourse")}

    # the README's paths are relative to where the user ran `make quick`: runs/quick
    summary = generate_trajectories(tmp_path / "runs" / "quick", GenerateConfig(episodes_per_model=2, figures=False),
                                    ToyVectorEnv(4), comfort=ComfortConfig(), progress=False, policies=toy_policies, track="zcourse")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "elsewhere"))  # the snippet must set it; restored after
    ns: dict = {}
    exec(compile(code, str(page), "exec"), ns)
    assert ns["expert"].total_episodes == 4 == summary["episodes"]["expert"]
    assert ns["expert"].total_steps == summary["transitions"]["expert"]
    assert ns["baseline"].total_episodes == 4
    assert ns["arrays"].num_expert == summary["transitions"]["expert"]
    assert ns["arrays"].num_baseline == summary["transitions"]["baseline"]
