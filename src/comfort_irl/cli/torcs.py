"""``comfort-irl torcs build | export-track | serve | compare | fidelity``: TORCS 1.3.7 with this project's SCR robot.

    comfort-irl torcs build [--dir DIR] [--torcs-src SRC]     # compile the robot, lay out DIR
    comfort-irl torcs export-track zcourse [--dir DIR]         # TOML -> DIR/data/tracks/comfort/
    comfort-irl torcs serve --track zcourse --port 3001 [--cars N] [--out RUN]
    comfort-irl torcs compare --run RUN [--torcs-run TRUN] [--no-drive] [--shaped]   # built-in vs TORCS -> RUN/torcs/
    comfort-irl torcs fidelity --out DIR [--run RUN] [--programs A,B]    # open-loop programs in both -> DIR/fidelity.json
    comfort-irl torcs fit --out DIR [--no-write]                          # identify -> sim/torcs_fit.toml

build, export-track and serve are ``torcs.commands``; compare is ``experiments.torcs_compare``
(it needs the run's experts and rollouts), after which the report is refreshed; fidelity is
``experiments.torcs_fidelity``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .options import Command, port, track


def _arguments(p: argparse.ArgumentParser) -> None:
    tsub = p.add_subparsers(dest="torcs_command", required=True)
    dir_help = "local TORCS dir (default $XDG_DATA_HOME/comfort-irl/torcs)"

    b = tsub.add_parser("build", help="compile the comfort_scr robot against TORCS's headers into a local TORCS dir")
    b.add_argument("--dir", default=None, help=dir_help)
    b.add_argument("--torcs-src", default=None, help="TORCS 1.3.7 source tree (`apt-get source torcs`); default: "
                   "$TORCS_SRC, DIR/src/torcs-*, else apt-get source into DIR/src")
    b.add_argument("--no-fetch", action="store_true", help="do not run apt-get source when no source tree is found")

    e = tsub.add_parser("export-track", help="write a TOML track as a TORCS track into the local TORCS dir")
    e.add_argument("track", type=track, help="track name or track TOML file")
    e.add_argument("--dir", default=None, help=dir_help)

    s = tsub.add_parser("serve", help="run a headless TORCS race with N SCR cars on ports PORT, PORT+1, ...")
    s.add_argument("--track", type=track, default="zcourse", help="track name or TOML (exported first; default zcourse)")
    s.add_argument("--port", type=port, default=3001, help="UDP port of car 0; car i listens on port + i")
    s.add_argument("--cars", type=int, default=1, help="number of cars, 1..10 (default 1)")
    s.add_argument("--out", default="runs/torcs", help="run directory for race.xml, torcs.log, local/ (default runs/torcs)")
    s.add_argument("--dir", default=None, help=dir_help)
    s.add_argument("--reply-timeout-ms", type=float, default=10.0,
                   help="how long the robot waits for a client's controls before reusing the last ones (default 10, as scr_server)")
    s.add_argument("--rolling-start", type=float, default=80.0,
                   help="speed [km/h] the robot brings the car to by the start line before handing over (0: standing start on the grid)")
    s.add_argument("--one-race", action="store_true",
                   help="all cars in one race (they share the road, and a restart ends every car's episode); default: "
                        "one single-car race per car, as the pipeline's vector env needs")
    s.add_argument("--duration", type=float, default=None, help="stop after this many seconds (default: until interrupted)")

    c = tsub.add_parser("compare", help="the run's experts with the same noise seeds in the built-in env and in TORCS, "
                                        "and a TORCS run's Table III beside the run's: RUN/torcs/compare.json for the report")
    c.add_argument("--run", required=True, help="built-in run directory (config.json, experts/expert_XX)")
    c.add_argument("--torcs-run", default=None, help="a run reproduced on TORCS (its results.json): copy its Table III, "
                   "datasets, shaped stage and controls into compare.json")
    c.add_argument("--no-drive", action="store_true", help="do not drive (no TORCS needed): keep compare.json's existing "
                   "drive rows, add --torcs-run's numbers")
    c.add_argument("--dir", default=None, help=dir_help + "; built there with --torcs-src if it has no robot")
    c.add_argument("--torcs-src", default=None, help="TORCS 1.3.7 source tree, for building the robot when DIR has none")
    c.add_argument("--experts", type=int, default=10, help="the first N experts of RUN/experts (default 10)")
    c.add_argument("--port", type=port, default=3601, help="UDP port of the TORCS car (default 3601)")
    c.add_argument("--seed", type=int, default=0, help="rollout seed of expert k: seed + k, in both simulators (default 0)")
    c.add_argument("--shaped", action="store_true", help="also drive the shaped stage's reported policies, each as the "
                   "stage judged it (no noise, its training seed), in both simulators: the comfortable counts side by side")

    f = tsub.add_parser("fidelity", help="open-loop steering programs (steps, ramps, sines, a chirp, a run's experts' "
                                         "recorded commands) in both simulators: DIR/fidelity.json and fidelity.png")
    f.add_argument("--out", required=True, help="directory for fidelity.json, fidelity.png and the races' output")
    f.add_argument("--run", default=None, help="a run whose experts' recorded commands are programs too (its course and env)")
    f.add_argument("--experts", type=int, default=10, help="with --run: the first N experts (default 10)")
    f.add_argument("--programs", default=None, help="comma-separated program names (default: all)")
    f.add_argument("--dir", default=None, help=dir_help)
    f.add_argument("--port", type=port, default=3651, help="UDP port of the TORCS car (default 3651)")
    f.add_argument("--seed", type=int, default=0, help="reset seed in both simulators; expert k recorded with seed + k")
    f.add_argument("--dynamics", choices=["nominal", "torcs"], default=None,
                   help="the built-in simulator's set-up (EnvConfig.dynamics; default: the run's, else nominal)")

    fit = tsub.add_parser("fit", help="identify the built-in simulator against TORCS on the fidelity benchmark's fit "
                                      "programs: the handover, the clock, grip and rolling resistance -> sim/torcs_fit.toml")
    fit.add_argument("--out", required=True, help="directory for fit.json (every candidate's objective) and the race's output")
    fit.add_argument("--no-write", action="store_true", help="report the fit without writing sim/torcs_fit.toml")
    fit.add_argument("--dir", default=None, help=dir_help)
    fit.add_argument("--port", type=port, default=3671, help="UDP port of the TORCS car (default 3671)")



def _run(args: argparse.Namespace) -> int:
    from ..torcs import commands

    if args.torcs_command == "build":
        out = commands.build(args.dir, args.torcs_src, fetch_source=not args.no_fetch)
    elif args.torcs_command == "export-track":
        out = commands.export(args.track, args.dir)
    elif args.torcs_command == "serve":
        out = commands.serve(args.track, port=args.port, cars=args.cars, out=args.out, local_dir=args.dir,
                             reply_timeout_ms=args.reply_timeout_ms, rolling_start_kmh=args.rolling_start,
                             one_race=args.one_race, duration_s=args.duration, log=lambda line: print(line, flush=True))
        print(json.dumps(out), flush=True)
        return 0
    elif args.torcs_command == "fidelity":
        from ..experiments.torcs_fidelity import run_fidelity

        res = run_fidelity(args.out, run=args.run, experts=args.experts, local_dir=args.dir, port=args.port, seed=args.seed,
                           dynamics=args.dynamics,
                           programs=None if args.programs is None else [s for s in args.programs.split(",") if s],
                           log=lambda line: print(line, flush=True))
        print(json.dumps({"fidelity": str(Path(args.out) / "fidelity.json"), "summary": res["summary"],
                          "wall_s": res["wall_s"]}, indent=2))
        return 0
    elif args.torcs_command == "fit":
        from ..experiments.torcs_fit import run_fit

        res = run_fit(args.out, write=not args.no_write, local_dir=args.dir, port=args.port,
                      log=lambda line: print(line, flush=True))
        print(json.dumps({k: res[k] for k in ("handover_calls", "handover_speed_kmh", "vehicle", "objective_before",
                                                "objective", "wall_s")}, indent=2))
        return 0
    else:
        return _compare(args)
    print(json.dumps(out, indent=2))
    return 0


def _compare(args: argparse.Namespace) -> int:
    """Write compare.json (and the figure), then refresh the report when the analyse stage had run
    (compare.json is one of its inputs, so its key changed)."""
    from ..experiments.torcs_compare import COMPARE_JSON, run_compare
    from ..pipeline.config import load_run_config
    from ..pipeline.stages import refresh_report

    run = Path(args.run)
    res = run_compare(run, torcs_run=args.torcs_run, local_dir=args.dir, torcs_src=args.torcs_src, experts=args.experts,
                      port=args.port, seed=args.seed, drive=not args.no_drive, shaped=args.shaped, log=print)
    refreshed = refresh_report(run, load_run_config(run))
    tr = res["torcs_run"]
    print(json.dumps({"compare": str(run / COMPARE_JSON), "drive": (res["drive"] or {}).get("summary"),
                      "shaped": (res.get("shaped") or {}).get("summary"),
                      "torcs_run": tr and {"path": tr["path"], "table3_train": tr["table3"]["train"].get("indices_paper_convention")},
                      "report_refreshed": refreshed}, indent=2))
    return 0


def _writes_run(args: argparse.Namespace) -> Path | None:
    return Path(args.run) if args.torcs_command == "compare" else None  # build/export/serve write no run


COMMANDS = (Command("torcs", "TORCS 1.3.7 (Debian) driven by this project's SCR robot", _arguments, _run, _writes_run),)
