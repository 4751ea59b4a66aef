"""The world's step as a plain object (issue 12, item 1): `World` holds the true system, its
monitors and its recorder, and takes decoded commands; no session, no bus, no process. These
tests drive it directly, the way both transports' loops (world/clock.py) do."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.protocol.messages import Actuation, Assumed, Rejected, decode, encode
from hocbf_swarm.scenario import from_dict
from hocbf_swarm.spec import ScenarioError
from hocbf_swarm.world.world import World


def two_robots(**extra) -> object:
    data = {
        "name": "world_step", "dim": 2, "duration_s": 1.0,
        "workspace": {"lower": [0.0, 0.0], "upper": [10.0, 10.0]},
        "robots": {"start": [[2.0, 5.0], [8.0, 5.0]], "goal": [[8.0, 5.0], [2.0, 5.0]], "d_safe": 0.5,
                   "u_max": 2.0},
        "time": {"mode": "lockstep"},
    }
    for key, value in extra.items():
        data.setdefault(key, {}).update(value)
    return from_dict(data)


def command(i: int, seq: int, t: float, u, nbrs=(), lease_s: float = 60.0) -> Actuation:
    """A command whose lease the world cuts to the scenario's unless `lease_s` is shorter."""
    return Actuation(i, seq, t, np.asarray(u, dtype=float), "solved", 10.0, tuple(nbrs), lease_s=lease_s)


def test_a_held_command_moves_each_robot_by_the_exact_zero_order_hold_solution(tmp_path):
    world = World(two_robots(), tmp_path)
    p0 = world.p.copy()
    world.apply_commands([command(0, 1, 0.0, [1.0, 0.0]), command(1, 1, 0.0, [0.0, -0.5])])
    for _ in range(20):
        world.advance()
    t = 20 * world.dt
    u = np.array([[1.0, 0.0], [0.0, -0.5]])
    np.testing.assert_allclose(world.p, p0 + 0.5 * u * t**2, atol=1e-12)
    np.testing.assert_allclose(world.v, u * t, atol=1e-12)
    assert world.t == pytest.approx(t)


def test_a_batch_of_steps_gives_the_same_states_and_hash_as_single_steps(tmp_path):
    a, b = World(two_robots(), tmp_path / "a"), World(two_robots(), tmp_path / "b")
    for w in (a, b):
        w.apply_commands([command(0, 1, 0.0, [1.0, 0.3]), command(1, 1, 0.0, [-0.7, 0.2])])
    for _ in range(20):
        a.advance()
    assert b.can_batch(20)
    b.advance_batch(20)()
    np.testing.assert_allclose(a.p, b.p, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.v, b.v, rtol=0, atol=1e-12)
    assert a.step == b.step == 20


def test_an_older_or_repeated_command_is_counted_stale_and_not_applied(tmp_path):
    world = World(two_robots(), tmp_path)
    world.apply_commands([command(0, 2, 0.0, [1.0, 0.0])])
    world.apply_commands([command(0, 2, 0.0, [0.0, 1.0]), command(0, 1, 0.0, [0.0, -1.0])])
    assert world.stale_commands == 2
    np.testing.assert_array_equal(world.u_cmd[0], [1.0, 0.0])


def test_a_command_beyond_u_max_is_rejected_by_the_world_s_own_check(tmp_path):
    world = World(two_robots(), tmp_path)
    with pytest.raises(Rejected) as err:
        world.check_command(0, np.array([3.0, 0.0]))
    assert err.value.reason == "input_bound"
    world.check_command(0, np.array([1.5, -1.0]))  # within ||u|| <= 2


def test_a_robot_without_a_command_for_command_timeout_is_braked_and_counted_once(tmp_path):
    world = World(two_robots(world={"command_timeout_s": 0.05}), tmp_path)
    world.apply_commands([command(0, 1, 0.0, [2.0, 0.0]), command(1, 1, 0.0, [0.0, 0.0])])
    while not world.braked.any():  # robot 0 accelerates until it times out
        world.advance()
    assert world.t == pytest.approx(0.05, abs=2 * world.dt)
    v_before = world.v[0, 0]
    assert v_before > 0.09
    for _ in range(int(round(0.1 / world.dt))):
        world.advance()
    assert world.timeouts.tolist() == [1, 1]  # entries into the braked state, not braked steps
    # Braking opposes the velocity (at u_max) and stops the robot, never reverses it.
    assert world.v[0, 0] == pytest.approx(0.0, abs=1e-12)


def first_braked(world: World, until_s: float) -> dict[int, float]:
    """Advance the world to `until_s`; when each robot was first braked (world time)."""
    braked_at: dict[int, float] = {}
    while world.t < until_s:
        world.advance()
        for i in np.nonzero(world.braked)[0]:
            braked_at.setdefault(int(i), world.t - world.dt)
    return braked_at


def test_a_command_is_applied_within_its_lease_from_its_stamp_never_from_a_later_one(tmp_path):
    scenario = two_robots(world={"command_lease_s": 0.1})
    world = World(scenario, tmp_path)
    assert world.lease_cap_s == 0.1 == scenario.command_lease_s
    # robot 0 asks for 0.06 s, robot 1 for an hour (cut to 0.1 s) with a stamp 1 s ahead of the
    # world's clock (counted from its arrival instead)
    world.apply_commands([command(0, 1, 0.0, [1.0, 0.0], lease_s=0.06), command(1, 1, 1.0, [0.0, 1.0], lease_s=3600)])
    braked_at = first_braked(world, until_s=0.2)
    assert braked_at[0] == pytest.approx(0.06 + world.dt, abs=1.5 * world.dt)
    assert braked_at[1] == pytest.approx(0.1 + world.dt, abs=1.5 * world.dt)
    assert world.timeouts.tolist() == [1, 1]


def test_the_lease_is_checked_against_the_control_period_and_the_timeout():
    with pytest.raises(ScenarioError, match=r"world\.command_lease_s.*0\.03"):
        two_robots(world={"command_lease_s": 0.03})  # below 2 periods at 50 Hz
    with pytest.raises(ScenarioError, match=r"world\.command_lease_s.*0\.3"):
        two_robots(world={"command_lease_s": 0.3})  # above command_timeout_s
    assert two_robots().command_lease_s == two_robots().world.command_timeout_s
    with pytest.raises(ScenarioError, match=r"world\.command_lease_s.*'soon'"):
        two_robots(world={"command_lease_s": "soon"})


def test_an_auto_lease_brakes_a_robot_two_control_periods_after_its_last_command(tmp_path):
    """"auto": a command outlives the period its rows were written for by one period at most."""
    scenario = two_robots(world={"command_lease_s": "auto"}, control={"rate_hz": 25.0})
    assert scenario.command_lease_s == pytest.approx(0.08) == 2 * scenario.control_period_s
    assert two_robots(world={"command_lease_s": "60ms"}).command_lease_s == pytest.approx(0.06)
    world = World(scenario, tmp_path)
    world.apply_commands([command(0, 1, 0.0, [1.0, 0.0], lease_s=scenario.command_lease_s),
                          command(1, 1, 0.0, [0.0, 1.0], lease_s=1.0)])  # asks for more: cut to 0.08 s
    braked_at = first_braked(world, until_s=0.2)
    assert braked_at[0] == pytest.approx(0.08 + world.dt, abs=1.5 * world.dt)
    assert braked_at[1] == pytest.approx(0.08 + world.dt, abs=1.5 * world.dt)


def test_the_monitor_counts_a_collision_on_the_true_states(tmp_path):
    scenario = two_robots(robots={"start": [[4.0, 5.0], [6.0, 5.0]], "goal": [[6.0, 5.0], [4.0, 5.0]]},
                          world={"command_timeout_s": 5.0})
    world = World(scenario, tmp_path)
    world.apply_commands([command(0, 1, 0.0, [2.0, 0.0]), command(1, 1, 0.0, [-2.0, 0.0])])
    while world.t < 1.0:  # head-on at 2 m/s^2 each: within d_safe after ~0.7 s
        world.advance()
    assert world.monitor.robot_collisions >= 1
    assert world.monitor.min_h_robot < 0


def test_assumptions_are_checked_against_what_the_neighbour_really_applies(tmp_path):
    world = World(two_robots(), tmp_path)
    # Robot 0 assumed robot 1 holds u = 0; robot 1 applies (0, -0.5): an error of 0.5.
    world.apply_commands([command(0, 1, 0.0, [1.0, 0.0], [Assumed(1, np.zeros(2), 0.02)]),
                          command(1, 1, 0.0, [0.0, -0.5])])
    summary = world.assumptions.summary()
    assert summary["samples"] == 1
    assert summary["max"] == pytest.approx(0.5)


def test_sensing_carries_the_true_state_through_the_codec(tmp_path):
    world = World(two_robots(), tmp_path)
    world.apply_commands([command(0, 1, 0.0, [1.0, 0.0]), command(1, 1, 0.0, [0.0, 0.0])])
    for _ in range(10):
        world.advance()
    msg = decode(encode(world.sense_message(0, alive=(0, 1))), "sense", 2, 0)
    np.testing.assert_array_equal(msg.p, world.p[0])
    np.testing.assert_array_equal(msg.v, world.v[0])
    assert (msg.step, msg.alive) == (10, (0, 1))


def test_a_dead_robot_is_braked_and_stays_dead(tmp_path):
    world = World(two_robots(), tmp_path)
    world.apply_commands([command(0, 1, 0.0, [2.0, 0.0]), command(1, 1, 0.0, [0.0, 0.0])])
    for _ in range(50):
        world.advance()
    world.note_deaths([0])
    assert 0 in world.dead and world.dead_at[0] == pytest.approx(world.t)
    speed = world.v[0, 0]
    for _ in range(200):
        world.advance()
    assert world.v[0, 0] < speed  # the world brakes it: nobody commands it any more


class _Queue:
    """What the world drains: (key, bytes) samples, as an Inbox gives them."""

    def __init__(self, samples) -> None:
        self.samples = list(samples)

    def try_recv(self):
        return self.samples.pop(0) if self.samples else None


def test_a_command_that_queued_too_long_is_dropped_and_counted_never_applied(tmp_path):
    """Realtime, latest value: a command older than world.max_command_age_s on arrival waited
    in a queue (a CPU-starved host's socket buffers); applying it would act on a state long
    gone, so it is rejected ("too_old"), counted, and the robot is left to the timeout."""
    from hocbf_swarm.protocol.inbox import Received
    from hocbf_swarm.protocol.messages import RejectCounter
    from hocbf_swarm.world.clock import _apply_released, _drain_actuation

    world = World(two_robots(time={"mode": "realtime"}), tmp_path)
    world.step = int(round(1.0 / world.dt))  # t = 1 s
    rejects = RejectCounter()
    old = encode(command(0, 40, 0.70, [2.0, 0.0]))  # 0.3 s old > 0.25 s
    fresh = encode(command(1, 49, 0.98, [0.0, 1.0]))
    _drain_actuation(world, _Queue([Received("swarm/r/act/0", old), Received("swarm/r/act/1", fresh)]), rejects)
    _apply_released(world, rejects)
    assert rejects.as_dict() == {"act:too_old": 1}
    assert world.commands_too_old.tolist() == [1, 0]
    np.testing.assert_array_equal(world.u_cmd, [[0.0, 0.0], [0.0, 1.0]])
    summary = world.summary("running", rejects, [])
    assert summary["commands_too_old"] == [1, 0]
    assert summary["command_age_s"]["max"] == pytest.approx(0.30, rel=0.05)


def test_a_command_that_waited_out_the_worlds_own_stall_is_dropped_not_refused(tmp_path):
    """After the world's clock slipped (SIGSTOP, an overloaded host), the commands robots computed
    before it, from sensing the stall made stale, reach it late: dropped and counted as too old,
    but not refused as if a network had delayed them. One computed after the slip (beyond the
    robots' clock lead) and as old is refused as before."""
    from hocbf_swarm.protocol.inbox import Received
    from hocbf_swarm.protocol.messages import RejectCounter
    from hocbf_swarm.world.clock import _drain_actuation

    world = World(two_robots(time={"mode": "realtime"}), tmp_path)
    world.slipped_at_t = 1.0  # the stall ended at t = 1 s
    world.step = int(round(1.4 / world.dt))
    lead = world.s.clock_lead_s
    rejects = RejectCounter()
    queued = encode(command(0, 60, 1.0 + 0.5 * lead, [2.0, 0.0]))  # within the lead: computed in the stall
    delayed = encode(command(1, 61, 1.0 + 2.0 * lead, [0.0, 1.0]))  # after it, and 0.3 s old
    _drain_actuation(world, _Queue([Received("swarm/r/act/0", queued), Received("swarm/r/act/1", delayed)]), rejects)
    assert world.commands_too_old.tolist() == [1, 1] and world.commands_over_stall == 1
    assert rejects.as_dict() == {"act:too_old": 1} and rejects.senders() == {"act/1": 1}
    assert world.summary("running", rejects, [])["realtime"]["commands_over_stall"] == 1
