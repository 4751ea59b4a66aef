"""Process faults (`[[faults.process]]`): the world signals a robot's process at a world time.

Why the world and not the launcher: the world owns the clock. It sends the signal from its
own loop at the first physics step with t >= at_s (lockstep: before it publishes that
step's tick), so a lockstep crash experiment happens at the same virtual instant every time
and the trajectory hash repeats. A pid comes from a hello, which anybody holding a robot's
credentials can send, so it is believed only if the process it names is that robot's agent
of this run (`robot_process_problem`: its command line is `... agent --id I` or `--ids` with
I in them, and `--run-id` this run; not the world itself, not its parent). A hello whose pid
fails that is refused (counted as `hello:bad_value`): a forged hello naming the world's own
pid once made the world SIGKILL itself. A robot on another host (its hello names a different
host) cannot be signalled or checked, and the event is recorded as `skipped` instead.

Robots publish their share before their actuation at the same priority in lockstep
(protocol/session.py), so when the world has a robot's answer to step k-1 its share of k-1
has already left: a kill before tick k never races the last share.

Actions: kill = SIGKILL, stop = SIGSTOP, cont = SIGCONT. What the world then observes (a
missed lockstep deadline, commands that stop coming) is reported like any other death:
`dead_robots` and `dead_at_s` in summary.json.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
from dataclasses import dataclass, field
from typing import Any

from hocbf_swarm.spec import Scenario

log = logging.getLogger("world")

SIGNALS = {"kill": signal.SIGKILL, "stop": signal.SIGSTOP, "cont": signal.SIGCONT}


def process_state(pid: int) -> str | None:
    """The state letter of a local process (/proc/<pid>/stat: R, S, D, T, Z, ...), or None if
    it does not exist. Where /proc is missing, "R" for any process signal 0 reaches."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read().decode("ascii", "replace")
        return stat[stat.rindex(")") + 2]  # the command name may hold spaces and parentheses
    except FileNotFoundError:
        return None
    except OSError:
        try:
            os.kill(pid, 0)
            return "R"
        except ProcessLookupError:
            return None
        except PermissionError:
            return "R"


def _ids_in(arg: str) -> set[int]:
    """The robot ids an agent's `--ids` names (`0-4`, `0,2,5`); empty if it does not parse."""
    ids: set[int] = set()
    for part in arg.split(","):
        lo, _, hi = part.strip().partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()):
            return set()
        ids.update(range(int(lo), int(hi or lo) + 1))
    return ids


def robot_process_problem(pid: int, robot: int, run_id: str) -> str | None:
    """Why local process `pid` is not robot `robot`'s agent process of run `run_id`, or None
    if it is (module docstring). Read from /proc/<pid>/cmdline; where there is no /proc the
    pid cannot be checked, and that is the problem returned."""
    if pid in (os.getpid(), os.getppid()) or pid <= 1:
        return f"pid {pid} is the world, its launcher or init"
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            args = f.read().decode("utf-8", "replace").split("\0")
    except FileNotFoundError:
        return f"no process {pid}"
    except OSError as exc:
        return f"pid {pid} cannot be checked ({type(exc).__name__})"
    if "agent" not in args:
        return f"pid {pid} is not an agent process"

    def after(flag: str) -> str | None:
        return args[args.index(flag) + 1] if flag in args[:-1] else None

    if after("--run-id") != run_id:
        return f"pid {pid} is not of run {run_id}"
    hosted = {int(x) for x in [after("--id")] if x is not None and x.isdigit()} | _ids_in(after("--ids") or "")
    if robot not in hosted:
        return f"pid {pid} does not host robot {robot}"
    return None


@dataclass
class ProcessFaults:
    """The scenario's process faults, in time order, fired once each."""

    faults: list[Any]  # swarm.scenario.ProcessFault
    pids: dict[int, tuple[int, str]] = field(default_factory=dict)  # robot -> (pid, host)
    events: list[dict[str, Any]] = field(default_factory=list)
    local_signal: Any = None  # (robot, action) -> None: the in-process transport's nodes (hocbf_swarm/inproc.py)

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> ProcessFaults:
        return cls(sorted(scenario.faults.process, key=lambda f: (f.at_s, f.robot)))

    def liveness(self, robot: int) -> str:
        """Why a lockstep robot has not answered: "gone" (its process exited), "stopped" (a
        stop fault of the scenario holds it), "alive" (its process runs, or was stopped by
        someone else: it is slow, and is waited for), or "unknown" (on another host)."""
        pid, host = self.pids.get(robot, (None, None))
        if pid is None or host != socket.gethostname():
            return "unknown"
        state = process_state(pid)
        if state is None or state in "ZX":
            return "gone"
        if state in "Tt" and self.stopped_by_fault(robot):
            return "stopped"
        return "alive"

    def stopped_by_fault(self, robot: int) -> bool:
        """Whether the last stop/cont fault fired at this robot was a stop."""
        for event in reversed(self.events):
            if event["robot"] == robot and event["action"] in ("stop", "cont") and "skipped" not in event:
                return event["action"] == "stop"
        return False

    def fire_due(self, t: float) -> list[dict[str, Any]]:
        """Send every signal due by world time t; returns the events fired now."""
        fired = []
        while self.faults and self.faults[0].at_s <= t + 1e-9:
            fault = self.faults.pop(0)
            event = {"robot": fault.robot, "action": fault.action, "at_s": fault.at_s, "t_s": round(t, 6)}
            pid, host = self.pids.get(fault.robot, (None, None))
            if self.local_signal is not None:
                self.local_signal(fault.robot, fault.action)
                log.warning("process fault: %s robot %d (in process) at t=%.3f", fault.action, fault.robot, t)
            elif pid is None or host != socket.gethostname():
                event["skipped"] = "no local pid" if pid is None else f"robot on host {host!r}"
                log.error("process fault %s: skipped (%s)", event, event["skipped"])
            else:
                try:
                    os.kill(pid, SIGNALS[fault.action])
                    log.warning("process fault: %s robot %d (pid %d) at t=%.3f", fault.action, fault.robot, pid, t)
                except ProcessLookupError:
                    event["skipped"] = "process already gone"
            self.events.append(event)
            fired.append(event)
        return fired
