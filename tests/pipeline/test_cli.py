import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from comfort_irl.config import ConfigError
from comfort_irl.cli import main
from comfort_irl.pipeline.config import PipelineConfig, load_pipeline_config, load_run_config, save_run_config
from comfort_irl.sim.track import load_track


def test_profiles_resolve_and_differ():
    paper = load_pipeline_config("paper")
    quick = load_pipeline_config("quick")
    assert paper.experts.k == 10 and paper.generate.expert_noise == 0.01 and paper.generate.baseline_noise == 0.2
    assert len(paper.shaped.seeds) >= 5
    assert quick.experts.k < paper.experts.k
    assert paper.irl.hidden == (24, 12, 6)  # the paper's 31-24-12-6-1 networks in both profiles
    assert quick.irl.hidden == (24, 12, 6)
    # the task is configured once; the expert search drives the same env
    assert quick.experts.env == quick.env
    # issue 22: both reported profiles run seeds 100-109; issue 31: on the discriminating trainer, with the
    # paper's plain one (and, on one frame, the constrained one) as columns and the 2 x 2 grid; the paper
    # profile keeps the paper's state and white noise, the history profile changes exactly those
    history = load_pipeline_config("history")
    reported = tuple(range(100, 110))
    for cfg in (paper, history):
        assert cfg.shaped.seeds == reported and cfg.controls.seeds == reported and cfg.shaped.trainer == "discriminating"
        assert cfg.grid.bounds == (0.1, 0.25) and "oracle" in cfg.grid.controls and "oracle" in cfg.controls.rewards
    assert (paper.env.frames, paper.generate.baseline_noise_process) == (1, "white")
    assert (history.env.frames, history.env.frame_encoding) == (2, "delta")
    assert (history.generate.baseline_noise, history.generate.baseline_noise_process,
            history.generate.baseline_noise_time_s) == (0.05, "hold", 0.5)
    assert history.controls.trainers == ("discriminating", "plain")
    assert paper.controls.trainers == ("constrained", "plain", "discriminating")
    assert quick.grid.bounds == ()  # the quick profile stays quick
    assert history.irl == paper.irl and history.experts.k == paper.experts.k


def test_overrides_and_unknown_keys(tmp_path):
    cfg = load_pipeline_config("quick", overrides=["experts.k=3", "env.target_speed_kmh=60"])
    assert cfg.experts.k == 3 and cfg.env.target_speed_kmh == 60.0 and cfg.experts.env.target_speed_kmh == 60.0
    with pytest.raises(ConfigError, match=r"experts: unknown key\(s\) \['kk'\]"):
        load_pipeline_config("quick", overrides=["experts.kk=3"])
    bad = tmp_path / "bad.toml"
    bad.write_text("[irl]\nlearning_rate = 0.1\n")
    with pytest.raises(ConfigError, match=r"bad.toml.*irl: unknown key\(s\) \['learning_rate'\]"):
        load_pipeline_config("paper", config_file=bad)
    with pytest.raises(ConfigError, match=r"simulator .tcp://x.: expected builtin or scr://HOST:PORT"):
        load_pipeline_config("paper", simulator="tcp://x")


def test_run_config_round_trip(tmp_path):
    cfg = load_pipeline_config("quick", overrides=["shaped.seeds=[7, 8]"])
    save_run_config(tmp_path, cfg)
    assert load_run_config(tmp_path) == cfg


def test_config_command_prints_json(capsys):
    assert main(["config", "--profile", "quick", "--set", "experts.k=4"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["profile"] == "quick" and data["experts"]["k"] == 4
    assert main(["config", "--describe"]) == 0
    assert "experts.k = 10" in capsys.readouterr().out


def test_stage_before_its_inputs_is_a_clear_error(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["config", "--profile", "quick"]) == 0
    capsys.readouterr()
    save_run_config(run, load_pipeline_config("quick"))
    assert main(["irl", "--run", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "stage 'train-experts' must be complete first" in err


def test_stage_on_a_run_without_config(tmp_path, capsys):
    assert main(["generate", "--run", str(tmp_path / "nothing")]) == 2
    assert "argument --run: expected a run directory" in capsys.readouterr().err
    assert not (tmp_path / "nothing").exists()
    (tmp_path / "empty").mkdir()
    assert main(["generate", "--run", str(tmp_path / "empty")]) == 2
    assert "expected a run directory with config.json, found none in" in capsys.readouterr().err


# --- every command-line error is one line -------------------------------------------------------

# (subcommand arguments, text the one error line must contain: the option and what was expected)
BAD_VALUES = [
    (["reproduce", "--profile", "nosuch", "--out", "{tmp}/r"], "argument --profile: expected history | paper | quick or the path of a profile .toml file, got 'nosuch'"),
    (["reproduce", "--profile", "{tmp}/missing.toml", "--out", "{tmp}/r"], "argument --profile: profile file"),
    (["reproduce", "--out", "{tmp}/a_file"], "argument --out: expected a directory to write into"),
    (["train-experts", "--profile", "quick", "--set", "experts.kk=3", "--out", "{tmp}/r"], "experts: unknown key(s) ['kk']"),
    (["train-experts", "--profile", "quick", "--set", "env.track=nosuch", "--out", "{tmp}/r"], "env.track = 'nosuch': expected a track name"),
    (["train-experts", "--profile", "quick", "--set", "experts.k=-1", "--out", "{tmp}/r"], "ExpertSearchConfig.k = -1: expected >= 1"),
    (["generate", "--run", "{tmp}/nothing"], "argument --run: expected a run directory, got"),
    (["irl", "--run", "{run}", "--set", "irl.max_epochs"], "argument --set: expected SECTION.KEY=VALUE"),
    (["irl", "--run", "{run}", "--set", "irl.nosuch=1"], "irl: unknown key(s) ['nosuch']"),
    (["train-shaped", "--run", "{run}", "--simulator", "tcp://x"], "argument --simulator: expected builtin, scr://HOST:PORT, torcs or torcs:PORT"),
    (["analyse", "--run", "{run}", "--config", "{tmp}/missing.toml"], "missing.toml: no such configuration file"),
    (["analyze", "--run", "{run}", "--set", "env.target_speed_kmh=-5"], "target_speed_kmh"),
    (["drive", "--out", "{tmp}/a_file"], "argument --out: expected a directory to write into"),
    (["drive", "--track", "nosuch"], "argument --track: expected a track name or track TOML file"),
    (["serve", "--port", "99999"], "argument --port: expected a UDP port, an integer in 0..65535 (0: the OS picks), got '99999'"),
    (["serve", "--port", "abc"], "argument --port: expected a UDP port"),
    (["serve", "--port", "65535", "--num-cars", "2"], "argument --port/--num-cars: car i listens on port + i"),
    (["serve", "--num-cars", "-2"], "argument --num-cars: expected an integer >= 1, got '-2'"),
    (["serve", "--track", "nosuch"], "argument --track: expected a track name or track TOML file"),
    (["serve", "--reply-timeout", "0"], "argument --reply-timeout: expected a finite number > 0, got '0'"),
    (["serve", "--target-speed", "nan"], "argument --target-speed: expected a finite number > 0"),
    (["serve", "--seed", "-1"], "argument --seed: expected an integer >= 0"),
    (["serve", "--port"], "argument --port: expected one argument"),
    (["config", "--profile", "nosuch"], "argument --profile: expected history | paper | quick"),
    (["config", "--profile", "quick", "--set", "experts.k=abc"], "experts.k"),
    (["tracks", "--speed", "0"], "argument --speed: expected a finite number > 0, got '0'"),
    (["tracks", "--track", "nosuch"], "argument --track: expected a track name or track TOML file"),
    (["tracks", "generate", "--out", "{tmp}/c.toml"], "the following arguments are required: --seed"),
    (["tracks", "generate", "--seed", "-3", "--out", "{tmp}/c.toml"], "argument --seed: expected an integer >= 0, got '-3'"),
    (["tracks", "generate", "--seed", "1", "--out", "{tmp}"], "argument --out: expected a file to write"),
    (["tracks", "generate", "--seed", "1", "--out", "{tmp}/c.toml", "--min-radius", "abc"], "argument --min-radius: expected a finite number > 0"),
    (["tracks", "generate", "--seed", "1", "--out", "{tmp}/c.toml", "--min-radius", "8"],
     "argument --min-radius: course bounds: min_radius_m must exceed width_m (12.0), got 8.0"),
    (["tracks", "generate", "--seed", "1", "--out", "{tmp}/c.toml", "--max-angle", "75"], "argument --max-angle: course bounds: max_angle_deg must be <="),
    (["tracks", "generate", "--seed", "1", "--out", "{tmp}/c.toml", "--length", "200"], "argument --length: course bounds: length_m must be >="),
    (["nosuch"], "argument command: invalid choice: 'nosuch'"),
]


@pytest.fixture
def cli_dirs(tmp_path):
    run = tmp_path / "run"
    save_run_config(run, load_pipeline_config("quick"))
    (tmp_path / "a_file").write_text("not a directory")
    return {"tmp": str(tmp_path), "run": str(run)}


@pytest.mark.parametrize("argv, expected", BAD_VALUES, ids=[" ".join(a[:2]) + f"-{i}" for i, (a, _) in enumerate(BAD_VALUES)])
def test_a_bad_value_is_one_error_line(argv, expected, cli_dirs, capsys):
    argv = [a.format(**cli_dirs) for a in argv]
    assert main(argv) == 2
    out = capsys.readouterr()
    lines = out.err.splitlines()
    assert len(lines) == 1, out.err
    assert lines[0].startswith("comfort-irl: error: ") and expected in lines[0], lines[0]
    assert "Traceback" not in out.err + out.out
    assert not (Path(cli_dirs["tmp"]) / "r").exists()  # nothing started
    assert not (Path(cli_dirs["tmp"]) / "c.toml").exists()  # nothing written


def test_every_subcommand_has_a_bad_value_test():
    subcommands = {"reproduce", "train-experts", "generate", "irl", "train-shaped", "analyse", "drive", "serve", "config", "tracks"}
    tested = {"analyse" if a[0] == "analyze" else a[0] for a, _ in BAD_VALUES}
    assert subcommands <= tested


def test_serve_with_a_bad_port_from_the_shell(tmp_path):
    """What a user types: one line on stderr, exit status 2, no traceback, nothing bound."""
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2] / "src"))
    res = subprocess.run([sys.executable, "-m", "comfort_irl.cli", "serve", "--port", "99999"],
                         capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 2
    assert res.stderr.splitlines() == ["comfort-irl: error: argument --port: expected a UDP port, an integer in 0..65535 "
                                       "(0: the OS picks), got '99999' (see `comfort-irl serve --help`)"]
    assert res.stdout == ""


def test_env_override_on_a_run(tmp_path, capsys):
    """--set env.KEY=VALUE on a run used to fail with "experts.env differs from env"."""
    run = tmp_path / "run"
    save_run_config(run, load_pipeline_config("quick"))
    assert main(["irl", "--run", str(run), "--set", "env.target_speed_kmh=60", "--no-progress"]) == 2
    assert "stage 'train-experts' must be complete first (not run yet)" in capsys.readouterr().err
    cfg = load_run_config(run)
    assert cfg.env.target_speed_kmh == 60.0 and cfg.experts.env.target_speed_kmh == 60.0


def test_errors_from_below_are_one_line_too(tmp_path, capsys):
    """A stage whose inputs are damaged: the loader's DatasetError, as one line naming the file."""
    run = tmp_path / "run"
    save_run_config(run, load_pipeline_config("quick"))
    (run / "manifest.json").write_text("{not json")
    assert main(["irl", "--run", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("comfort-irl: error: ") and "manifest.json: corrupt JSON" in err[0]


# --- comfort-irl tracks ----------------------------------------------------------------------------

def test_tracks_lists_each_course_with_its_floor(capsys):
    assert main(["tracks"]) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[2:]}
    assert {"zcourse", "multibend", "lane_change", "bend_r150_left"} <= set(rows)
    # name, length, width, R_min, floor at 80 km/h = (80/3.6)^2 / 500 / 9.80665, steps = 600 m / (80/3.6) / 0.02
    assert rows["zcourse"] == ["zcourse", "600.0", "12", "500", "0.101", "1350"]
    assert rows["straight"][3:5] == ["-", "0.000"]
    assert main(["tracks", "--speed", "40", "--json", "--track", "bend_r150_right"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["speed_kmh"] == 40.0 and [t["name"] for t in js["tracks"]] == ["bend_r150_right"]
    # tol: the command rounds floor_g to 4 decimals: half a unit in the last place
    assert js["tracks"][0]["floor_g"] == pytest.approx((40 / 3.6) ** 2 / 150 / 9.80665, abs=5e-5)


def test_tracks_generate_writes_the_seeds_course(tmp_path, capsys):
    a, b = tmp_path / "a.toml", tmp_path / "sub" / "b.toml"
    assert main(["tracks", "generate", "--seed", "4", "--out", str(a), "--length", "1500", "--min-radius", "250"]) == 0
    assert main(["tracks", "generate", "--seed", "4", "--out", str(b), "--length", "1500", "--min-radius", "250"]) == 0
    assert a.read_bytes() == b.read_bytes()
    assert "generated_seed4, 1500 m" in capsys.readouterr().out
    t = load_track(a)
    assert t.length_m == pytest.approx(1500.0) and t.min_radius_m >= 250.0
    # listed by its file, the course is named by its track name
    assert main(["tracks", "--json", "--track", str(a)]) == 0
    row = json.loads(capsys.readouterr().out)["tracks"][0]
    assert row["name"] == "generated_seed4" and row["file"] == str(a)
