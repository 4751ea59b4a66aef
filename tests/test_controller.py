"""The per-robot controller (3.42): what it computes must not depend on message order."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.agents.estimators import PeerState
from hocbf_swarm.scenario import load


def test_the_input_does_not_depend_on_the_order_peers_are_listed_in():
    # Two neighbours mirrored about robot 0's heading are exactly equidistant: their rows
    # must still enter the QP in one order, or lockstep runs stop being bit-identical.
    s = load("crossing")
    p, v = np.array([5.0, 5.0]), np.array([0.3, 0.3])
    a = PeerState(1, 3, 0.0, np.array([6.0, 5.5]), np.array([-0.2, 0.1]), np.array([0.5, -0.1]))
    b = PeerState(2, 3, 0.0, np.array([5.5, 6.0]), np.array([0.1, -0.2]), np.array([-0.1, 0.5]))
    assert np.linalg.norm(a.p - p) == np.linalg.norm(b.p - p)
    first = Controller(s, 0).step(np.concatenate([p, v]), [a, b], 0.0)
    second = Controller(s, 0).step(np.concatenate([p, v]), [b, a], 0.0)
    assert first.u.tobytes() == second.u.tobytes()
    assert [n.id for n in first.neighbours] == [n.id for n in second.neighbours] == [1, 2]


def ring_of_peers(n: int, radius: float, p0: np.ndarray) -> list[PeerState]:
    angles = 2 * np.pi * np.arange(n) / n
    return [PeerState(j + 1, 1, 0.0, p0 + radius * np.array([np.cos(a), np.sin(a)]), np.zeros(2), np.zeros(2))
            for j, a in enumerate(angles)]


def big_swap(n: int, *sets: str):
    from hocbf_swarm.scenario import apply_overrides, builtin_path, from_dict, read_file
    data = read_file(builtin_path("stress/swap16"))
    angles = 2 * np.pi * np.arange(n) / n
    data["robots"]["start"] = (5 + 3.5 * np.stack([np.cos(angles), np.sin(angles)], 1)).tolist()
    data["robots"]["goal"] = (5 - 3.5 * np.stack([np.cos(angles), np.sin(angles)], 1)).tolist()
    return from_dict(apply_overrides(data, list(sets)))


def test_every_robot_within_r_enters_the_qp_by_default_and_the_qp_grows_to_hold_them():
    s = big_swap(24)
    ctrl = Controller(s, 0)
    p0 = np.array([5.0, 5.0])
    peers = ring_of_peers(23, 1.2, p0)
    out = ctrl.step(np.concatenate([p0, np.zeros(2)]), peers, 0.0)
    assert len(out.neighbours) == 23 and out.candidates == 23
    assert out.rows == 4 + 23 and ctrl.qp.max_rows >= out.rows
    assert ctrl.cap_exceeded_steps == 0


def test_a_cap_keeps_the_most_urgent_neighbours_not_the_nearest_and_counts_what_it_left_out():
    s = big_swap(8, "control.max_neighbours=2")
    ctrl = Controller(s, 0)
    p0 = np.array([5.0, 5.0])
    near_idle = [PeerState(j, 1, 0.0, p0 + np.array([0.9, 0.2 * j]), np.zeros(2), np.zeros(2)) for j in (1, 2)]
    # Farther, but closing at 3 m/s: the braking barrier ranks it first.
    fast = PeerState(3, 1, 0.0, p0 + np.array([-2.5, 0.0]), np.array([3.0, 0.0]), np.zeros(2))
    out = ctrl.step(np.concatenate([p0, np.zeros(2)]), [*near_idle, fast], 0.0)
    assert out.candidates == 3 and len(out.neighbours) == 2
    assert 3 in [a.id for a in out.neighbours]
    assert ctrl.cap_exceeded_steps == 1


def test_the_deadlock_breaker_turns_the_nominal_of_a_stuck_robot_clockwise_then_resumes():
    from hocbf_swarm.agents.nominal import DeadlockBreaker

    breaker = DeadlockBreaker(after_s=1.0, detour_s=1.5, angle_rad=np.pi / 2, speed_mps=0.05,
                              goal_tolerance_m=0.1, min_nominal=0.2)
    p, v, goal = np.zeros(2), np.zeros(2), np.array([5.0, 0.0])
    u_nom = np.array([2.0, 0.0])
    for k in range(50):  # 1 s of standstill at 50 Hz: not yet
        assert np.array_equal(breaker.nominal(k * 0.02, p, v, u_nom, goal), u_nom)
    turned = breaker.nominal(1.0, p, v, u_nom, goal)
    assert turned == pytest.approx([0.0, -2.0])  # clockwise: "keep right"
    assert breaker.detours == 1
    assert breaker.nominal(2.4, p, v, u_nom, goal) == pytest.approx([0.0, -2.0])
    assert np.array_equal(breaker.nominal(2.6, p, np.array([0.5, 0.0]), u_nom, goal), u_nom)


def test_a_sidestep_that_cancels_the_pull_to_the_goal_does_not_hide_a_standstill():
    """The leader_failure survivor: the keep-right bias balanced its tracking input, so the
    biased nominal was ~0 and the breaker never fired; it judges the unbiased intent."""
    from hocbf_swarm.agents.nominal import DeadlockBreaker

    p, v, goal = np.zeros(2), np.zeros(2), np.array([1.0, 0.0])
    intent, biased = np.array([1.0, 0.0]), np.array([0.01, 0.0])  # the bias nearly cancels the pull
    blind = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2)
    judged = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2)
    for k in range(80):
        blind.nominal(k * 0.02, p, v, biased, goal)
        judged.nominal(k * 0.02, p, v, biased, goal, intent)
    assert blind.detours == 0 and judged.detours == 1


def test_a_detour_that_led_nowhere_is_followed_by_one_the_other_way():
    from hocbf_swarm.agents.nominal import DeadlockBreaker

    breaker = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2)
    p, v, goal, u_nom = np.zeros(2), np.zeros(2), np.array([5.0, 0.0]), np.array([2.0, 0.0])
    t, turns = 0.0, []
    for _ in range(3):  # stuck, detoured, still stuck where it started: three detours
        while breaker.detours == len(turns):
            out = breaker.nominal(t, p, v, u_nom, goal)
            t += 0.02
        turns.append(out)
        t = breaker.detour_until
    assert turns[0] == pytest.approx([0.0, -2.0]) and turns[1] == pytest.approx([0.0, 2.0])
    assert turns[2] == pytest.approx([0.0, -2.0])
    freed = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2)
    for k in range(51):
        freed.nominal(k * 0.02, p, v, u_nom, goal)
    nearer = np.array([2.0, 0.0])  # the detour got it 2 m nearer: the same hand again
    for k in range(200, 251):
        out = freed.nominal(k * 0.02, nearer, v, u_nom, goal)
    assert freed.detours == 2 and out == pytest.approx([0.0, -2.0])


def test_a_robot_moving_or_at_its_goal_is_never_detoured():
    from hocbf_swarm.agents.nominal import DeadlockBreaker

    breaker = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2)
    u_nom = np.array([2.0, 0.0])
    for k in range(200):  # 0.3 m/s along x, where it is as well as in its speed
        assert np.array_equal(breaker.nominal(k * 0.02, np.array([0.006 * k, 0.0]), np.array([0.3, 0.0]), u_nom,
                                              np.array([5.0, 0.0])), u_nom)
        assert np.array_equal(breaker.nominal(k * 0.02, np.zeros(2), np.zeros(2), u_nom, np.array([0.05, 0.0])),
                              u_nom)
    assert breaker.detours == 0


def flips(u: np.ndarray) -> int:
    """Steps at which an input component reverses by more than 1 m/s^2: a two-step cycle."""
    return int(((u[1:] * u[:-1] < 0) & (np.abs(u[1:] - u[:-1]) > 1.0)).sum())


@pytest.mark.parametrize("delay", ["0ms", "100ms"])
def test_predict_does_not_chatter_in_a_corridor_too_narrow_to_pass(delay):
    """The case that locked `predict` into a period-2 cycle when it extrapolated the
    neighbour with its last input (u +-1.96 m/s^2 every step, 516 of 1250 QPs infeasible,
    h just below 0 for 16 s): now a standstill, with no reversal and no infeasible step."""
    from hocbf_swarm.simulate import simulate

    s = load("stress/corridor_blocked", ["estimator=predict", f"network.delay={delay}",
                                                         "control.deadlock_after_s=0"])
    r = simulate(s, peer_states="shared", network=True)
    every = int(round(1 / (s.control.rate_hz * s.world.physics_dt_s)))
    u = r.u[::every]
    assert flips(u[:, 0, 0]) == 0 and flips(u[:, 1, 0]) == 0
    assert r.infeasible == 0
    assert r.monitor.collisions == 0 and r.monitor.min_h_robot > 0


def _doorway_boxes():
    from hocbf_swarm.agents.nominal import Boxes

    # stress/doorway12: a wall across x = 5.8..6.2 with a doorway at y = 3.25..4.75, room 12 x 8
    return Boxes(np.array([[5.8, 0.0], [5.8, 4.75]]), np.array([[6.2, 3.25], [6.2, 8.0]]), 0.2,
                 np.array([0.0, 0.0]), np.array([12.0, 8.0]))


def test_a_robot_pressed_to_a_wall_goes_round_by_the_nearer_open_end_of_its_face():
    from hocbf_swarm.agents.nominal import shorter_way_round

    boxes = _doorway_boxes()
    # pressed to the upper box at y = 6, goal straight through it: the doorway below, not the top
    assert shorter_way_round(np.array([5.6, 6.0]), np.array([9.0, 6.0]), boxes) == pytest.approx([0.0, -1.0])
    # on the far side, under the doorway: up to it; the box's other end meets the room's wall
    assert shorter_way_round(np.array([6.4, 1.0]), np.array([3.0, 1.0]), boxes) == pytest.approx([0.0, 1.0])
    # near the top of the upper box the top end is nearer, but it is closed by the room's wall
    assert shorter_way_round(np.array([5.6, 7.5]), np.array([9.0, 7.5]), boxes) == pytest.approx([0.0, -1.0])
    # a box behind the robot, or one out of contact, is not in its way
    assert shorter_way_round(np.array([5.6, 6.0]), np.array([1.0, 6.0]), boxes) is None
    assert shorter_way_round(np.array([4.0, 6.0]), np.array([9.0, 6.0]), boxes) is None


def test_without_the_room_a_box_is_gone_round_by_the_end_that_makes_the_shorter_path():
    from hocbf_swarm.agents.nominal import Boxes, shorter_way_round

    box = Boxes(np.array([[0.0, -1.0]]), np.array([[0.4, 3.0]]), 0.2)
    # the goal lies beyond the box and below the robot: round the lower end, though it is farther
    assert shorter_way_round(np.array([-0.2, 1.5]), np.array([3.0, -0.5]), box) == pytest.approx([0.0, -1.0])
    assert shorter_way_round(np.array([-0.2, 0.5]), np.array([3.0, 1.0]), box) == pytest.approx([0.0, -1.0])
    assert shorter_way_round(np.array([-0.2, 1.5]), np.array([3.0, 1.5]), box) == pytest.approx([0.0, 1.0])


def test_a_breaker_that_knows_the_boxes_detours_towards_the_doorway_every_time():
    from hocbf_swarm.agents.nominal import DeadlockBreaker

    p, v, goal = np.array([5.6, 6.0]), np.zeros(2), np.array([9.0, 6.0])
    u_nom = goal - p
    for boxes in (_doorway_boxes(), None):
        breaker = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2, boxes=boxes)
        turns, t = [], 0.0
        for _ in range(3):  # stuck at the same spot each time: no progress from any detour
            while breaker.detours == len(turns):
                out = breaker.nominal(t, p, v, u_nom, goal)
                t += 0.02
            turns.append(np.sign(out[1]))
            t += 1.5
        # with the boxes every detour heads down to the doorway; without, the hands alternate
        assert turns == ([-1.0] * 3 if boxes is not None else [-1.0, 1.0, -1.0])


def test_a_robot_moving_steadily_to_a_fixed_goal_or_after_a_moving_one_is_not_in_a_deadlock():
    from hocbf_swarm.agents.nominal import DeadlockBreaker

    u_nom = np.array([2.0, 0.0])
    creeping = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2)
    for k in range(300):  # 0.1 m/s towards a fixed goal: above 0.05 m/s, never stuck
        creeping.nominal(k * 0.02, np.array([0.002 * k, 0.0]), np.array([0.1, 0.0]), u_nom, np.array([5.0, 0.0]))
    chasing = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2)
    for k in range(300):  # a formation slot 1 m ahead moving as fast as the robot: no progress, not stuck
        p = np.array([0.01 * k, 0.0])
        chasing.nominal(k * 0.02, p, np.array([0.5, 0.0]), u_nom, p + np.array([1.0, 0.0]))
    assert (creeping.detours, chasing.detours) == (0, 0)


def test_a_box_beside_the_way_is_not_gone_round():
    from hocbf_swarm.agents.nominal import Boxes, shorter_way_round

    # a corridor's wall below a robot whose goal lies along it: the box is beside, not in the way
    wall = Boxes(np.array([[0.0, -1.0]]), np.array([[10.0, 0.0]]), 0.2)
    assert shorter_way_round(np.array([5.0, 0.25]), np.array([9.0, 0.0]), wall) is None
    assert shorter_way_round(np.array([5.0, 0.25]), np.array([5.5, -3.0]), wall) is not None


def test_a_detour_round_a_box_ends_at_the_doorway_not_after_its_time():
    from hocbf_swarm.agents.nominal import DeadlockBreaker

    breaker = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2, boxes=_doorway_boxes())
    goal, v = np.array([9.0, 6.0]), np.zeros(2)
    pressed, t = np.array([5.6, 6.0]), 0.0
    while not breaker.detours:
        breaker.nominal(t, pressed, v, goal - pressed, goal)
        t += 0.02
    sliding = np.array([5.6, 5.2])  # still against the upper box, on the way down
    assert breaker.nominal(t, sliding, v, goal - sliding, goal) == pytest.approx([0.8, -3.4])  # turned clockwise
    opening = np.array([5.6, 4.5])  # in front of the doorway, 0.4 s into the 1.5 s detour
    assert np.array_equal(breaker.nominal(t + 0.4, opening, v, goal - opening, goal), goal - opening)


def test_a_robot_that_jiggles_on_the_spot_is_stuck_though_never_slow_for_a_second():
    """stress/swap16 under bursts of loss, seed 4: a robot rocked at 0.01-0.25 m/s behind a
    neighbour parked at its goal for 8 s; its speed rose above 0.05 m/s every ~0.6 s, so the
    speed test never ran a second on end. Its net motion over 3 s says it is stuck."""
    from hocbf_swarm.agents.nominal import STILL_WINDOWS, DeadlockBreaker

    goal, u_nom = np.array([5.0, 0.0]), np.array([2.0, 0.0])
    rocking = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2)
    fired_at = None
    for k in range(250):  # back and forth over 2 cm at up to 0.2 m/s, a period of 0.6 s
        t = k * 0.02
        p = np.array([0.01 * np.sin(2 * np.pi * t / 0.6), 0.0])
        v = np.array([0.01 * 2 * np.pi / 0.6 * np.cos(2 * np.pi * t / 0.6), 0.0])
        rocking.nominal(t, p, v, u_nom, goal)
        if rocking.detours and fired_at is None:
            fired_at = t
    assert fired_at == pytest.approx(STILL_WINDOWS * 1.0, abs=0.05)
    # the same speeds while it makes way (0.1 m/s on average) never look stuck
    moving = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2)
    for k in range(250):
        t = k * 0.02
        p = np.array([0.1 * t + 0.01 * np.sin(2 * np.pi * t / 0.6), 0.0])
        moving.nominal(t, p, np.array([0.1 + 0.1 * np.cos(2 * np.pi * t / 0.6), 0.0]), u_nom, goal)
    assert moving.detours == 0


def test_the_doorway_is_found_and_corridors_and_lone_boxes_are_not():
    from hocbf_swarm.agents.nominal import Boxes, Door, find_doors

    assert find_doors(_doorway_boxes()) == (Door(0, 5.8, 6.2, 3.25, 4.75),)
    # stress/corridor_pass: 6 m long, 1.05 m wide, longer than wide: a corridor, not a door
    corridor = Boxes(np.array([[3.0, 0.0], [3.0, 2.525]]), np.array([[9.0, 1.475], [9.0, 4.0]]), 0.2)
    assert find_doors(corridor) == ()
    # the same wall turned: a door on the other axis
    turned = Boxes(np.array([[0.0, 5.8], [4.75, 5.8]]), np.array([[3.25, 6.2], [8.0, 6.2]]), 0.2)
    assert find_doors(turned) == (Door(1, 5.8, 6.2, 3.25, 4.75),)
    # a gap too narrow for two lanes (4 r_safe), or with a box in it, is not a door
    narrow = Boxes(np.array([[5.8, 0.0], [5.8, 4.0]]), np.array([[6.2, 3.25], [6.2, 8.0]]), 0.2)
    plugged = Boxes(np.array([[5.8, 0.0], [5.8, 4.75], [5.9, 3.9]]),
                    np.array([[6.2, 3.25], [6.2, 8.0], [6.1, 4.1]]), 0.2)
    assert find_doors(narrow) == () and find_doors(plugged) == ()


def test_each_stream_through_a_door_takes_the_lane_on_its_right():
    from hocbf_swarm.agents.nominal import LANE_EXIT_M, Door, door_aim

    door, r = Door(0, 5.8, 6.2, 3.25, 4.75), 0.2
    low, high = 3.25 + r + 0.1, 4.75 - r - 0.1  # the lanes, 0.1 m inside the band of centres
    exit_right, exit_left = 6.2 + r + LANE_EXIT_M, 5.8 - r - LANE_EXIT_M
    # eastbound (+x): its right is -y, the lower lane; westbound: the upper
    assert door_aim(np.array([5.6, 3.0]), np.array([10.5, 2.0]), door, r) == pytest.approx([exit_right, low])
    assert door_aim(np.array([6.4, 3.0]), np.array([1.5, 2.0]), door, r) == pytest.approx([exit_left, high])
    # in the door, and in the first half of its lane beyond it, still the lane
    assert door_aim(np.array([6.0, 4.0]), np.array([10.5, 6.0]), door, r) == pytest.approx([exit_right, low])
    assert door_aim(np.array([7.0, 3.6]), np.array([10.5, 6.0]), door, r) == pytest.approx([exit_right, low])
    # through, on the goal's side beside the gap, far from the mouth, or bound for this side: no lane
    assert door_aim(np.array([7.5, 3.6]), np.array([10.5, 6.0]), door, r) is None
    assert door_aim(np.array([6.5, 2.0]), np.array([10.5, 2.0]), door, r) is None
    assert door_aim(np.array([4.0, 4.0]), np.array([10.5, 4.0]), door, r) is None
    assert door_aim(np.array([5.6, 1.0]), np.array([10.5, 1.0]), door, r) is None
    assert door_aim(np.array([3.0, 4.0]), np.array([1.5, 4.0]), door, r) is None
    # in the mouth on its goal's side, as if it had come through: out of the doorway along its lane
    assert door_aim(np.array([5.6, 4.0]), np.array([1.5, 4.0]), door, r) == pytest.approx([exit_left, high])
    # a goal just beyond the wall ends the lane level with it, so the PD does not pull past it
    assert door_aim(np.array([5.6, 4.0]), np.array([6.9, 4.0]), door, r) == pytest.approx([6.9, low])
    # the wall turned (crossing along y): northbound's right is +x, the upper end of the gap
    turned = Door(1, 5.8, 6.2, 3.25, 4.75)
    assert door_aim(np.array([4.0, 5.6]), np.array([4.0, 10.0]), turned, r) == pytest.approx([high, exit_right])
    assert door_aim(np.array([4.0, 6.4]), np.array([4.0, 1.0]), turned, r) == pytest.approx([low, exit_left])


def test_the_breaker_pulls_a_robot_at_a_door_along_its_lane_by_moving_the_pds_aim():
    from hocbf_swarm.agents.nominal import DeadlockBreaker, door_aim, find_doors

    boxes = _doorway_boxes()
    breaker = DeadlockBreaker(1.0, 1.5, np.pi / 2, 0.05, 0.1, 0.2, boxes=boxes, kp=1.0, doors=find_doors(boxes))
    p, v, goal = np.array([5.6, 3.0]), np.array([0.5, 0.0]), np.array([10.5, 2.0])
    u_nom = -1.0 * (p - goal) - 2.0 * v  # (3.43), kp = 1, kv = 2
    aim = door_aim(p, goal, breaker.doors[0], 0.2)
    assert breaker.nominal(0.0, p, v, u_nom, goal) == pytest.approx(-1.0 * (p - aim) - 2.0 * v)
    far = np.array([2.0, 2.0])  # away from the door: the PD as it was
    assert np.array_equal(breaker.nominal(0.02, far, v, -(far - goal) - 2.0 * v, goal), -(far - goal) - 2.0 * v)
