"""The analyse stage's key covers each file other commands write for the report (REPORT_INPUTS:
transfer's and sweep's summaries, benchmarks/peers.py's results, torcs compare's comparison), so
`comfort-irl analyse` re-renders the report once one of them exists or changes, and no other
stage's key moves."""

import pytest

from comfort_irl.pipeline.config import load_pipeline_config
from comfort_irl.jobs.manifest import stage_key
from comfort_irl.pipeline.stages import REPORT_INPUTS, pipeline_stages


def _keys(cfg, run):
    return {s.name: stage_key(s.config, []) for s in pipeline_stages(cfg, progress=False, run_dir=run)}


@pytest.mark.parametrize("name, rel, first, second", [
    ("peers_results", "peers/results.json", '{"rows": []}', '{"rows": [1]}'),
    ("torcs_compare", "torcs/compare.json", '{"drive": null}', '{"drive": {}}'),
    ("transfer", "transfer/summary.json", '{"courses": []}', '{"courses": [1]}'),
    ("sweep", "sweep/summary.json", '{"points": []}', '{"points": [1]}'),
])
def test_a_report_input_changes_only_the_analyse_key(tmp_path, name, rel, first, second):
    assert REPORT_INPUTS[name] == rel
    cfg = load_pipeline_config("quick")
    before = _keys(cfg, tmp_path)
    assert before == {s.name: stage_key(s.config, []) for s in pipeline_stages(cfg, progress=False)}
    (tmp_path / rel).parent.mkdir()
    (tmp_path / rel).write_text(first)
    after = _keys(cfg, tmp_path)
    assert after["analyse"] != before["analyse"]
    assert {k: v for k, v in after.items() if k != "analyse"} == {k: v for k, v in before.items() if k != "analyse"}
    (tmp_path / rel).write_text(second)
    assert _keys(cfg, tmp_path)["analyse"] not in (after["analyse"], before["analyse"])
