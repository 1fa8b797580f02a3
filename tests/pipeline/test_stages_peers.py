"""The analyse stage's key covers RUN/peers/results.json (benchmarks/peers.py), so `comfort-irl
analyse` re-renders the report with its "Compared with other methods" section once it exists."""

from comfort_irl.pipeline.config import load_pipeline_config
from comfort_irl.pipeline.manifest import stage_key
from comfort_irl.pipeline.stages import pipeline_stages


def _keys(cfg, run):
    return {s.name: stage_key(s.config, []) for s in pipeline_stages(cfg, progress=False, run_dir=run)}


def test_peers_results_change_only_the_analyse_key(tmp_path):
    cfg = load_pipeline_config("quick")
    before = _keys(cfg, tmp_path)
    assert before == {s.name: stage_key(s.config, []) for s in pipeline_stages(cfg, progress=False)}
    (tmp_path / "peers").mkdir()
    (tmp_path / "peers" / "results.json").write_text('{"rows": []}')
    first = _keys(cfg, tmp_path)
    assert first["analyse"] != before["analyse"]
    assert {k: v for k, v in first.items() if k != "analyse"} == {k: v for k, v in before.items() if k != "analyse"}
    (tmp_path / "peers" / "results.json").write_text('{"rows": [1]}')
    assert _keys(cfg, tmp_path)["analyse"] not in (first["analyse"], before["analyse"])
