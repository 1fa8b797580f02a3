"""``comfort-irl torcs build | export-track | serve | compare``: the command line of the TORCS bridge.

    comfort-irl torcs build [--dir DIR] [--torcs-src SRC]     # compile the robot, lay out DIR
    comfort-irl torcs export-track zcourse [--dir DIR]         # TOML -> DIR/data/tracks/comfort/
    comfort-irl torcs serve --track zcourse --port 3001 [--cars N] [--out RUN]
    comfort-irl torcs compare --run RUN [--torcs-run TRUN] [--no-drive]   # built-in vs TORCS -> RUN/torcs/

``serve`` exports the track, writes RUN/race.xml and runs ``torcs-bin -r`` (no display) with
everything it prints or writes under RUN (torcs.log, local/; with N > 1 cars one single-car
race per car under RUN/carI/, or ``--one-race`` for all cars on one road), starting a new race after each
race end (a client's ``(meta 1)``, or the end of the lap); it returns when interrupted
(Ctrl-C, SIGTERM) or after ``--duration`` seconds, and then no TORCS process is left.

``compare`` needs the run's configuration, experts and rollouts, so it lives at the pipeline
layer (``comfort_irl.pipeline.torcs_compare``); only its arguments are declared here, and the
pipeline's CLI runs it (this layer may not import the pipeline).
"""

from __future__ import annotations

import argparse
import json
import signal
import time
from pathlib import Path

__all__ = ["add_parser", "run"]


def add_parser(sub: argparse._SubParsersAction, port_type, track_type) -> None:
    p = sub.add_parser("torcs", help="TORCS 1.3.7 (Debian) driven by this project's SCR robot")
    tsub = p.add_subparsers(dest="torcs_command", required=True)
    dir_help = "local TORCS dir (default $XDG_DATA_HOME/comfort-irl/torcs)"

    b = tsub.add_parser("build", help="compile the comfort_scr robot against TORCS's headers into a local TORCS dir")
    b.add_argument("--dir", default=None, help=dir_help)
    b.add_argument("--torcs-src", default=None, help="TORCS 1.3.7 source tree (`apt-get source torcs`); default: "
                   "$TORCS_SRC, DIR/src/torcs-*, else apt-get source into DIR/src")
    b.add_argument("--no-fetch", action="store_true", help="do not run apt-get source when no source tree is found")

    e = tsub.add_parser("export-track", help="write a TOML track as a TORCS track into the local TORCS dir")
    e.add_argument("track", type=track_type, help="track name or track TOML file")
    e.add_argument("--dir", default=None, help=dir_help)

    s = tsub.add_parser("serve", help="run a headless TORCS race with N SCR cars on ports PORT, PORT+1, ...")
    s.add_argument("--track", type=track_type, default="zcourse", help="track name or TOML (exported first; default zcourse)")
    s.add_argument("--port", type=port_type, default=3001, help="UDP port of car 0; car i listens on port + i")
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
    c.add_argument("--port", type=port_type, default=3601, help="UDP port of the TORCS car (default 3601)")
    c.add_argument("--seed", type=int, default=0, help="rollout seed of expert k: seed + k, in both simulators (default 0)")


def run(args: argparse.Namespace) -> int:
    from .install import TorcsError, build_robot, load_install
    from .trackxml import export_track

    if args.torcs_command == "build":
        inst = build_robot(args.dir, args.torcs_src, fetch_source=not args.no_fetch)
        print(json.dumps({"dir": str(inst.root), "robot": str(inst.robot_so), "lib": str(inst.lib), "data": str(inst.data)}, indent=2))
        return 0
    if args.torcs_command == "export-track":
        inst = load_install(args.dir)
        path, layout = export_track(args.track, inst.data)
        print(json.dumps({"track": str(path), "course_m": layout.course_length_m, "loop_m": layout.loop_length_m,
                          "segments": [s.name for s in layout.segments]}, indent=2))
        return 0
    if args.torcs_command == "serve":
        from .race import TorcsServer, TorcsServerGroup

        if not 1 <= args.cars <= 10:
            raise ValueError(f"argument --cars: expected 1..10 (the robot has 10 instances), got {args.cars}")
        if args.port + args.cars - 1 > 65535:
            raise ValueError(f"argument --port/--cars: port + cars - 1 must be <= 65535, got {args.port} + {args.cars}")
        inst = load_install(args.dir)
        _, layout = export_track(args.track, inst.data)
        kind = TorcsServer if args.one_race or args.cars == 1 else TorcsServerGroup
        srv = kind(inst, Path(args.out), layout.name, port=args.port, cars=args.cars,
                   reply_timeout_ms=args.reply_timeout_ms, rolling_start_kmh=args.rolling_start)

        def _term(signum, frame):  # SIGTERM ends the command as Ctrl-C does
            raise KeyboardInterrupt

        old = signal.signal(signal.SIGTERM, _term)
        try:
            srv.start()
            print(f"TORCS race on {layout.name}: cars on 127.0.0.1:{args.port}..{args.port + args.cars - 1}; "
                  f"output under {args.out}", flush=True)
            deadline = None if args.duration is None else time.monotonic() + args.duration
            while deadline is None or time.monotonic() < deadline:
                if srv.failed:
                    raise TorcsError(srv.failed)
                time.sleep(0.1)
        except KeyboardInterrupt:
            pass
        finally:
            srv.stop()
            signal.signal(signal.SIGTERM, old)
        print(json.dumps({"races": srv.races, "exit_codes": srv.exit_codes}), flush=True)
        return 0
    if args.torcs_command == "compare":
        raise ValueError("torcs compare runs at the pipeline layer: call comfort_irl.pipeline.cli.main")
    raise ValueError(f"unknown torcs command {args.torcs_command!r}")
