"""summary.json's `health`: whether a run's numbers can be trusted as the scenario's, and why not.

A run can finish "completed" with exit 0 and still not be the experiment its scenario
describes: a loaded host slips the world's clock and brakes robots, commands are dropped for
their age, messages are refused as implausible (a forger, or clocks out of step), a robot's
statistics never arrive. Each is measured here, and past its threshold it is a reason; any
reason makes the verdict `degraded` (else `ok`). `swarm run` prints a loud line for a degraded
run and sweeps carry the verdict per run and per cell (hocbf_swarm/report.py).

Thresholds (decided here; the thesis has no notion of a host):
- the world's clock slipped more than SLIP_SHARE of the duration;
- robots braked by the world for silence more than BRAKED_SHARE of their robot-steps
  (robots a scenario's process fault hit are left out: that braking is the experiment);
- more than DROPPED_SHARE of the commands dropped for their age;
- robots missed more than MISSED_SHARE of their control periods (their loop ran late);
- any message refused as implausible (seq, step or time beyond its window: protocol/windows.py);
- any robot counted dead that no process fault of the scenario took out;
- any robot alive at the end whose statistics did not arrive;
- lockstep: a promised share given up on, a robot counted dead by the deadline alone, a share
  cell not believed (these make the trajectory depend on the host's load);
- a status other than `completed`.

A run still going (status `running`: the placeholder summary.json written at its start, which
a sweep's results.csv lists for a cell in progress) is not judged: its verdict is `pending`,
with no reasons, where its missing statistics would otherwise have read as a fault.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hocbf_swarm.protocol.messages import RejectCounter

if TYPE_CHECKING:
    from hocbf_swarm.world.world import World

SLIP_SHARE = 0.01
BRAKED_SHARE = 0.01
DROPPED_SHARE = 0.01
MISSED_SHARE = 0.05
IMPLAUSIBLE = ("seq_ahead", "step_ahead", "time_ahead", "time_negative", "inconsistent_time")


def _implausible(reasons: dict[str, float]) -> int:
    return int(sum(n for label, n in reasons.items() if label.partition(":")[2] in IMPLAUSIBLE))


def run_health(world: World, status: str, rejects: RejectCounter,
               alive_at_end: set[int] | None = None) -> dict[str, Any]:
    """The `health` block of summary.json (module docstring). `alive_at_end`: the robots whose
    processes were alive when the run ended (their statistics are due); None: every robot
    not counted dead."""
    s = world.s
    n, steps = s.n_robots, max(world.step, 1)
    faulted = {f.robot for f in s.faults.process}
    unfaulted = [i for i in range(n) if i not in faulted]
    braked = int(sum(int(world.braked_steps_by_robot[i]) for i in unfaulted))
    braked_share = braked / max(1, steps * len(unfaulted))
    commands = int(world.commands.sum())
    dropped = int(world.commands_too_old.sum())
    stats = world.robot_stats
    periods = sum(st.control.get("steps", 0) + st.control.get("periods_missed", 0) for st in stats.values())
    missed = int(sum(st.control.get("periods_missed", 0) for st in stats.values()))
    refused_world = _implausible(rejects.as_dict())
    refused_robots = sum(_implausible(st.rejects) for st in stats.values())
    expected = alive_at_end if alive_at_end is not None else set(range(n)) - world.dead
    missing = sorted(expected - set(stats))
    unexpected_dead = sorted((world.dead | world.gone) - faulted)
    timeouts = int(sum(st.control.get("promised_share_timeouts", 0) for st in stats.values()))
    lockstep = s.time.mode == "lockstep"
    h: dict[str, Any] = {
        "clock_slip_s": round(world.clock_slip_s, 6),
        "clock_slip_share": round(world.clock_slip_s / max(s.duration_s, 1e-9), 6),
        "braked_share": round(braked_share, 6),
        "commands_dropped_for_age": dropped,
        "periods_missed": missed,
        "periods_missed_share": round(missed / periods, 6) if periods else 0.0,
        "refused_implausible": {"world": refused_world, "robots": refused_robots},
        "late_steps": world.late_steps,
        "unexpected_deaths": unexpected_dead,
        "stats_missing": missing,
        "promised_share_timeouts": timeouts,
        "implausible_cells": world.implausible_cells,
        "deadline_deaths": world.deadline_deaths if lockstep else 0,
    }
    if status == "running":
        h["verdict"], h["reasons"] = "pending", []
        return h
    reasons = []
    if status != "completed":
        reasons.append(f"status {status}")
    if h["clock_slip_share"] > SLIP_SHARE:
        reasons.append(f"the world's clock slipped {world.clock_slip_s:.2f} s")
    if braked_share > BRAKED_SHARE:
        reasons.append(f"robots braked for silence {100 * braked_share:.1f} % of the time")
    if dropped > DROPPED_SHARE * max(commands + dropped, 1):
        reasons.append(f"{dropped} commands dropped for their age")
    if h["periods_missed_share"] > MISSED_SHARE:
        reasons.append(f"robots missed {100 * h['periods_missed_share']:.1f} % of their control periods")
    if refused_world + refused_robots:
        reasons.append(f"{refused_world + refused_robots} messages refused as implausible")
    if unexpected_dead:
        reasons.append(f"robots {unexpected_dead} counted dead without a process fault")
    if missing:
        reasons.append(f"no statistics from robots {missing}")
    if timeouts:
        reasons.append(f"{timeouts} ticks answered without a promised share")
    if world.implausible_cells:
        reasons.append(f"{world.implausible_cells} share cells not believed")
    if h["deadline_deaths"]:
        reasons.append(f"{h['deadline_deaths']} robots counted dead by the deadline alone")
    h["verdict"] = "degraded" if reasons else "ok"
    h["reasons"] = reasons
    return h
