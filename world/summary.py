"""summary.json: the world's verdict on a run, assembled from its monitors and the robots'
statistics (the keys: docs/outputs.md). `safety_summary` is the part that
`swarm summarize` can rebuild from the record alone (world/summarize.py)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from hocbf_swarm.models.config import model_parameters
from hocbf_swarm.models.rules import speed_limit_mps
from hocbf_swarm.protocol.messages import RejectCounter
from hocbf_swarm.spec import Scenario
from hocbf_swarm.world.health import run_health
from hocbf_swarm.world.monitor import SafetyMonitor

if TYPE_CHECKING:
    from hocbf_swarm.world.world import World


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def safety_summary(s: Scenario, m: SafetyMonitor, status: str, t: float, p: np.ndarray) -> dict[str, Any]:
    """What the safety monitor and the final positions say: the part of summary.json that
    `swarm summarize` can rebuild from the record alone (world/summarize.py)."""
    dist = np.linalg.norm(p - np.asarray(s.robots.goal), axis=1)
    return {
        "status": status,
        "scenario": s.name,
        "robots": s.n_robots,
        "duration_s": s.duration_s,
        "simulated_s": round(t, 6),
        "collisions": m.collisions,
        "robot_collisions": m.robot_collisions,
        "obstacle_collisions": m.obstacle_collisions,
        "wall_collisions": m.wall_collisions,
        "min_h_robot": _finite_or_none(m.min_h_robot),
        "min_h_obstacle": _finite_or_none(m.min_h_obstacle),
        "min_h_wall": _finite_or_none(m.min_h_wall),
        "min_distance_robot_m": _finite_or_none(np.sqrt(max(m.min_h_robot + s.robots.d_safe**2, 0.0))),
        "violation_steps": m.violation_steps,
        "violation_time_s": m.violation_time_s,
        "goals_reached": int((dist <= s.robots.goal_tolerance).sum()),
        "time_to_goal_s": [None if np.isnan(x) else round(float(x), 4) for x in m.goal_since],
        "final_goal_distance_m": [round(float(x), 4) for x in dist],
        "input_bound_breaches": m.input_bound_breaches,
        "control_effort": [round(float(x), 4) for x in m.effort_integral],
        "collision_events": m.events,
        "time_mode": s.time.mode,
        "models": list(s.model_names),
        "estimator": s.estimator,
        "seed": s.seed,
    }


def network_summary(world: World) -> dict[str, Any]:
    """Per channel: sent, what the receivers saw, and the measured loss and delay."""
    out: dict[str, Any] = {}
    sent = {"share": sum(st.sent.get("share", 0) for st in world.robot_stats.values()),
            "act": sum(st.sent.get("act", 0) for st in world.robot_stats.values()),
            "sense": world.sent_sense}
    for channel in ("share", "sense", "act"):
        if channel == "act":
            inj = world.injector.stats["act"]
            totals = {"received": inj.received, "dropped_loss": inj.dropped_loss,
                      "dropped_partition": inj.dropped_partition, "duplicated": inj.duplicated,
                      "corrupted": inj.corrupted, "released": inj.released,
                      "delay_ms_sum": world.act_delays_ms.total,
                      "delay_ms_count": world.act_delays_ms.count,
                      "delay_ms_max": world.act_delays_ms.max if world.act_delays_ms.count else 0.0}
        else:
            totals: dict[str, float] = {}
            for st in world.robot_stats.values():
                for key, value in st.links.get(channel, {}).items():
                    totals[key] = max(totals.get(key, 0.0), value) if key == "delay_ms_max" else \
                        totals.get(key, 0.0) + value
        received = totals.get("received", 0)
        count = totals.get("delay_ms_count", 0)
        out[channel] = {
            "sent": sent[channel],
            **{k: int(v) for k, v in totals.items() if not k.startswith("delay_ms")},
            "loss_measured": round(totals.get("dropped_loss", 0) / received, 6) if received else None,
            "delay_ms_mean": round(totals["delay_ms_sum"] / count, 4) if count else None,
            "delay_ms_max": round(totals.get("delay_ms_max", 0.0), 4) if count else None,
        }
    out["robots_reporting"] = sorted(world.robot_stats)
    return out

def controller_summary(world: World) -> dict[str, Any]:
    """What the robots' controllers counted, per robot (None for a robot that did not
    report): steps at which the neighbour cap left a robot within R out of the QP, the
    most robots within R and the most barrier rows in one QP, deadlock detours, control
    steps spent braking because the world was silent; and the configuration: the barrier, the
    margin and the speed bound in m/s (`control.speed_limit`, "auto" resolved)."""
    n = world.s.n_robots
    out: dict[str, Any] = {}
    for key in ("cap_exceeded_steps", "candidates_max", "rows_max", "detours", "braking_steps"):
        out[key] = [int(world.robot_stats[i].control.get(key, 0)) if i in world.robot_stats else None
                    for i in range(n)]
    c = world.s.control
    out["max_neighbours"] = c.max_neighbours or None
    out["barrier"], out["margin"] = c.barrier, c.margin
    out["speed_limit_mps"] = speed_limit_mps(world.s)  # None: "off"; "auto" resolved to its speed
    return out

def run_summary(world: World, status: str, rejects: RejectCounter, processes: list[dict]) -> dict[str, Any]:
    s, m = world.s, world.monitor
    return {
        **safety_summary(s, m, status, world.t, world.p),
        "qp_infeasible_steps": int(world.qp_counts["infeasible"].sum() + world.qp_counts["failed"].sum()),
        "qp_backup_steps": int(world.qp_counts["backup"].sum()),
        "qp_status_counts": {k: v.tolist() for k, v in world.qp_counts.items()},
        "qp_solve_us": {"p50": world.solve_us.quantile(0.5), "p99": world.solve_us.quantile(0.99)},
        "commands_received": world.commands.tolist(),
        "stale_commands": world.stale_commands,
        "commands_too_old": world.commands_too_old.tolist(),
        "braked_fraction": round(world.braked_steps / max(1, world.step * s.n_robots), 6),
        **({"command_age_s": {"p50": world.command_age.quantile(0.5), "p99": world.command_age.quantile(0.99),
                              "max": world.command_age.max}} if world.command_age.count else {}),
        "command_timeouts": world.timeouts.tolist(),
        "controller": controller_summary(world),
        "u_hat_error": world.assumptions.summary(),
        "u_hat_age_s": world.assumptions.age_summary(),
        "rejected_messages": rejects.as_dict(),
        "rejected_from": rejects.senders(),
        "rejected_by_robots": {str(i): {"reasons": st.rejects, "from": st.rejects_from}
                               for i, st in sorted(world.robot_stats.items()) if st.rejects},
        "trajectory_sha256": world.hash.hexdigest(),
        "model_params": {m.name: model_parameters(m) for m in world.models},
        "wall_s": round(world.wall_s, 3),
        "speed_x": round(world.t / world.wall_s, 3) if world.wall_s > 0 else None,
        "dead_robots": sorted(world.dead),
        "dead_at_s": {str(i): round(t, 6) for i, t in sorted(world.dead_at.items())},
        "revived_at_s": {str(i): round(t, 6) for i, t in sorted(world.revived_at.items())},
        "process_faults": world.process_faults.events,
        **(world.topology.summary(world.t, world.dead) if world.topology is not None else {}),
        **({"realtime": realtime_summary(world)} if s.time.mode == "realtime" else
           {"lockstep": {"slow_waits": world.slow_waits, "deadline_deaths": world.deadline_deaths,
                         "deterministic": world.deadline_deaths == 0}}),
        "network": network_summary(world),
        "health": run_health(world, status, rejects, world.stats_expected),
        "processes": processes,
        "provenance": world.provenance,
    }


def realtime_summary(world: World) -> dict[str, Any]:
    """How well the world kept real time (realtime mode): its lag behind the wall clock,
    late physics steps, and the clock slip beyond world.max_lag_s."""
    return {"realtime_lag_s": {"p50": world.lag.quantile(0.5), "p99": world.lag.quantile(0.99),
                               "max": world.lag.max if world.lag.count else None},
            "late_steps": world.late_steps, "clock_slip_s": round(world.clock_slip_s, 6),
            "max_lag_s": world.s.world.max_lag_s,
            # of commands_too_old: those computed before the clock slipped (clock.py), not refused
            "commands_over_stall": world.commands_over_stall}
