"""Nominal goal-tracking input: the PD law (3.43), u_nom = -k_p (p - p_des) - k_v v."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from hocbf_swarm.geometry.obstacles import box_distance

Array = npt.NDArray[np.float64]


def pd_nominal(p: Array, v: Array, p_des: Array, kp: float, kv: float) -> Array:
    """(3.43); broadcasts over leading axes so it serves one robot or a whole swarm."""
    return -kp * (np.asarray(p) - np.asarray(p_des)) - kv * np.asarray(v)


def keep_right_bias(p: Array, p_nbrs: Array, goal: Array, gain: float, radius: float,
                    d_safe: float) -> Array:
    """A sidestep that breaks the symmetric deadlocks of CBF-QPs (not in the thesis).

    Two robots whose PD inputs point straight through each other stop face to face: the
    HOCBF blocks the approach and nothing pushes sideways. For every neighbour j within
    `radius` that lies ahead (towards the goal) and nearer than the goal, this adds `gain` times a unit vector
    perpendicular to p_j - p_i, turned clockwise in the horizontal plane ("keep right"),
    weighted from 1 at d_safe to 0 at `radius`. All robots use the same hand, so two robots
    that meet sidestep in opposite directions and pass. gain = 0 gives the pure (3.43).
    """
    return keep_right_biases(np.asarray(p)[None, :], [p_nbrs], np.asarray(goal)[None, :], gain, radius, d_safe)[0]


def keep_right_biases(p: Array, p_nbrs: list[Array], goals: Array, gain: float, radius: float,
                      d_safe: float) -> Array:
    """`keep_right_bias` of B robots at p (B, d), each with its neighbours p_nbrs[r] (k_r, d)
    and goal goals[r]: every pair in one pass, the products through BLAS robot by robot, so
    that each robot's bias has the bits it has alone (agents/batch.py)."""
    bias = np.zeros_like(p)
    counts = [len(q) for q in p_nbrs]
    if gain == 0.0 or not any(counts):
        return bias
    rel = np.concatenate([q for q in p_nbrs if len(q)]) - np.repeat(p, counts, axis=0)
    dist = np.sqrt((rel * rel).sum(axis=1))  # np.linalg.norm(rel, axis=1), with less around it
    # A neighbour beyond the goal is not in the way: biasing for it would park the robot off
    # its goal, where the PD's pull kp |p - g| balances the sidestep.
    to_goal = goals - p
    bounds = np.cumsum([0] + counts)
    ahead = np.concatenate([rel[a:b] @ to_goal[r] > 0 for r, (a, b) in enumerate(zip(bounds[:-1], bounds[1:]))])
    reach = np.repeat([np.sqrt(t @ t) for t in to_goal], counts)
    weight = np.minimum(np.maximum((radius - dist) / max(radius - d_safe, 1e-9), 0.0), 1.0) * (ahead & (dist < reach))
    unit = rel / np.maximum(dist, 1e-9)[:, None]
    right = np.zeros_like(unit)
    right[:, 0], right[:, 1] = unit[:, 1], -unit[:, 0]  # clockwise about the vertical axis
    pushes = weight[:, None] * right
    for r, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        if b > a:
            bias[r] = gain * pushes[a:b].sum(axis=0)
    return bias


DETOUR_PROGRESS_M = 0.25  # a detour that brought the robot less than this nearer its goal failed
BOX_CONTACT = 1.5  # a box within this many r_safe of the robot is what it is pressed against
STILL_WINDOWS = 3.0  # x after_s: a robot whose net motion over this long is below STILL_M is stuck too
STILL_M = 0.05


@dataclass(frozen=True)
class Boxes:
    """The static boxes a robot can be pressed against, and the workspace they may close on:
    what the deadlock breaker needs to go round a box the shorter way (`shorter_way_round`)."""

    lower: Array  # (B, 2) m
    upper: Array  # (B, 2) m
    clearance_m: float  # the robot's r_safe (with its margin): how far its centre stays from a box
    ws_lower: Array | None = None  # the workspace's corners when it has walls, else None
    ws_upper: Array | None = None


def shorter_way_round(p: Array, goal: Array, boxes: Boxes) -> Array | None:
    """The direction along the face of the box a robot is pressed against that leads round it
    the shorter way to its goal (a unit vector in the plane), or None: no box within
    BOX_CONTACT x r_safe is in the way (the way to the goal points into its face more than along it,
    so the pull along the face that would slide the robot round is the weaker part), or both
    ends of its face are closed.

    The face is the box's side nearest p; its two ends, each r_safe beyond the box's corner
    along the face, are where a robot sliding along it can turn round. Each is scored by the
    path p -> end -> goal; an end whose gap to the workspace's wall is narrower than 2 r_safe
    is closed (the boxes of a wall across a room reach its walls: only the doorway is open).
    A PD nominal pulls a robot to the foot of the perpendicular from its goal, where the two
    ways are nearly equal and the pull along the face is weak; this is what a robot that knows
    the boxes (every robot does: they are the scenario's) can choose instead of a guess."""
    if len(boxes.lower) == 0 or len(p) != 2:
        return None
    gaps = box_distance(p[None, :], boxes.lower, boxes.upper)[0]
    k = int(np.argmin(gaps))
    if gaps[k] <= 0.0 or gaps[k] > BOX_CONTACT * boxes.clearance_m:
        return None
    nearest = np.clip(p, boxes.lower[k], boxes.upper[k])
    normal_axis = int(np.argmax(np.abs(p - nearest)))
    along = 1 - normal_axis
    into = (nearest - p)[normal_axis] / gaps[k] * (goal - p)[normal_axis]
    if into <= abs((goal - p)[along]):
        return None  # the goal lies more along the face than through it: the box is beside, not in the way
    r = boxes.clearance_m
    best, best_len = None, np.inf
    for sign, corner in ((1.0, boxes.upper[k][along]), (-1.0, boxes.lower[k][along])):
        end = p.copy()
        end[along] = corner + sign * r
        if boxes.ws_lower is not None and boxes.ws_upper is not None:
            room = (boxes.ws_upper[along] - corner) if sign > 0 else (corner - boxes.ws_lower[along])
            if room < 2.0 * r:
                continue
        length = float(np.linalg.norm(end - p) + np.linalg.norm(goal - end))
        if length < best_len:
            best_len = length
            best = np.zeros(2)
            best[along] = sign
    return best


DOOR_APPROACH_M = 1.0  # a robot this near a door's mouth, with its goal beyond the wall, takes its lane
LANE_INSET_M = 0.1  # a lane runs this far inside the band of centres the door leaves, on the right
LANE_EXIT_M = 1.5  # and ends this far beyond the far face grown by r_safe (or at the goal, if nearer)


@dataclass(frozen=True)
class Door:
    """A gap between two boxes in line across a wall no thicker than the gap is wide (a corridor
    is longer than wide: there the keep-right sidestep serves): a bottleneck that two streams
    can share only in lanes, each on its right (`door_aim`)."""

    normal_axis: int  # the axis a robot crosses the wall along
    wall_lo: float  # m, the wall's faces on that axis
    wall_hi: float
    gap_lo: float  # m, the gap on the other axis
    gap_hi: float


def find_doors(boxes: Boxes) -> tuple[Door, ...]:
    """The doors among `boxes` (`Door`): pairs of boxes that span the same extent of one axis
    (one wall, no thicker than the gap between them is wide) with a gap on the other axis that
    holds two lanes (wider than 4 r_safe) and no box inside it."""
    doors = []
    r = boxes.clearance_m
    lower, upper = np.asarray(boxes.lower, dtype=float), np.asarray(boxes.upper, dtype=float)
    for a in range(len(lower)):
        for b in range(len(lower)):
            for n in (0, 1):
                m = 1 - n
                if not (lower[a][n] == lower[b][n] and upper[a][n] == upper[b][n] and upper[a][m] < lower[b][m]):
                    continue
                gap_lo, gap_hi = float(upper[a][m]), float(lower[b][m])
                thickness = float(upper[a][n] - lower[a][n])
                inside = [(lower[k][m] < gap_hi and upper[k][m] > gap_lo and lower[k][n] < upper[a][n]
                           and upper[k][n] > lower[a][n]) for k in range(len(lower)) if k not in (a, b)]
                if gap_hi - gap_lo > 4.0 * r and thickness <= gap_hi - gap_lo and not any(inside):
                    doors.append(Door(n, float(lower[a][n]), float(upper[a][n]), gap_lo, gap_hi))
    return tuple(doors)


def door_aim(p: Array, goal: Array, door: Door, clearance_m: float) -> Array | None:
    """Where a robot at p bound for `goal` beyond `door`'s wall heads instead of its goal (the
    end of its lane: LANE_EXIT_M past the far face grown by r_safe, or level with its goal if
    that is nearer), or None: its goal is on its own side, it is more than DOOR_APPROACH_M
    from the mouth, or it is through (half way along the lane's part beyond the wall; a robot
    beyond the wall but beside the gap never came through it).

    The lane is the one on the robot's right as it crosses (the hand of the keep-right
    sidestep), LANE_INSET_M inside the band of centres [gap_lo + r_safe, gap_hi - r_safe]. Two
    streams that meet in the door are then in different lanes; without them a robot slid along
    the wall to the door's corner and met one from the other side, which had slid to the same
    corner, face to face, and both backed off (`stress/doorway12` under 100 ms and 30 % loss).
    The aim is far beyond the wall so that the PD does not slow a robot in the door, where the
    one behind it waits."""
    n, m = door.normal_axis, 1 - door.normal_axis
    r = clearance_m
    if goal[n] > door.wall_hi:
        heading = 1.0
    elif goal[n] < door.wall_lo:
        heading = -1.0
    else:
        return None
    face, far = (door.wall_lo, door.wall_hi) if heading > 0 else (door.wall_hi, door.wall_lo)
    exit_m = min(r + LANE_EXIT_M, (goal[n] - far) * heading)
    beyond = (p[n] - far) * heading  # how far past the far face
    if beyond > 0.5 * exit_m or (beyond > 0 and not door.gap_lo <= p[m] <= door.gap_hi):
        return None
    before = (face - p[n]) * heading  # how far before the near face
    along_gap = max(door.gap_lo - p[m], p[m] - door.gap_hi, 0.0)
    if before > DOOR_APPROACH_M + r or along_gap > DOOR_APPROACH_M:
        return None
    right = -heading if n == 0 else heading  # the robot's right hand, on the other axis (clockwise of its heading)
    aim = np.array(p, dtype=float)
    aim[m] = door.gap_hi - r - LANE_INSET_M if right > 0 else door.gap_lo + r + LANE_INSET_M
    aim[n] = far + heading * exit_m
    return aim


@dataclass
class DeadlockBreaker:
    """Detours out of the standstills that conservative barriers produce (not in the thesis).

    Robots pressed together by nominals that point through each other stop: every barrier
    is at its margin, the QP's answer is zero, and nothing changes. WAE (2017) break such
    deadlocks by perturbing the nominal input. Here a robot that has been slower than
    `speed_mps` for `after_s` while far from its goal (and with a nominal that wants to move)
    turns its nominal by `angle_rad` clockwise, the same hand for everyone, for `detour_s`,
    then resumes; if it is still stuck it detours again, and if the last detour brought it
    less than DETOUR_PROGRESS_M nearer its goal, the other way (a wall met head-on has two
    ends; one hand for all sent half of `stress/doorway12` into the corners). The QP still filters every input,
    so a detour can never cost safety, only time. Deterministic: it depends on the robot's own
    states alone.

    A robot pressed against a box (`boxes`, the scenario's) detours the way `shorter_way_round`
    says instead: towards the nearer open end of the face, the hand that turns its nominal
    that way, whatever the last detour did, and until the box is no longer in its way (it has
    come round the end), not for `detour_s` on end. Without the first a robot in
    `stress/doorway12` pressed to the wall took the far end first in half its stops and lost a
    detour's cycle (~5 s) to it; without the second, a robot far from its goal (whose turned PD
    is at the input bound) raced along the wall past the doorway, and back.

    Two more rules, each for a standstill the above left:
    - A robot near a door (`find_doors`) with its goal beyond the wall is pulled along the lane
      on its right (`door_aim`) instead of towards its goal: the PD's aim moves, by
      kp (aim - goal) on its input, and the breaker judges progress by the aim.
    - A robot whose net motion over STILL_WINDOWS x `after_s` is below STILL_M is stuck too,
      however it jiggles: in `stress/swap16` under bursts of loss a robot rocked at 0.01-0.25 m/s
      for 8 s behind a neighbour parked at its goal, never slow for `after_s` on end. Over one
      `after_s` the same test detoured a robot of `robotarium_like` eight times in its centre's
      jam, where it had twice (last robot 27.9 -> 34.2 s); over three it does not."""

    after_s: float
    detour_s: float
    angle_rad: float
    speed_mps: float
    goal_tolerance_m: float
    min_nominal: float
    stuck_since: float | None = None
    detour_until: float = -np.inf
    detours: int = 0
    hand: float = 1.0  # +1 clockwise; flipped when a detour brought the robot no nearer its goal
    detour_from_m: float | None = None  # the distance to the goal when the last detour began
    boxes: Boxes | None = None
    round_box: bool = False  # this detour goes round a box: it ends where the box is no longer in the way
    kp: float = 0.0  # 1/s^2, the PD's gain (3.43): what moves its aim from the goal to a door's lane
    doors: tuple[Door, ...] = ()
    trail: deque = field(default_factory=deque)  # (t, p) over the last STILL_WINDOWS x after_s

    @classmethod
    def from_control(cls, control, goal_tolerance: float, u_max: float,
                     boxes: Boxes | None = None, lanes: bool = True) -> DeadlockBreaker | None:
        if control.deadlock_after_s <= 0:
            return None
        return cls(control.deadlock_after_s, control.detour_s, np.deg2rad(control.detour_angle_deg),
                   control.deadlock_speed, goal_tolerance, 0.1 * u_max, boxes=boxes, kp=control.kp,
                   doors=find_doors(boxes) if boxes is not None and lanes else ())

    def nominal(self, now_s: float, p: Array, v: Array, u_nom: Array, goal: Array,
                intent: Array | None = None) -> Array:
        """`u_nom` turned while detouring; `intent` is the nominal before any sidestep was added
        (None: `u_nom`), what "a nominal that wants to move" is judged by: a keep-right bias that
        balances the pull to the goal leaves u_nom ~ 0 where the robot is as stuck as any."""
        for door in self.doors:
            aim = door_aim(p, goal, door, self.boxes.clearance_m)
            if aim is not None:  # the PD's pull moved to the lane: -kp (p - aim) = -kp (p - goal) + kp (aim - goal)
                shift = self.kp * (aim - goal)
                u_nom = u_nom + shift
                intent = None if intent is None else intent + shift
                goal = aim
                break
        if now_s < self.detour_until:
            if not (self.round_box and shorter_way_round(p, goal, self.boxes) is None):
                return self._turned(u_nom)
            self.detour_until = now_s  # round the box's end: the way to the goal is open, the PD takes it
        wants = u_nom if intent is None else intent
        distance = float(np.linalg.norm(goal - p))
        self.trail.append((now_s, p.copy()))
        window = STILL_WINDOWS * self.after_s
        while self.trail[0][0] < now_s - window - 1e-9:
            self.trail.popleft()
        still = (self.trail[-1][0] - self.trail[0][0] >= window - 1e-6
                 and float(np.linalg.norm(p - self.trail[0][1])) < STILL_M)
        far_and_wants = distance > 2.0 * self.goal_tolerance_m and float(np.linalg.norm(wants)) > self.min_nominal
        if far_and_wants and still:
            self.stuck_since = now_s - self.after_s  # still for a whole window: as stuck as any
        stuck = far_and_wants and (float(np.linalg.norm(v)) < self.speed_mps or still)
        if not stuck:
            self.stuck_since = None
            return u_nom
        if self.stuck_since is None:
            self.stuck_since = now_s
        if now_s - self.stuck_since < self.after_s:
            return u_nom
        self.stuck_since = None
        self.trail.clear()
        self.detour_until = now_s + self.detour_s
        self.detours += 1
        way = None if self.boxes is None else shorter_way_round(p, goal, self.boxes)
        self.round_box = way is not None
        if way is not None:
            self.hand = 1.0 if self._turned_by(u_nom, 1.0) @ way >= self._turned_by(u_nom, -1.0) @ way else -1.0
        elif self.detour_from_m is not None and distance > self.detour_from_m - DETOUR_PROGRESS_M:
            self.hand = -self.hand  # that way led nowhere: try the other side
        self.detour_from_m = distance
        return self._turned(u_nom)

    def _turned(self, u: Array) -> Array:
        return self._turned_by(u, self.hand)

    def _turned_by(self, u: Array, hand: float) -> Array:
        c, s = np.cos(self.angle_rad), hand * np.sin(self.angle_rad)
        out = u.copy()
        out[0], out[1] = c * u[0] + s * u[1], -s * u[0] + c * u[1]  # clockwise about the vertical
        return out
