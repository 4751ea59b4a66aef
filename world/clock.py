"""The world's two time modes (world/process.py runs one of them).

- realtime (`run_clock`): physics step k is due at wall time t0 + k dt; a world that falls
  behind catches up by up to world.max_lag_s, then its clock slips (docs/crashes.md); robots
  silent for time.deadline_s are counted dead, and alive
  again if they resume.
- lockstep (`run_lockstep`): a virtual clock; each control step's tick waits for every live
  robot's answer (or time.deadline_s of wall time), then integrates the control period.

Both pass actuation through the world's FaultInjector, fire the scenario's process faults at
their world time, and print a progress line every world.progress_period_s.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np

from hocbf_swarm.protocol.inbox import spin_wait
from hocbf_swarm.protocol.messages import RejectCounter, Rejected, Waiting, decode, decode_from_robot, encode
from hocbf_swarm.protocol.windows import check_seq, check_stamp

log = logging.getLogger("world")
LATE_S = 0.01  # realtime: a physics step run more than this after its wall-clock time is late
# lockstep: the longest the world waits for a robot whose process is alive but has not
# answered (a slow, overloaded host); beyond it the run fails rather than count it dead
STALL_LIMIT_S = 120.0


def _drain_actuation(world, act_sub, rejects: RejectCounter) -> dict[int, int]:
    """Validate arrived actuation and pass it into the world's injector; returns the newest
    seq seen per robot (lockstep waits on it). A message is refused for the first fault found,
    in this order: the codec's (and its key's), its content (`World.check_actuation`), its seq
    and stamp windows, its age (realtime), its share cell (scoped shares)."""
    n, dim = world.s.n_robots, world.s.dim
    lockstep = world.s.time.mode == "lockstep"
    newest: dict[int, int] = {}
    arrived: list[tuple] = []  # (sample, robot, message), or (sample, None, why the codec refused it)
    while (sample := act_sub.try_recv()) is not None:
        try:
            arrived.append((sample, *decode_from_robot(sample.key, sample.data, "act", dim, n, world.dims_of)))
        except Rejected as err:
            arrived.append((sample, None, err))
    # What the world checks of an actuation's content, over all of them at once; only if one
    # fails are they checked one by one, which names it (the same verdicts, in arrival order).
    passed = world.actuations_pass([(rid, msg) for _, rid, msg in arrived if rid is not None])
    for sample, rid, msg in arrived:
        try:
            if rid is None:
                raise msg
            if not passed:
                world.check_actuation(rid, msg)
            check_seq(msg.seq, world.seq_clock_s(), world.s.control.rate_hz)  # protocol/windows.py
            check_stamp(msg.t, world.t)
        except Rejected as err:
            rejects.reject("act", sample.key, err)
            continue
        if not lockstep:  # realtime: how long it queued on its way, before any injected fault
            age = world.t - msg.t
            world.command_age.add(max(age, 0.0))
            if age > world.s.world.max_command_age_s:
                world.commands_too_old[rid] += 1
                if msg.t <= world.slipped_at_t + world.s.clock_lead_s:
                    # computed before the world's clock slipped, from sensing the stall made
                    # stale: it waited for the world itself, not on the network (dropped, counted)
                    world.commands_over_stall += 1
                    continue
                rejects.reject("act", sample.key, Rejected("too_old", f"{age:.3f} s old at t={world.t:.3f}"))
                continue
        if lockstep and world.grid is not None:
            try:
                world.note_share_cell(rid, msg.seq, msg.cell)
            except Rejected as err:
                rejects.reject("act", sample.key, err)
                continue
        newest[rid] = max(newest.get(rid, 0), msg.seq)
        # Lockstep decides a message's fate from when it was sent, not when it arrived.
        world.injector.receive("act", rid, sample.data, msg.t if lockstep else world.t, msg)
    return newest


def _apply_released(world, rejects: RejectCounter) -> None:
    msgs = []
    for _, rid, data, msg in world.injector.release(world.t + 1e-12):
        if msg is None:  # a copy the injector corrupted
            try:
                msg = decode(data, "act", world.dims_of(rid), rid)
                world.check_actuation(rid, msg)
            except Rejected as err:
                rejects.reject("act", f"act/{rid}", err)
                continue
        world.act_delays_ms.add((world.t - msg.t) * 1e3)
        msgs.append(msg)
    if msgs:
        world.apply_commands(msgs)


def _publish_sensing(world, sense_pubs, alive: tuple[int, ...] = (), k: int = 0) -> None:
    """Lockstep ticks only the living; in realtime a robot counted dead may come back.

    A lockstep tick k lists the robots alive (whose shares of seq k each robot is promised)
    and those dead; with scoped shares, each robot's list holds only those it hears. A
    realtime sensing message lists as `dead` the robots the world brakes now (no command
    within its lease: world.command_timeout_s after it arrived, at most max_command_age_s +
    command_timeout_s after its stamp): their neighbours then know them on a braking path,
    not somewhere in a reachable set that grows with their silence (agents/neighbours.py)."""
    lockstep = world.s.time.mode == "lockstep"
    dead: tuple[int, ...] = () if lockstep else tuple(int(j) for j in np.nonzero(world.braked)[0])
    lists: dict[int, tuple[int, ...]] | None = None
    if lockstep:
        living = set(alive)
        dead = tuple(j for j in range(world.s.n_robots) if j not in living)
        if world.grid is not None:
            lists = world.promised_shares(k, alive)
    for i, pub in enumerate(sense_pubs):
        if not (lockstep and i in world.dead):
            pub.put(encode(world.sense_message(i, alive if lists is None else lists.get(i, ()), dead)))


def run_clock(world, act_sub, sense_pubs, rejects: RejectCounter, stop) -> None:
    """Realtime: physics step k is due at wall time t0 + k dt. A world that falls behind runs
    the steps it owes back to back, up to world.max_lag_s of them; beyond that its clock slips
    (t0 moves on): it slows instead of skipping physics, and the robots, whose clock is the
    sensing stream, follow it. Lag, late steps and slip are counted for summary.json."""
    s = world.s
    # Sensing message m is due at physics step m * steps_per_sense, counted in steps: a
    # re-arm from the floating-point time (floor(t / period) + 1) fired the same period twice
    # ~7 % of the time (107 Hz for 100).
    steps_per_sense = 1.0 / (s.world.sensing_rate_hz * world.dt)
    max_lag = s.world.max_lag_s
    next_progress = 0.0
    period_lag = 0.0
    world.last_cmd_t[:] = 0.0
    world.lease_from[:] = 0.0
    _publish_sensing(world, sense_pubs)
    next_sense = 1
    wake_steps = max(1, int(round(s.world.wake_period_s / world.dt)))
    t0 = world.started_mono = time.monotonic()  # robots count periods from here, slip or not
    while world.step < world.n_steps and not stop.reason:
        elapsed = time.monotonic() - t0
        target = min(world.n_steps, int(elapsed / world.dt))
        # Wake every wake_steps physics steps (world.wake_period_s), and for the last ones.
        if target - world.step < min(wake_steps, world.n_steps - world.step):
            time.sleep(max(0.0, (world.step + min(wake_steps, world.n_steps - world.step)) * world.dt - elapsed))
            continue
        # behind the due time of this wake-up (the next step, or the last of a wake period)
        lag = elapsed - (world.step + min(wake_steps, world.n_steps - world.step)) * world.dt
        world.lag.add(max(lag, 0.0))
        period_lag = max(period_lag, lag)
        if lag > max_lag:
            slip = lag - max_lag
            t0 += slip
            world.clock_slip_s += slip
            world.slipped_at_t = world.t
            target = min(world.n_steps, int((elapsed - slip) / world.dt))
        if lag > LATE_S:  # the steps run now were due more than LATE_S ago
            world.late_steps += target - world.step
        world.process_faults.fire_due(world.t)
        _drain_actuation(world, act_sub, rejects)
        while world.step < target:  # the steps due, in closed-form batches where inputs hold
            _apply_released(world, rejects)
            m = target - world.step
            if m > 1 and world.can_batch(m):
                world.advance_batch(m)()
            else:
                world.advance()
        world.take_gone()
        _note_silent(world)
        if world.step + 1e-9 >= next_sense * steps_per_sense:
            _publish_sensing(world, sense_pubs)
            next_sense = int(np.floor(world.step / steps_per_sense + 1e-9)) + 1
        if elapsed >= next_progress:
            m = world.monitor
            warn = f" LAGGING slip={world.clock_slip_s:.2f}s" if period_lag > max_lag else ""
            print(f"PROGRESS {world.t:.2f} {s.duration_s:.2f} collisions={m.collisions} "
                  f"min_h_robot={m.min_h_robot:.3f} min_h_obstacle={m.min_h_obstacle:.3f} "
                  f"lag={max(period_lag, 0.0) * 1e3:.0f}ms{warn}", flush=True)
            next_progress += s.world.progress_period_s
            period_lag = 0.0
    world.wall_s = time.monotonic() - t0 + world.clock_slip_s
    _final_record(world)


def _note_silent(world) -> None:
    """Realtime: a robot whose commands stopped for time.deadline_s of world time is counted
    dead when noticed; one whose commands come back is counted revived."""
    silent = world.t - world.last_cmd_t > world.s.time.deadline_s
    for i in np.nonzero(silent)[0]:
        if int(i) not in world.dead:
            log.error("robot %d: no command for %.2f s at t=%.3f; counted dead", i, world.t - world.last_cmd_t[i],
                      world.t)
            world.note_deaths([int(i)])
    for i in [i for i in world.dead if not silent[i] and i not in world.gone]:
        log.warning("robot %d: commands again at t=%.3f; counted alive", i, world.t)
        world.dead.discard(i)
        world.revived_at.setdefault(i, world.t)


def _lockstep_deadline(world, k: int, late: list[int], t_tick: float, waited_before: bool) -> bool:
    """Robots `late` have not answered tick k within time.deadline_s. A lockstep result must
    be a function of scenario and seed, not of the host's load, so death is decided by the
    process, not by the race: a robot whose process exited, or that a stop fault of the
    scenario holds, is dead at tick k; one whose process is alive is slow and is waited for
    (up to STALL_LIMIT_S, then the run fails loudly); one on another host cannot be asked and
    is counted dead by the deadline, as `lockstep.deadline_deaths` says (such a run's hash may
    depend on load). Returns True when no robot is left to wait for."""
    verdicts = {i: world.process_faults.liveness(i) for i in late}
    dead = [i for i, v in verdicts.items() if v != "alive"]
    if dead:
        log.error("lockstep step %d: robots %s missed the %.1f s deadline (%s); counted dead", k, dead,
                  world.s.time.deadline_s, ", ".join(f"{i}: {verdicts[i]}" for i in dead))
        world.note_deaths(dead)
        world.deadline_deaths += sum(1 for i in dead if verdicts[i] == "unknown")
    slow = [i for i, v in verdicts.items() if v == "alive"]
    if not slow:
        return True
    waited = time.monotonic() - t_tick
    if waited > STALL_LIMIT_S:
        raise RuntimeError(f"lockstep step {k}: robots {slow} are alive but have not answered for {waited:.0f} s; "
                           "failing rather than counting them dead (the result would depend on the host's load)")
    if not waited_before:
        world.slow_waits += 1
        log.warning("lockstep step %d: robots %s are alive but slow (%.1f s); waiting for them", k, slow, waited)
    if world.ctl_pub is not None:  # the others must not take this silence for a vanished world
        world.ctl_pub.put(encode(Waiting(k, tuple(slow))))
    return False


def run_lockstep(world, act_sub, sense_pubs, rejects: RejectCounter, stop, answer=None) -> None:
    """Virtual time: tick, wait for every live robot's answer, integrate a control period.

    `answer(k)`, when given, runs the robots' answers to tick k in this thread (the in-process
    transport, hocbf_swarm/inproc.py): their actuation is then already on the bus and nothing is
    waited for."""
    s = world.s
    per_control = s.steps_per_control
    n = s.n_robots
    alive = tuple(range(n))
    k = 0
    start = time.monotonic()
    next_progress = 0.0
    seen: dict[int, int] = {}
    wait_s = physics_s = 0.0
    spin = s.time.spins(n + 1)
    wait = spin_wait if spin else world.doorbell.wait  # see time.wait: an idle CPU comes back slower
    pending: Callable[[], None] | None = None
    while world.step < world.n_steps and not stop.reason:
        t_tick = time.monotonic()
        world.process_faults.fire_due(world.t)  # before the tick: exact in virtual time
        _publish_sensing(world, sense_pubs, alive, k)
        if pending is not None:  # check and record the last period while the robots compute
            pending()
            pending = None
        if answer is not None:
            answer(k)
            for rid, seq in _drain_actuation(world, act_sub, rejects).items():
                seen[rid] = max(seen.get(rid, 0), seq)
            late = [i for i in alive if seen.get(i, 0) < k + 1]
            if late:  # in process, only a robot a process fault took out does not answer
                log.error("lockstep step %d: robots %s did not answer; counted dead", k, late)
                world.note_deaths(late)
                alive = tuple(i for i in alive if i not in world.dead)
        deadline = time.monotonic() + s.time.deadline_s
        waited_for_slow = False
        # Robot i answers tick k with seq k + 1.
        while answer is None and not all(seen.get(i, 0) >= k + 1 for i in alive) and not stop.reason:
            for rid, seq in _drain_actuation(world, act_sub, rejects).items():
                seen[rid] = max(seen.get(rid, 0), seq)
            if time.monotonic() > deadline:
                late = [i for i in alive if seen.get(i, 0) < k + 1]
                if _lockstep_deadline(world, k, late, t_tick, waited_for_slow):
                    alive = tuple(i for i in alive if i not in world.dead)
                    break
                waited_for_slow = True
                alive = tuple(i for i in alive if i not in world.dead)
                deadline = time.monotonic() + s.time.deadline_s
            wait(0.0002)
        t_answered = time.monotonic()
        wait_s += t_answered - t_tick
        end = min(world.n_steps, world.step + per_control)
        while world.step < end:
            _apply_released(world, rejects)
            if end - world.step > 1 and world.can_batch(end - world.step):
                pending = world.advance_batch(end - world.step)
            else:
                world.advance()
        k += 1
        physics_s += time.monotonic() - t_answered
        elapsed = time.monotonic() - start
        if elapsed >= next_progress:
            m = world.monitor
            print(f"PROGRESS {world.t:.2f} {s.duration_s:.2f} collisions={m.collisions} "
                  f"min_h_robot={m.min_h_robot:.3f} min_h_obstacle={m.min_h_obstacle:.3f} "
                  f"speed={world.t / max(elapsed, 1e-9):.1f}x", flush=True)
            next_progress += s.world.progress_period_s
    if pending is not None:
        pending()
    world.wall_s = time.monotonic() - start
    log.info("lockstep (%s): %d steps in %.2f s wall: %.2f s waiting for robots, %.2f s physics and records",
             "in process" if answer is not None else "spinning" if spin else "sleeping", k, world.wall_s, wait_s,
             physics_s)
    _final_record(world)


def _final_record(world) -> None:
    """The final state, so the records end at t = duration."""
    world.record_final()
