"""The world process: the world (world/world.py) over Zenoh, and the end of a run directory.

Lifecycle:
1. open a session (by default the embedded router the robots connect to), declare the
   actuation and hello subscribers and the sensing publishers;
2. wait until every robot has said hello (each robot says it only after its own
   subscribers exist), so the clock starts with everyone listening;
3. run the physics (world/clock.py), in one of two time modes:
   - realtime: every `physics_dt_s` step of the wall clock applies each robot's latest
     command (zero-order hold); sensing goes out at `sensing_rate_hz`;
   - lockstep: a virtual clock. For control step k the world sends every live robot its
     sensing (the tick, listing who answered step k-1), waits until each has answered
     (or `time.deadline_s` of wall time has passed: it is then dead and braked), and
     integrates the physics over the control period. Same scenario and seed, same
     trajectory, bit for bit (`trajectory_sha256` in the summary);
   in both, robots whose commands are older than `command_timeout_s` are braked, safety is
   checked on the true states at every physics step and everything is recorded; actuation
   passes through the world's `FaultInjector`; a progress line is printed every second;
4. at the end, on SIGINT/SIGTERM, or on an error: publish stop, flush the records, write
   `summary.json` (with `status`) and the figures. Files are written atomically, so the
   run directory is consistent whenever the process ends.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from pathlib import Path

import zenoh

from hocbf_swarm.protocol import keys
from hocbf_swarm.protocol.inbox import Doorbell, Inbox, PerSender
from hocbf_swarm.protocol.messages import Hello, RejectCounter, Rejected, Stop, decode_from_robot, encode
from hocbf_swarm.protocol.session import QOS, inbox_capacity, open_session, qos
from hocbf_swarm.protocol.stopping import StopFlag
from hocbf_swarm.spec import Scenario
from hocbf_swarm.world.clock import run_clock, run_lockstep
from hocbf_swarm.world.process_faults import robot_process_problem
from hocbf_swarm.world.recorder import write_json_atomic
from hocbf_swarm.world.world import World

log = logging.getLogger("world")


def run_world(scenario: Scenario, run_id: str, run_dir: Path, conf: zenoh.Config, rerun: str | None = None,
              provenance: dict | None = None) -> int:
    """Run the world for one scenario; returns the exit code (0 also when unsafe). `provenance`
    goes into summary.json as it is (hocbf_swarm/provenance.py)."""
    from hocbf_swarm.world.live import make_view

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(run_dir / "scenario.json", scenario.to_dict())
    world = World(scenario, run_dir, make_view(rerun, run_id, scenario))
    world.provenance = provenance
    n, dim = scenario.n_robots, scenario.dim
    rejects = RejectCounter(log)
    processes = [{"role": "world", "id": None, "pid": os.getpid()}]
    status = "failed"
    write_json_atomic(run_dir / "summary.json", world.summary("running", rejects, processes))
    with StopFlag() as stop, open_session(conf, timeout_s=10.0) as session:
        doorbell = Doorbell()
        capacity = inbox_capacity(n)  # bounded in bytes too: Zenoh drops messages > MAX_WIRE_BYTES
        # One ring per robot (protocol/inbox.PerSender): a flood on robot k's key costs robot k.
        act_sub = PerSender(session, [keys.robot_key(run_id, "act", i) for i in range(n)], doorbell,
                            max(16, capacity // max(n, 1)))
        hello_sub = Inbox(session, keys.channel_wildcard(run_id, "hello"), doorbell, capacity)
        stats_sub = Inbox(session, keys.channel_wildcard(run_id, "stats"), doorbell, capacity)
        world.doorbell = doorbell
        sense_qos = qos("sense", scenario.time.mode, scenario.network.express)
        sense_pubs = [session.declare_publisher(keys.robot_key(run_id, "sense", i), **sense_qos) for i in range(n)]
        ctl_pub = session.declare_publisher(keys.control_key(run_id), **QOS["ctl"])
        world.ctl_pub = ctl_pub
        if scenario.time.mode == "realtime":
            world.watch_liveliness(session, run_id)
        try:
            hellos = await_robots(hello_sub, n, dim, scenario.world.connect_timeout_s, rejects, stop, run_id)
            if hellos is None:
                status = stop.reason or "robots_missing"
                return 130 if stop.reason else 4
            processes += [{"role": "robot", "id": i, "pid": hellos[i].pid, "host": hellos[i].host}
                          for i in range(n)]
            world.process_faults.pids = {i: (hellos[i].pid, hellos[i].host) for i in range(n)}
            print(f"READY {n} robots connected", flush=True)
            if scenario.time.mode == "lockstep":
                run_lockstep(world, act_sub, sense_pubs, rejects, stop)
            else:
                run_clock(world, act_sub, sense_pubs, rejects, stop)
            status = stop.reason or "completed"
            return 130 if stop.reason else 0
        except Exception:
            log.exception("world failed at t=%.3f", world.t)
            status = "failed"
            return 1
        finally:
            for _ in range(3):  # BLOCK + reliable, repeated in case a robot is reconnecting
                ctl_pub.put(encode(Stop(status)))
            collect_stats(world, stats_sub, rejects, timeout_s=2.0 if len(processes) > 1 else 0.0)
            finish_run(world, run_dir, status, rejects, processes)


def await_robots(hello_sub, n: int, dim: int, timeout_s: float, rejects: RejectCounter,
                 stop: StopFlag, run_id: str | None = None) -> dict[int, Hello] | None:
    """Every robot's hello (each says it after declaring its subscribers), or None if some
    are missing after `timeout_s` or the world is stopped. With `run_id`, a hello from this
    host must name robot i's own agent process (world/process_faults.py), or it is refused;
    one from another host cannot be checked and is kept until a local one that checks out."""
    hellos: dict[int, Hello] = {}
    deadline = time.monotonic() + timeout_s
    while len(hellos) < n:
        if stop.reason or time.monotonic() > deadline:
            log.error("robots missing after %.1f s: %s", timeout_s, sorted(set(range(n)) - set(hellos)))
            return None
        while (sample := hello_sub.try_recv()) is not None:
            try:
                rid, msg = decode_from_robot(sample.key, sample.data, "hello", dim, n)
            except Rejected as err:
                rejects.reject("hello", sample.key, err)
                continue
            local = msg.host == socket.gethostname()
            if run_id is not None and local:
                problem = robot_process_problem(msg.pid, rid, run_id)
                if problem is not None:
                    rejects.reject("hello", sample.key, Rejected("bad_value", problem))
                    continue
            known = hellos.get(rid)
            if known is None or (local and known.host != msg.host):
                log.info("robot %d connected (pid %d on %s)", rid, msg.pid, msg.host)
                hellos[rid] = msg
        time.sleep(0.01)
    return hellos


def alive_at_end(world: World) -> set[int]:
    """The robots whose statistics are due after the stop: all but those whose session or
    process is gone, that a kill fault took out, or that a stop fault still holds. A robot
    merely counted dead (silent for a while: a stalled host) is alive and reports."""
    pf = world.process_faults
    killed = {e["robot"] for e in pf.events if e["action"] == "kill" and "skipped" not in e}
    return {i for i in range(world.s.n_robots)
            if i not in world.gone and i not in killed and pf.liveness(i) not in ("gone", "stopped")}


def collect_stats(world: World, stats_sub, rejects: RejectCounter, timeout_s: float) -> None:
    """Wait briefly for the link statistics of every robot alive at the end (`alive_at_end`);
    the health block names any that did not come."""
    n = world.s.n_robots
    world.stats_expected = expected = alive_at_end(world)
    deadline = time.monotonic() + timeout_s
    while True:  # at least one pass: in process (timeout 0) the stats are already there
        while (sample := stats_sub.try_recv()) is not None:
            try:
                rid, msg = decode_from_robot(sample.key, sample.data, "stats", world.s.dim, n)
                world.robot_stats[rid] = msg
            except Rejected as err:
                rejects.reject("stats", sample.key, err)
        if expected <= set(world.robot_stats) or time.monotonic() >= deadline:
            return
        time.sleep(0.01)


def finish_run(world: World, run_dir: Path, status: str, rejects: RejectCounter, processes: list[dict]) -> None:
    """End a run directory consistently, whatever ended the run: flush the record, write
    summary.json with `status` (atomically), add the formation metrics, draw the figures."""
    if world.view is not None:
        world.view.close()
    try:
        world.recorder.flush()
    finally:
        summary = world.summary(status, rejects, processes)
        write_json_atomic(run_dir / "summary.json", summary)
    errors = None
    if world.s.formation is not None and world.step > 1:
        from hocbf_swarm.world.formation_metrics import formation_metrics
        from hocbf_swarm.world.recorder import load_trajectories

        traj = load_trajectories(run_dir)
        every = max(1, int(round(0.01 / world.dt)))  # edges checked every 10 ms of the record
        metrics = formation_metrics(world.s, traj["t"][::every], traj["p"][::every], traj["v"][::every],
                                    dead=set(world.dead))
        errors = (traj["t"][::every], metrics.pop("_errors"), metrics.pop("_scales"))
        summary.update(metrics)
        write_json_atomic(run_dir / "summary.json", summary)
    if world.step > 1 and world.s.world.figures:
        try:
            from hocbf_swarm.world.figures import plot_formation, plot_run

            plot_run(run_dir, world.s)
            if errors is not None:
                plot_formation(run_dir, world.s, *errors)
        except Exception:  # figures are a convenience; the data and summary are already safe
            log.exception("could not draw the figures")
    if (world.step > 1 and world.s.world.recording and world.view is None and status != "interrupted"
            and os.environ.get("RERUN", "").lower() != "off"):
        try:
            from hocbf_swarm.world.replay import replay

            replay(run_dir, world.s)
        except Exception:  # like the figures: a convenience (`swarm rerun RUN_DIR` makes it later)
            log.exception("could not write the rerun recording")
