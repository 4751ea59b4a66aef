"""The `swarm` command: run swarms of robots, each its own process over Zenoh, sweep them over
network faults, and read what they left.

    swarm run [SCENARIO] [--out DIR] [--set KEY=VALUE ...]   launch a whole swarm
    swarm world --scenario FILE --run-id ID --out DIR [zenoh flags]   one world process
    swarm agent --id I --scenario FILE --run-id ID [zenoh flags]      one robot process
    swarm router --listen E [--connect E]                             a standalone router (a mesh)
    swarm check [SCENARIO] [--set ...]                        validate and print a scenario
    swarm sweep [SCENARIO] [--grid ...] | --suite stress       grids of runs, or the stress suite
    swarm credentials DIR --robots N                          per-identity credentials for runs by hand
    swarm certs DIR --robots N                                a CA and certificates, for --tls DIR
    swarm config router --run-id ID --credentials DIR --robots N   an external zenohd's config
    swarm plot RUN_DIR                                        redraw a run's figures
    swarm rerun RUN_DIR [--out FILE.rrd|spawn] [--connect|--serve|--save F|--stdout]
                                                              a rerun recording of a finished run
    swarm summarize RUN_DIR                                   rebuild summary.json from the record
    swarm bench qp [--iterations N] [--model M|all]           time the per-robot QP (per robot model)
    swarm report SWEEP_DIR                                    per-cell statistics over seeds, figures
    swarm bench models [--mode lockstep|realtime]             the robot-model runs as a table
    swarm bench equivalence [--duration S] [--jobs J]         inproc vs processes over 100 cells
    swarm bench lockstep [--transport zenoh,inproc]           lockstep speed, by transport
    swarm bench split [SCENARIO|ring:N|lattice:N] [--set K=V]  CPU per robot-step: controller, codec, transport, world
    swarm bench scale [--robots 5,10,20,30] [--rate 20,50] [--robots-per-process 1,10]   realtime health by size
    swarm bench soak [--minutes M]                            memory and CPU of a long run
    swarm bench trust [--cases C1,C2] [--repeat N]            faults and insider attacks: outcome and health
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from hocbf_swarm import scenario as scen
from hocbf_swarm.spec import Scenario

EPILOG = """examples:
  swarm run                                   the chapter 3 case study: a world and five robot processes
  swarm run swap_circle --set network.delay=100ms --set network.loss=30%
  swarm run crossing --set time.mode=lockstep --set time.transport=inproc   deterministic, in process
  swarm sweep --grid estimator=last,split_predict --grid network.delay=0ms,100ms --seeds 5
  swarm check case_study                      every key of a scenario, resolved, as JSON

`swarm COMMAND --help` for each command; the manual is in docs/ (the README says where to start)."""

SWEEP_HELP = """Run a grid of scenario variants, several swarms side by side, one table row per run.

    swarm sweep [SCENARIO] --grid KEY=V1,V2,... [--grid ...] [--seeds N] [--jobs J] [--out DIR]
    swarm sweep --suite stress [--scenarios A,B] [--networks A,B] [--configs A,B] [--seeds N]

KEY is any dotted scenario key, as --set takes it: network.delay (50ms), network.loss (20%),
network.jitter, network.loss_model, estimator (last, zero, split, robust, predict,
split_predict), control.barrier (hocbf, braking, backup), control.margin (metres or auto),
control.gamma, robots.sensing_radius, robots.model, time.mode (lockstep, realtime), seed, ...
`swarm check SCENARIO` prints every key of a scenario with its resolved value.

Without --grid: network.delay = 0, 50, 100, 200 ms x network.loss = 0, 20, 50 % x the five
estimators last, zero, split, robust, predict, on swap_circle. Every cell runs in lockstep and
in process (time.transport = inproc: the same trajectories as over processes; --verify F
re-runs a fraction over processes and fails if one differs), with robots.start_jitter = 0.05 m
so that seeds move the starts; --set and --grid add to these defaults and change one only by
naming its key (--set time.mode=realtime). The effective modes are printed at the start and
written to sweep.json. With --seeds N every cell runs seeds 0..N-1.

Each cell is a complete run in DIR/runs/<cell>/; a cell already completed is not run again (an
interrupted sweep resumes; runs that other code made are named on stderr and in sweep.json's
reused_runs, and a new --out runs them again). DIR/results.csv and results.parquet hold one row per run (the grid
values as resolved, the seed, the metrics: collisions, min_h_robot, goals_reached,
time_to_goal_*, qp_infeasible_steps, u_hat_error_*, the measured share loss and delay, ...);
DIR/cells.csv the collision probability per cell with a Wilson 95 % interval over seeds;
figures per estimator. `swarm report DIR` redraws them.

With --suite (scenarios/NAME/suite.toml: scenarios x networks x configurations x seeds) the
cells also run lockstep in process unless --set names time.transport or time.mode=realtime;
--verify F re-checks a fraction over processes as above."""


def _scenario_args(p: argparse.ArgumentParser, positional: bool) -> None:
    if positional:
        p.add_argument("scenario", nargs="?", default=None,
                       help="scenario TOML file or built-in name (default: the chapter 3 case study)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scenario key by dotted path, e.g. --set robots.d_safe=0.4 (repeatable)")


def _security_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--credentials", type=Path, default=None, metavar="FILE",
                   help="this process's credentials (swarm credentials DIR; default: $SWARM_CREDENTIALS); "
                        "required unless the scenario's security.mode is off")
    p.add_argument("--tls", type=Path, default=None, metavar="DIR", help="mTLS with the certificates in DIR")


def build_parser(rerun_flags: bool = False) -> argparse.ArgumentParser:
    from hocbf_swarm.protocol.session import add_zenoh_args

    parser = argparse.ArgumentParser(prog="swarm", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="launch the world and every robot as separate processes")
    _scenario_args(run, positional=True)
    run.add_argument("--out", type=Path, default=None,
                     help="run directory (default: runs/<time>-<scenario>/ under the current directory)")
    run.add_argument("--quiet", action="store_true", help="no progress and no summary on the terminal")
    run.add_argument("--rerun", default=None, metavar="FILE.rrd|spawn",
                     help="record a rerun view to FILE.rrd, or spawn a viewer (in process as over processes)")
    run.add_argument("--run-id", default=None, help="key-expression scope (default: a fresh random id)")
    run.add_argument("--listen", default=None, metavar="ENDPOINT",
                     help="the world's router endpoint (default: tcp/127.0.0.1:<free port>)")
    run.add_argument("--tls", type=Path, default=None, metavar="DIR",
                     help="mTLS with the certificates in DIR (swarm certs DIR; made there if missing)")
    run.add_argument("--fail-degraded", action="store_true",
                     help="exit 5 if the run's health verdict is degraded (summary.json 'health'), "
                          "for scripts and CI that must not take a bent run for a result")

    world = sub.add_parser("world", help="run the world process alone")
    world.add_argument("--scenario", required=True, help="scenario file (TOML, or a run's scenario.json)")
    _scenario_args(world, positional=False)
    world.add_argument("--run-id", required=True, help="key-expression scope shared by the run's processes")
    world.add_argument("--out", type=Path, required=True, help="run directory to write")
    world.add_argument("--rerun", default=None, metavar="FILE.rrd|spawn",
                       help="record a rerun view to FILE.rrd, or spawn a viewer (in process as over processes)")
    _security_args(world)
    add_zenoh_args(world, default_mode="router")

    agent = sub.add_parser("agent", help="run one robot process (or several robots in one: --ids)")
    who = agent.add_mutually_exclusive_group(required=True)
    who.add_argument("--id", type=int, help="robot index in the scenario (0-based)")
    who.add_argument("--ids", default=None, metavar="RANGES",
                     help="host several robots in this process, e.g. 0-49 or 0,2,5: each with its own session, "
                          "keys, credentials and links (agents/host.py)")
    agent.add_argument("--scenario", required=True, help="scenario file (TOML, or a run's scenario.json)")
    _scenario_args(agent, positional=False)
    agent.add_argument("--run-id", required=True, help="key-expression scope shared by the run's processes")
    agent.add_argument("--credentials", type=Path, action="append", default=None, metavar="FILE",
                       help="this robot's credentials (swarm credentials DIR; default: $SWARM_CREDENTIALS); with "
                            "--ids one --credentials per robot, in the order of the ids; required unless the "
                            "scenario's security.mode is off")
    agent.add_argument("--tls", type=Path, default=None, metavar="DIR", help="mTLS with the certificates in DIR")
    add_zenoh_args(agent, default_mode="client")

    router = sub.add_parser("router", help="a standalone Zenoh router (routers that --connect form a mesh)")
    router.add_argument("--credentials", type=Path, default=None, metavar="FILE",
                        help="this router's credentials (swarm credentials DIR --robots N --routers M writes "
                             "router-K.json): it authenticates whoever connects and enforces the run's ACL; "
                             "without it the router is open (for security.mode = off)")
    router.add_argument("--run-id", default=None, help="the run whose ACL to enforce (with --credentials)")
    router.add_argument("--robots", type=int, default=None, help="the run's robot count (with --credentials)")
    router.add_argument("--routers", type=int, default=None, help="the mesh's router count (with --credentials)")
    router.add_argument("--tls", type=Path, default=None, metavar="DIR", help="mTLS with the certificates in DIR")
    add_zenoh_args(router, default_mode="router")

    creds = sub.add_parser("credentials", help="write per-identity credentials (0600) for runs by hand")
    creds.add_argument("dir", type=Path, help="where to write world.json, robot-K.json and dictionary.txt")
    creds.add_argument("--robots", type=int, required=True, help="the run's robot count")
    creds.add_argument("--routers", type=int, default=0, help="standalone routers of a mesh (swarm router)")
    certs = sub.add_parser("certs", help="write a CA and one certificate per identity, for --tls")
    certs.add_argument("dir", type=Path, help="where to write ca.pem and <identity>.pem/.key")
    certs.add_argument("--robots", type=int, required=True, help="the run's robot count")
    certs.add_argument("--host", action="append", default=[],
                       help="another name or address the world (and the routers) are reached by")
    certs.add_argument("--routers", type=int, default=0, help="standalone routers of a mesh: router-K.pem/.key")
    config = sub.add_parser("config", help="print configuration for an external Zenoh router")
    config_sub = config.add_subparsers(dest="config", required=True)
    router = config_sub.add_parser("router", help="a zenohd config with the run's authentication and ACL")
    router.add_argument("--run-id", required=True, help="the run whose keys the ACL scopes")
    router.add_argument("--credentials", type=Path, required=True, metavar="DIR",
                        help="the directory swarm credentials wrote (its dictionary.txt)")
    router.add_argument("--robots", type=int, required=True, help="the run's robot count")
    router.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="an endpoint for the router to listen on (repeatable; default tcp/0.0.0.0:7447)")

    check = sub.add_parser("check", help="validate a scenario and print it resolved, as JSON")
    _scenario_args(check, positional=True)
    sub.add_parser("schema", help="print a JSON Schema of scenario files (for editors: keys, types, defaults, "
                   "the spec's comments)")

    sweep = sub.add_parser("sweep", help="run a grid of swarms side by side; one table row per run",
                           description=SWEEP_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    sweep.add_argument("scenario", nargs="?", default=None,
                       help="scenario file or built-in name (default: swap_circle)")
    sweep.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                       help="a dotted scenario key and its values (repeatable; default: delay x loss x "
                            "estimator)")
    sweep.add_argument("--seeds", type=int, default=None,
                       help="seeds 0..N-1 per cell (default 1; with --suite, the suite's own)")
    sweep.add_argument("--suite", default=None, metavar="NAME",
                       help="run a named suite (scenarios/NAME/suite.toml, e.g. stress) instead of one scenario")
    sweep.add_argument("--scenarios", default=None, metavar="A,B", help="with --suite: only these scenarios")
    sweep.add_argument("--networks", default=None, metavar="A,B", help="with --suite: only these network conditions")
    sweep.add_argument("--configs", default=None, metavar="A,B", help="with --suite: only these configurations")
    sweep.add_argument("--jobs", type=int, default=max(1, (os.cpu_count() or 2) // 2),
                       help="swarms run side by side (default: half the CPUs)")
    sweep.add_argument("--out", type=Path, default=None, help="sweep directory (default: sweeps/<time>/)")
    sweep.add_argument("--executor", choices=("local", "dask"), default="local",
                       help="where cells run: a pool of --jobs workers here (default), or a Dask cluster "
                            "(pip install 'hocbf-swarm[cluster]'; workers: dask worker ADDR --nthreads 1)")
    sweep.add_argument("--scheduler", default=None, metavar="ADDR",
                       help="with --executor dask: the scheduler, e.g. tcp://10.0.0.5:8786 (default: a local "
                            "cluster of --jobs workers)")
    sweep.add_argument("--verify", type=float, default=0.0, metavar="F",
                       help="after the sweep, re-run a random fraction F of its cells over processes (Zenoh "
                            "lockstep) and fail if any trajectory differs (for cells run with time.transport=inproc)")
    sweep.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                       help="fixed overrides for every cell (default with the default grid: time.mode=lockstep, "
                            "time.transport=inproc)")

    summ = sub.add_parser("summarize", help="rebuild a run's summary.json from its record (after a crash)")
    summ.add_argument("run_dir", type=Path, help="a run directory whose world died without its summary")
    summ.add_argument("--status", default="crashed", help="the status to record (default: crashed)")

    report = sub.add_parser("report", help="a sweep's per-cell statistics (collision probability with a 95 %% "
                            "interval over seeds) and figures, from its results alone")
    report.add_argument("sweep_dir", type=Path, help="a directory `swarm sweep` wrote (its results.csv)")
    plot = sub.add_parser("plot", help="redraw the figures of a run directory")
    plot.add_argument("run_dir", type=Path, help="a run directory (its scenario.json and timeseries/)")

    rerun = sub.add_parser("rerun", help="build a rerun recording from a finished run's record (old runs too)")
    rerun.add_argument("run_dir", type=Path, help="a run directory (its scenario.json and timeseries/)")
    rerun.add_argument("--out", default=None, metavar="FILE.rrd|spawn",
                       help="where to write it (default RUN_DIR/recording.rrd), or spawn a viewer")
    if rerun_flags:  # rerun's own script flags (--connect, --serve, --save, --stdout): importing rerun costs time
        import rerun as rr

        rr.script_add_args(rerun)

    bench = sub.add_parser("bench", help="benchmarks (timing, not tests)")
    bench_sub = bench.add_subparsers(dest="bench", required=True)
    qp = bench_sub.add_parser("qp", help="per-robot QP update+solve time, 5 neighbours, 2 boxes, 4 walls")
    qp.add_argument("--iterations", type=int, default=5000, help="QP solves to time (default 5000)")
    qp.add_argument("--model", default=None,
                    help="robot model(s), comma-separated or 'all': the per-model table (models/) instead")
    split = bench_sub.add_parser("split", help="where an in-process lockstep run's CPU goes per robot-step: "
                                 "controller, codec, transport, world (under cProfile)")
    split.add_argument("scenario", nargs="?", default="stress/swap16",
                       help="a scenario name or file, or ring:N / lattice:N (bench lockstep's layouts with N "
                            "robots, 5 s); default stress/swap16")
    split.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                       help="a scenario override (repeatable), e.g. --set duration_s=4")
    codec = bench_sub.add_parser("codec", help="encode/decode us per message: the reference codec (msgpack) "
                                 "against the default (msgspec's typed decoding), pair by pair")
    codec.add_argument("--iterations", type=int, default=2000, help="calls per timing (default 2000)")
    central = bench_sub.add_parser("central", help="centralized QP vs distributed per-robot QPs, per step")
    central.add_argument("--robots", default="5,20,50,100", help="comma-separated robot counts")
    scale = bench_sub.add_parser("scale", help="how many robots stay healthy in realtime (robots per process K)")
    scale.add_argument("--robots", default="5,10,20,30", help="comma-separated robot counts")
    scale.add_argument("--rate", default="20,50", help="comma-separated control rates (Hz)")
    scale.add_argument("--robots-per-process", default="1", help="comma-separated K values (launch.robots_per_process)")
    scale.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default 10)")
    scale.add_argument("--layout", default="ring", help="comma-separated layouts: ring (all meet in the middle), "
                       "lattice (pairs swapping on a grid, constant density)")
    scale.add_argument("--share-scope", default="all", help="comma-separated network.share_scope values: all, cells")
    scale.add_argument("--mode", choices=["realtime", "lockstep"], default="realtime",
                       help="time.mode of the runs (default realtime)")
    scale.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="a scenario override for every run, e.g. world.wake_period_s=0.01 (repeatable)")
    flood = bench_sub.add_parser("flood", help="a default run with one extra session flooding junk (auth on/off)")
    flood.add_argument("--rates", default="0,2000,10000,40000", help="junk messages per second (comma-separated)")
    flood.add_argument("--duration", type=float, default=15.0, help="simulated seconds per run (default 15)")
    trust = bench_sub.add_parser("trust", help="faults and insider attacks against realtime runs: exit, goals, "
                                 "collisions, genuine messages refused, health verdict")
    trust.add_argument("--cases", default="", help="comma-separated cases (default all): " +
                       ", ".join(["world_stop_4s", "loaded_host", "forged_pid_hello", "robot_stop_3s",
                                  "insider_big_acts", "insider_pull", "insider_ghost", "insider_pull_sensed",
                                  "insider_ghost_sensed"]))
    trust.add_argument("--repeat", type=int, default=1, help="runs per case (default 1)")
    trust.add_argument("--python", default=None, help="the interpreter whose hocbf_swarm runs the swarms "
                       "(an older checkout's venv: the 'before' of a comparison; default this one)")
    trust.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                       help="a scenario override for every case's run, after the case's own (repeatable), "
                       "e.g. --set world.command_lease_s=0.1")
    soak = bench_sub.add_parser("soak", help="a long default run: RSS and CPU of every process over time")
    soak.add_argument("--minutes", type=float, default=10.0, help="wall (= simulated) minutes (default 10)")
    soak.add_argument("--every", type=float, default=60.0, help="seconds between RSS readings (default 60)")
    equivalence = bench_sub.add_parser("equivalence", help="in process vs over processes: the same trajectory in "
                                       "every scenario x network x estimator cell")
    equivalence.add_argument("--duration", type=float, default=6.0, help="simulated seconds per run (default 6)")
    equivalence.add_argument("--jobs", type=int, default=1, help="runs side by side (default 1)")
    bench_models = bench_sub.add_parser("models", help="the robot-model runs (tests/test_model_runs.py) as a table")
    bench_models.add_argument("--mode", default="lockstep", choices=("lockstep", "realtime"),
                              help="time.mode of the runs (default lockstep)")
    ls = bench_sub.add_parser("lockstep", help="lockstep speed (simulated s per wall s) for N robots")
    ls.add_argument("--repeat", type=int, default=1, help="runs of each robot count, interleaved; prints the median")
    ls.add_argument("--robots", default="5,20", help="comma-separated robot counts (default 5,20)")
    ls.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default 10)")
    ls.add_argument("--transport", default="zenoh",
                    help="zenoh, inproc or both (comma-separated): run each, side by side (default zenoh)")
    ls.add_argument("--layout", default="ring", choices=("ring", "lattice"),
                    help="ring: N robots swapping across a circle (default); lattice: pairs on a grid")
    ls.add_argument("--python", default=None, help="an older checkout's interpreter: its code runs each case "
                    "in turn with this one, and the speed ratios are printed (a before/after from one sitting)")
    ls.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="a scenario override for every run (repeatable)")
    ls.add_argument("--against-set", dest="against", action="append", default=[], metavar="KEY=VALUE",
                    help="run each case again with this override too, in turn, and print the speed ratios "
                    "(e.g. --against-set control.core=compiled; repeatable)")
    bs = bench_sub.add_parser("sweep", help="a sweep's runs per minute, and the default sweep at 20 seeds at that rate")
    bs.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="the sweep's grid (default: the default sweep's, 60 cells)")
    bs.add_argument("--seeds", type=int, default=1, help="seeds per cell (default 1)")
    bs.add_argument("--jobs", type=int, default=2, help="cells side by side (default 2)")
    bs.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="a scenario override for every cell (repeatable)")
    bs.add_argument("--executor", choices=("local", "dask"), default="local", help="as swarm sweep's")
    bs.add_argument("--repeat", type=int, default=1, help="rounds, each code in turn (default 1)")
    bs.add_argument("--python", default=None, help="an older checkout's interpreter: it runs the same sweep in "
                    "turn with this one, and the wall-time ratios are printed")
    return parser


def _choices(text: str, allowed: tuple[str, ...], flag: str) -> list[str]:
    """A comma-separated list of choices, each checked (a typo is named, not run)."""
    items = [x.strip() for x in text.split(",") if x.strip()]
    bad = [x for x in items if x not in allowed]
    if bad or not items:
        raise SystemExit(f"swarm bench scale: {flag} takes {', '.join(allowed)} (got {text!r})")
    return items


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(rerun_flags=bool(argv) and argv[0] == "rerun").parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s",
                        stream=sys.stderr)
    try:
        if args.command == "bench":
            from hocbf_swarm.bench import main_central, main_flood, main_lockstep, main_qp

            if args.bench == "soak":
                from hocbf_swarm.soak import main_soak

                return main_soak(args.minutes, args.every)
            if args.bench == "equivalence":
                from hocbf_swarm.bench_models import main_equivalence

                return main_equivalence(args.duration, args.jobs)
            if args.bench == "models":
                from hocbf_swarm.bench_models import main_model_runs

                return main_model_runs(args.mode)
            if args.bench == "scale":
                from hocbf_swarm.bench_scale import main_scale

                return main_scale([int(x) for x in args.robots.split(",")], [float(x) for x in args.rate.split(",")],
                                  [int(x) for x in args.robots_per_process.split(",")], args.duration,
                                  _choices(args.layout, ("ring", "lattice"), "--layout"),
                                  _choices(args.share_scope, ("all", "cells"), "--share-scope"), args.mode, args.set)
            if args.bench == "flood":
                return main_flood([float(x) for x in args.rates.split(",")], args.duration)
            if args.bench == "trust":
                from hocbf_swarm.bench_trust import CASES, main_trust

                picked = [c for c in args.cases.split(",") if c]
                unknown = sorted(set(picked) - set(CASES))
                if unknown:
                    print(f"error: --cases: unknown {unknown}; known: {', '.join(CASES)}", file=sys.stderr)
                    return 2
                return main_trust(picked or None, args.repeat, args.python, args.sets)
            if args.bench == "central":
                return main_central([int(x) for x in args.robots.split(",")])
            if args.bench == "codec":
                from hocbf_swarm.bench_codec import main_codec

                return main_codec(max(1, args.iterations))
            if args.bench == "split":
                from hocbf_swarm.bench_split import main_split

                try:
                    return main_split(args.scenario, args.sets)
                except ValueError as exc:  # a bad ring:N / lattice:N, or a bad --set on a layout
                    print(f"error: {exc}", file=sys.stderr)
                    return 2
            if args.bench == "sweep":
                from hocbf_swarm.bench_sweep import main_sweep

                sweep_args = ["--jobs", str(args.jobs), "--seeds", str(args.seeds)]
                sweep_args += [f"--grid={g}" for g in args.grid] + [f"--set={o}" for o in args.overrides]
                if args.executor != "local":  # an older checkout may not know the flag
                    sweep_args += ["--executor", args.executor]
                return main_sweep(sweep_args, args.repeat, args.python)
            if args.bench == "lockstep":
                transports = tuple(t for t in args.transport.split(",") if t)
                if not set(transports) <= {"zenoh", "inproc"}:
                    print(f"error: --transport takes zenoh and/or inproc, got {args.transport!r}", file=sys.stderr)
                    return 2
                return main_lockstep([int(x) for x in args.robots.split(",")], args.duration, args.repeat, transports,
                                     args.python, args.layout, args.overrides, args.against)
            if args.model:
                from hocbf_swarm.bench_models import main_model_qp
                from hocbf_swarm.models.config import known_models

                names = known_models() if args.model == "all" else args.model.split(",")
                return main_model_qp(names, min(args.iterations, 3000))
            return main_qp(args.iterations)
        if args.command == "report":
            from hocbf_swarm.report import report

            return report(args.sweep_dir)
        if args.command == "sweep":
            from hocbf_swarm.rundirs import new_sweep_dir
            from hocbf_swarm.sweep import run_sweep

            if (args.seeds is not None and args.seeds < 1) or args.jobs < 1:
                print("error: --seeds and --jobs must be >= 1", file=sys.stderr)
                return 2
            if not 0.0 <= args.verify <= 1.0:
                print("error: --verify takes a fraction in [0, 1]", file=sys.stderr)
                return 2
            if args.scheduler and args.executor != "dask":
                print("error: --scheduler goes with --executor dask", file=sys.stderr)
                return 2
            out = args.out or new_sweep_dir()
            if args.suite:
                from hocbf_swarm.suite import run_suite

                if args.scenario:
                    print("error: give a scenario or --suite, not both", file=sys.stderr)
                    return 2
                split = lambda text: [x.strip() for x in text.split(",") if x.strip()] if text else None  # noqa: E731
                return run_suite(args.suite, out, args.jobs, split(args.scenarios), split(args.networks),
                                 split(args.configs), args.seeds, args.grid, args.overrides, args.verify,
                                 args.executor, args.scheduler)
            if args.scenarios or args.networks or args.configs:
                print("error: --scenarios, --networks and --configs go with --suite", file=sys.stderr)
                return 2
            return run_sweep(args.scenario, args.grid, args.seeds or 1, args.jobs, out, args.overrides, args.verify,
                             args.executor, args.scheduler)
        if args.command == "schema":
            from hocbf_swarm.spec.jsonschema import scenario_schema

            print(json.dumps(scenario_schema(), indent=2))
            return 0
        if args.command in ("credentials", "certs", "config"):
            return _security_command(args)
        if args.command == "router":
            from hocbf_swarm.protocol.session import config_from_args
            from hocbf_swarm.router import run_router

            if not args.listen:
                print("error: swarm router needs --listen ENDPOINT (and --connect ENDPOINT to join a mesh)",
                      file=sys.stderr)
                return 2
            conf = config_from_args(args)
            if args.credentials is not None:
                from hocbf_swarm.protocol import security

                if args.run_id is None or args.robots is None or args.routers is None:
                    print("error: swarm router --credentials needs --run-id, --robots and --routers", file=sys.stderr)
                    return 2
                try:
                    creds = security.read_credentials(args.credentials)
                    if not creds.user.startswith("router-") or creds.dictionary_file is None:
                        raise ValueError(f"--credentials {args.credentials} belong to {creds.user!r}, not to a router "
                                         "(swarm credentials DIR --robots N --routers M)")
                    security.apply_auth(conf, creds, args.run_id, args.robots, router=True, tls_dir=args.tls,
                                        n_routers=args.routers)
                    # Its Zenoh id is fixed by run and name: the other routers' ACLs name it by it.
                    conf.insert_json5("id", json.dumps(security.router_zid(args.run_id, int(creds.user.split("-")[1]))))
                except ValueError as exc:
                    print(f"error: {exc}", file=sys.stderr)
                    return 2
            return run_router(conf)
        if args.command == "summarize":
            from hocbf_swarm.world.summarize import summarize

            out = summarize(args.run_dir, args.status)
            print(json.dumps({k: out[k] for k in ("status", "simulated_s", "collisions", "min_h_robot",
                                                  "goals_reached", "rebuilt")}, indent=2))
            return 0
        if args.command == "rerun":
            from hocbf_swarm.world.replay import replay

            if os.environ.get("RERUN", "").lower() == "off":
                print("error: RERUN=off is set in the environment: rerun-sdk would write nothing", file=sys.stderr)
                return 2
            if not (args.run_dir / "scenario.json").exists() or not (args.run_dir / "timeseries").is_dir():
                print(f"error: {args.run_dir} holds no run record (scenario.json and timeseries/)", file=sys.stderr)
                return 2
            s = scen.load(args.run_dir / "scenario.json")
            if args.connect or args.serve or args.stdout or args.save:  # rerun's own ways to a viewer
                import rerun as rr

                from hocbf_swarm.world.live import APP_ID

                rec = rr.script_setup(args, APP_ID, recording_id=args.run_dir.name)
                replay(args.run_dir, s, rec=rec)
                rr.script_teardown(args)
                return 0
            path = replay(args.run_dir, s, args.out)
            if path is not None:
                print(f"recording: {path} (open it with: rerun {path})")
            return 0
        if args.command == "plot":
            from hocbf_swarm.world.figures import plot_run

            s = scen.load(args.run_dir / "scenario.json")
            for path in plot_run(args.run_dir, s):
                print(path)
            return 0
        s = scen.load(args.scenario, args.overrides)
    except scen.ScenarioError as exc:
        print(f"error: scenario: {exc}", file=sys.stderr)
        return 2
    if args.command == "check":
        print(json.dumps(s.to_dict(), indent=2))
        return 0
    if args.command == "run":
        from hocbf_swarm.launcher import exit_status, launch, loopback_port
        from hocbf_swarm.protocol.keys import check_run_id

        try:  # check the flags here, so a bug inside the run is never mistaken for bad input
            if args.run_id:
                check_run_id(args.run_id)
            if args.listen:
                loopback_port(args.listen)
            if args.rerun:
                import importlib.util

                if importlib.util.find_spec("rerun") is None:
                    raise ValueError("--rerun needs rerun-sdk (a dependency of the package): pip install rerun-sdk")
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        outcome = launch(s, args.out, quiet=args.quiet, run_id=args.run_id, listen=args.listen,
                         rerun=args.rerun, tls=args.tls)
        return exit_status(outcome.exit_code, outcome.run_dir, args.fail_degraded)
    from hocbf_swarm.protocol.session import config_from_args

    if args.command == "agent":
        return _agent_command(s, args)
    conf = config_from_args(args)
    try:
        _authenticate(conf, s, args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.command == "world":
        from hocbf_swarm.provenance import provenance
        from hocbf_swarm.world.process import run_world

        return run_world(s, args.run_id, args.out, conf, rerun=args.rerun, provenance=provenance())
    raise AssertionError(f"unhandled command {args.command}")  # a bug


def _agent_command(s: Scenario, args: argparse.Namespace) -> int:
    """`swarm agent --id I` (one robot) or `--ids RANGES` (several in this process), each
    robot's session authenticated as that robot."""
    from hocbf_swarm.protocol.session import config_from_args

    try:
        if args.ids is not None:
            from hocbf_swarm.agents.host import parse_ids

            ids = parse_ids(args.ids, s.n_robots)
        else:
            if not 0 <= args.id < s.n_robots:
                raise ValueError(f"--id must be in [0, {s.n_robots}) for this scenario. Got: {args.id}")
            ids = [args.id]
        files = args.credentials or []
        if files and len(files) != len(ids):
            raise ValueError(f"{len(files)} --credentials for {len(ids)} robots: give one per robot, in id order")
        confs = {}
        for k, i in enumerate(ids):
            confs[i] = config_from_args(args)
            _authenticate(confs[i], s, args, robot_id=i, path=files[k] if files else None)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.ids is None:
        from hocbf_swarm.agents.host import run_agent

        return run_agent(s, ids[0], args.run_id, confs[ids[0]])
    from hocbf_swarm.agents.host import run_agents

    return run_agents(s, ids, args.run_id, confs)


def _authenticate(conf, s, args: argparse.Namespace, robot_id: int | None = None, path: Path | None = None) -> None:
    """Apply the scenario's security to a world or agent session (protocol/security.py)."""
    from hocbf_swarm.protocol import security

    if s.security.mode == "off":
        print("warning: security.mode = off: any session that reaches the router can speak as any robot "
              "or as the world", file=sys.stderr)
        return
    path = path or (args.credentials if args.command == "world" else None) or os.environ.get(security.ENV_CREDENTIALS)
    if not path:
        raise ValueError(f"{args.command}: security.mode is auth: give --credentials FILE "
                         f"(or ${security.ENV_CREDENTIALS});"
                         " `swarm credentials DIR --robots N` writes them, `--set security.mode=off` runs without")
    creds = security.read_credentials(path)
    if creds.user != security.identity(robot_id):
        raise ValueError(f"--credentials {path} belong to {creds.user!r}, not to {security.identity(robot_id)!r}")
    security.apply_auth(conf, creds, args.run_id, s.n_robots, router=args.mode == "router", tls_dir=args.tls)


def _security_command(args: argparse.Namespace) -> int:
    from hocbf_swarm.protocol import security

    if args.command == "credentials":
        paths = security.write_credentials(args.dir, args.robots, args.routers)
        print(f"wrote {len(paths)} credentials files and {security.DICTIONARY} to {args.dir} (mode 0600)")
        return 0
    if args.command == "certs":
        from hocbf_swarm.protocol.certs import write_certs

        written = write_certs(args.dir, args.robots, args.host, n_routers=args.routers)
        print(f"wrote {len(written)} files to {args.dir}: ca.pem and <identity>.pem/.key (keys mode 0600)")
        return 0
    from hocbf_swarm.protocol.keys import check_run_id

    check_run_id(args.run_id)
    dictionary = (args.credentials / security.DICTIONARY).resolve()
    if not dictionary.exists():
        print(f"error: no {security.DICTIONARY} in {args.credentials} (swarm credentials DIR --robots N)",
              file=sys.stderr)
        return 2
    print(json.dumps(security.router_config(args.run_id, args.robots, dictionary,
                                            args.listen or ["tcp/0.0.0.0:7447"]), indent=2))
    return 0
