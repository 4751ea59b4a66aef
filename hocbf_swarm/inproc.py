"""`time.transport = "inproc"`: the world and every robot node in one process, on the virtual
clock of lockstep, over the in-process bus (protocol/inproc.py).

The same node code runs as over Zenoh: `RobotNode` (its inbound links, fault injector,
validation, sequence tracking, release rule, controller and outbound messages) and `World`
with `run_lockstep` (tick out, answers in, physics, monitors, recorder); every message is
encoded and decoded by the same codec; each link's fault injector has the same seed. Only the
waiting is gone: at tick k the driver has each live robot, in id order, take in what the bus
delivered and answer, and the world then finds every answer on the bus. The release rule makes
the order irrelevant (a share sent at tick k is never visible in tick k), so the trajectory
is the multi-process lockstep's, bit for bit (`trajectory_sha256`; tests/test_inproc.py).
Each share's bytes are decoded and checked once for all receivers (protocol/intake.py: what
a share is does not depend on who receives it; the shared message's arrays are read-only),
and where it serves the run the nodes take their shares from one board (agents/board.py),
each through its own links, sequence checks and release rule, to the same node state.

Process faults act on the nodes: `kill` and `stop` take a robot out (it never answers again,
as a killed or stopped process in lockstep), `cont` is then moot. Lockstep only: realtime
needs processes.
"""

from __future__ import annotations

import logging
import os
import uuid
from pathlib import Path

from hocbf_swarm.agents.board import ShareBoard
from hocbf_swarm.agents.host import NodeHost
from hocbf_swarm.agents.node import RobotNode
from hocbf_swarm.protocol import keys
from hocbf_swarm.protocol.inbox import Doorbell, Inbox
from hocbf_swarm.protocol.inproc import Bus, InprocSession
from hocbf_swarm.protocol.intake import ShareIntake
from hocbf_swarm.protocol.messages import RejectCounter, Stop, encode
from hocbf_swarm.protocol.session import QOS, inbox_capacity, qos
from hocbf_swarm.protocol.stopping import StopFlag
from hocbf_swarm.provenance import provenance
from hocbf_swarm.spec import Scenario
from hocbf_swarm.world.clock import run_lockstep
from hocbf_swarm.world.live import make_view
from hocbf_swarm.world.process import collect_stats, finish_run
from hocbf_swarm.world.recorder import write_json_atomic
from hocbf_swarm.world.world import World

log = logging.getLogger("world")


def run_inproc(scenario: Scenario, run_dir: Path, run_id: str | None = None, rerun: str | None = None, *,
               share_board: bool = True) -> int:
    """Run a lockstep scenario in this process; returns the world's exit code. SIGINT and
    SIGTERM end it as they end a world process (status "interrupted", exit 130), and their
    handlers are the caller's again afterwards. `rerun`: a .rrd file to record, or "spawn"
    (world/live.py), as a world process takes it. `share_board`: the nodes take their shares
    from one board where it serves the run (agents/board.py); False gives each node its own
    subscription, as over Zenoh (the same run: tests/test_board.py)."""
    if scenario.time.mode != "lockstep":
        raise ValueError("time.transport = 'inproc' runs lockstep only (realtime needs processes)")
    with StopFlag() as stop:
        return _run(scenario, Path(run_dir), run_id or f"r{uuid.uuid4().hex[:10]}", stop, rerun, share_board)


def _run(scenario: Scenario, run_dir: Path, run_id: str, stop: StopFlag, rerun: str | None = None,
         share_board: bool = True) -> int:
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(run_dir / "scenario.json", scenario.to_dict())
    n = scenario.n_robots
    bus = Bus()
    world_session = InprocSession(bus)
    world = World(scenario, run_dir, make_view(rerun, run_id, scenario))
    world.provenance = provenance()
    rejects = RejectCounter(log)
    processes = [{"role": "world", "id": None, "pid": os.getpid(), "transport": "inproc"}]
    write_json_atomic(run_dir / "summary.json", world.summary("running", rejects, processes))
    doorbell = Doorbell()
    capacity = inbox_capacity(n)
    act_sub = Inbox(world_session, keys.channel_wildcard(run_id, "act"), doorbell, capacity)
    stats_sub = Inbox(world_session, keys.channel_wildcard(run_id, "stats"), doorbell, capacity)
    sense_pubs = [world_session.declare_publisher(keys.robot_key(run_id, "sense", i), **qos("sense", "lockstep"))
                  for i in range(n)]
    ctl_pub = world_session.declare_publisher(keys.control_key(run_id), **QOS["ctl"])
    world.doorbell, world.ctl_pub = doorbell, ctl_pub
    intake = ShareIntake.for_models(n, scenario.dim, world.models, scenario.control.rate_hz)
    board = ShareBoard(InprocSession(bus), run_id, capacity) if share_board and ShareBoard.serves(scenario) else None
    nodes = [RobotNode(scenario, i, run_id, InprocSession(bus), intake=intake, board=board) for i in range(n)]
    host = NodeHost(nodes, doorbell, stop)
    processes += [{"role": "robot", "id": i, "pid": os.getpid(), "transport": "inproc"} for i in range(n)]
    out_of_run: set[int] = set()

    def signal_robot(robot: int, action: str) -> None:
        """A process fault on a node: kill and stop take it out (it never answers again, as a
        killed or stopped process in lockstep); cont is then moot."""
        if action != "cont":
            out_of_run.add(robot)
            host.codes[robot] = 0  # the host skips it from now on
            if board is not None:
                board.leave(robot)

    world.process_faults.local_signal = signal_robot

    def answer(k: int) -> None:
        """Tick k: every live node the world ticked answers it, by the host's one rule."""
        host.answer_due(strict=True)

    status, code = "failed", 1
    try:
        run_lockstep(world, act_sub, sense_pubs, rejects, stop, answer=answer)
        status = stop.reason or "completed"
        code = 130 if stop.reason else 0
        return code
    except Exception:
        log.exception("in-process run failed at t=%.3f", world.t)
        return 1
    finally:
        processes[0]["exit_code"] = code
        for entry in processes[1:]:  # a node has no exit of its own; one a fault took out, none
            entry["exit_code"] = None if entry["id"] in out_of_run else 0
            entry["process_fault"] = entry["id"] in out_of_run
        ctl_pub.put(encode(Stop(status)))
        for node in nodes:
            if node.id not in out_of_run:
                node.pump()  # the stop
                node.stats_pub.put(encode(node.stats()))
        collect_stats(world, stats_sub, rejects, timeout_s=0.0)
        finish_run(world, run_dir, status, rejects, processes)
