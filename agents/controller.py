"""One robot's control law, pure: state and neighbour knowledge in, input out (3.42).

    u_i = argmin ||G (u - u_nom)||^2  s.t. walls and obstacles (3.40), neighbours (3.41),
                                       the model's own rows, its input polytope A u <= b;
    u_nom from what the output should do: the PD (3.43), a formation's law (ch. 4).

One controller for every robot model (models/) and every barrier (agents/barriers/): the model
says what its safety output y does under an input (y^(r) = drift + G u) and which inputs it
has; the barrier turns walls, obstacles and neighbours into rows; the estimator
(agents/estimators.py, through agents/neighbours.py) says what is known of each neighbour.

- Neighbours: every robot within the sensing radius R of y (by the positions in their last
  shares) enters the QP, nearest first (ties by id: the rows must not depend on the order
  messages arrived in). `control.max_neighbours` > 0 caps them by urgency (the braking-barrier
  value of the pair: near and closing fast), never by distance alone, and the steps at which
  the cap left a robot out are counted.
- Margins: the safety distances the robot keeps are the world's plus its output offset plus
  `control.margin`, or with "auto" plus the barrier's sampling margins and, per neighbour, the
  bound on what its stale state may hide (agents/margins.py).
- Speed: `control.speed_limit` bounds ||y'|| by rows of its own (agents/speed_limit.py; "auto"
  from the sensing radius: models/rules.max_safe_speed), weighed like the model's own rows.
- The nominal: the desired y^(r) (the PD (3.43) for relative degree 2, its first-order form
  y' = -k_p (p - g) for degree 1, or the formation's law, agents/formation_law.py), with the
  keep-right sidestep and the deadlock breaker (agents/nominal.py), mapped to an input by the
  model (`input_for_output`). A model that cannot steer its output at rest
  (`qp_in_output_space = False`: the dynamic unicycle) takes the nominal a point mass would
  choose under the same rows (`guided_nominal`).
- The QP: posed in the output's motion w = G u where G is square, well conditioned and not
  the identity (`qp_in_output_space`: with u = [v, omega] in raw units the least change is to
  stop rather than to turn), in u otherwise.
- Infeasible or failed: the barrier's own answer if it has one (the backup barrier brakes),
  else `control.fallback`: "relaxed", the least-violation input (agents/qp.RelaxedQP; walls and
  obstacles weigh 100 times a neighbour), braking if even that fails, or "brake"; "auto" (the
  default) is relaxed for robots that brake over time and brake for robots that stop within a
  step. Never the nominal input; `ControlOutput.status` and `fallback` say what happened.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from hocbf_swarm.agents import braking
from hocbf_swarm.agents.barriers import make_barrier
from hocbf_swarm.agents.barriers.base import Barrier, Neighbours, RobotSetup, RobotState, stack
from hocbf_swarm.agents.estimators import (
    Estimates,
    Estimator,
    NeighbourEstimate,
    PeerState,
    PeerTable,
    make_estimator,
)
from hocbf_swarm.agents.formation_law import FormationLaw
from hocbf_swarm.agents.hocbf import Rows
from hocbf_swarm.agents.neighbours import NeighbourBook
from hocbf_swarm.agents.nominal import Boxes, DeadlockBreaker
from hocbf_swarm.agents.qp import QPStatus
from hocbf_swarm.agents.qp_exact import relaxed_qp, safety_qp
from hocbf_swarm.agents.speed_limit import speed_rows
from hocbf_swarm.geometry.obstacles import ObstacleArrays
from hocbf_swarm.models.base import RobotModel
from hocbf_swarm.models.config import robot_models
from hocbf_swarm.models.rules import speed_limit_mps
from hocbf_swarm.spec import Scenario

Array = npt.NDArray[np.float64]
STATIC_ROW_WEIGHT = 100.0  # relaxed fallback: a wall or obstacle row outweighs a neighbour's
INITIAL_PAIR_ROWS = 16  # the QP grows beyond this when more robots are within R
CONDITION_MAX = 1e3  # the output-space QP needs |det G| > ||G||_F^2 / this (about 1/cond), else raw inputs


class NeighbourAssumption(NamedTuple):
    """What robot i assumed of neighbour j in (3.41), reported to the world."""

    id: int
    u_hat: Array
    age_s: float  # now - the stamp of the message the estimate came from


@dataclass(frozen=True)
class ControlOutput:
    u: Array
    u_nom: Array
    status: QPStatus
    solve_time_s: float
    neighbours: tuple[NeighbourAssumption, ...]
    fallback: str | None = None  # None when the QP was solved; else "relaxed", "brake" or "backup"
    candidates: int = 0  # robots within R this step (the cap may have left some out)
    rows: int = 0  # barrier rows in the QP


class Controller:
    """Robot `robot_id` of a scenario: its model, its barrier, its estimator, its QP."""

    def __init__(self, scenario: Scenario, robot_id: int, models: list[RobotModel] | None = None,
                 estimator: Estimator | None = None, barrier: Barrier | None = None) -> None:
        if not 0 <= robot_id < scenario.n_robots:
            raise ValueError(f"robot_id must be in [0, {scenario.n_robots}). Got: {robot_id}")
        models = models if models is not None else robot_models(scenario)
        robots, control = scenario.robots, scenario.control
        self.id, self.dim = robot_id, scenario.dim
        self.model = model = models[robot_id]
        self.goal = np.asarray(robots.goal[robot_id], dtype=float)
        self.gamma, self.kp, self.kv = control.gamma, control.kp, control.kv
        self.dt_s = scenario.control_period_s
        self.sensing_radius = robots.sensing_radius
        self.inter_robot = control.inter_robot
        self.n_others = scenario.n_robots - 1
        self.cap = min(control.max_neighbours, self.n_others) if control.max_neighbours > 0 else None
        self.obstacles = ObstacleArrays.from_obstacles(scenario.obstacles, self.dim)
        self.walls = scenario.workspace.walls
        self.lower = np.asarray(scenario.workspace.lower, dtype=float)
        self.upper = np.asarray(scenario.workspace.upper, dtype=float)
        # control.fallback "auto": the least-violation input for a robot that brakes over time,
        # braking for one that stops within a step (braking_accel = inf), where rest meets
        # every wall and obstacle row at once
        self.fallback = control.fallback
        if self.fallback == "auto":
            self.fallback = "brake" if model.braking_accel == float("inf") else "relaxed"
        self.barrier = barrier or make_barrier(control.barrier)
        self.solver = control.solver  # "exact" (DAQP) or "osqp" (the reference): agents/qp_exact.py
        self.nu = len(model.input_names)
        self.polytope = model.input_polytope()
        at_rest = model.own_rows(np.zeros(len(model.state_names)), self.gamma)
        n_own = 0 if at_rest is None else len(at_rest[1])
        # control.speed_limit (agents/speed_limit.py): rows of its own unless the model's own
        # speed bound is already below it
        limit = speed_limit_mps(scenario)
        self.speed_limit = limit if limit is not None and limit < float(model.speed_bound) else None
        self.polygon_sides = control.polygon_sides
        # control.speed_ramp_mps2: a kinematic robot's speed grows by at most this per second from
        # the speed it last commanded (`last_speed_mps`), kept by the speed limit's polygon
        ramp = float(control.speed_ramp_mps2)
        self.speed_ramp = ramp if ramp > 0 and model.relative_degree == 1 else None
        if self.speed_ramp is not None:  # `keep_ramp` scales y' = G u: a drift would not scale
            drift = model.output_affine(np.zeros((1, len(model.state_names))))[0]
            if np.any(drift != 0.0):
                raise ValueError(f"control.speed_ramp_mps2 = {ramp}: the {model.name} model's safety output drifts "
                                 "(y' = drift + G u with drift != 0), so scaling its input does not bound its speed")
        self.last_speed_mps = 0.0  # ||y'|| under the last input
        n_speed = (0 if self.speed_limit is None and self.speed_ramp is None
                   else (1 if model.relative_degree == 2 else self.polygon_sides))
        self.n_static = len(self.obstacles) + (2 * self.dim if self.walls else 0) + n_own + n_speed
        self._build_qp(self.n_static + (self.cap if self.cap is not None else min(self.n_others, INITIAL_PAIR_ROWS)))
        # The braking capability: a point mass brakes with the inscribed radius of its input
        # polygon (a little inside what the solver accepts) in any direction; a kinematic robot
        # stops at once (inf), the dynamic unicycle with a_max along its heading.
        self.alpha = (self.qp.inscribed - 2.0 * self.qp.feasibility_tol if model.inputs_are_output_accel
                      else float(model.braking_accel))
        self.accel_bound = float(model.accel_bound)
        # The pair's capability that ranks neighbours by urgency: finite even for robots that
        # stop at once (their acceleration bound stands in).
        self.urgency_capability = 2 * self.alpha if np.isfinite(self.alpha) else 2 * self.accel_bound
        auto = control.margin == "auto"
        base = RobotSetup(model, self.dim, self.dt_s, self.gamma, control.braking_gamma, control.backup_gamma,
                          self.alpha, self.accel_bound, 0.0, 0.0, self.obstacles, None, None, auto)
        pair_margin, static_margin = (self.barrier.sampling_margins(base) if auto else (control.margin,) * 2)
        self.d_safe = robots.d_safe + model.output_offset_m + pair_margin
        self.r_safe = robots.r_safe + model.output_offset_m + static_margin
        self.setup = RobotSetup(model, self.dim, self.dt_s, self.gamma, control.braking_gamma, control.backup_gamma,
                                self.alpha, self.accel_bound, self.d_safe, self.r_safe, self.obstacles,
                                self.lower if self.walls else None, self.upper if self.walls else None, auto)
        self.auto_margin = auto
        # Robots of one key share a setup and a barrier's way of making rows (agents/batch.py
        # steps them together): the barrier's class, the model, the scenario, the distances.
        self.batch_key = (type(self.barrier), id(model), id(scenario), self.d_safe, self.r_safe)
        self.book = NeighbourBook(scenario, robot_id, models, estimator or make_estimator(scenario.estimator))
        self.formation = scenario.formation
        self.formation_law = (FormationLaw(scenario, robot_id, self.book, self.obstacles)
                              if self.formation is not None else None)
        self.keep_right_gain = control.keep_right_gain
        self.keep_right_radius = control.keep_right_radius
        self.cap_exceeded_steps = 0  # steps at which the cap left a robot within R out
        # The deadlock breaker turns the nominal's y^(r): an acceleration at relative degree 2,
        # a velocity at degree 1 (agents/nominal.py).
        bound = self.accel_bound if model.relative_degree == 2 else float(model.speed_bound)
        # A door's lanes are for robots bound for goals: a formation crosses in its own shape
        self.deadlock = DeadlockBreaker.from_control(control, robots.goal_tolerance, bound, self._boxes(),
                                                     lanes=self.formation_law is None)
        # In a mixed swarm, neighbour j's position is its safety output, up to l_j from its
        # centre: the pair distance grows by l_j (None: no robot has an offset).
        offsets = np.array([m.output_offset_m for m in models])
        self.neighbour_offsets = offsets if offsets.any() else None
        self.accel_bounds = self.book.accel_bounds
        self.last_output_velocity = np.zeros(self.dim)  # y' under the last input (relative degree 1)
        # A model that cannot steer its output at rest gets its nominal from a point mass's
        # safe choice under the same rows (`guided_nominal`), within its acceleration bound.
        self.guided = not model.qp_in_output_space
        if self.guided:
            self.guide_qp = safety_qp(self.solver, self.dim, self.qp.max_rows, self.accel_bound,
                                      control.polygon_sides)
        # control.core: why this robot's step is the Python pipeline's (None: the compiled core's)
        self.core_reason: str | None = "control.core = 'python'"
        if control.core == "compiled":
            from hocbf_swarm.agents.compiled import compiled_reason, warm

            self.core_reason = compiled_reason(self)
            if self.core_reason is None:
                warm(self)  # the kernels loaded now, not in the run's first step

    # -- the parts the node sets or reads (lockstep's alive lists, realtime's liveliness) ----
    @property
    def topology(self):
        return self.formation_law.topology if self.formation_law is not None else None

    def set_liveness(self, alive: tuple[int, ...] | None, dead_now: tuple[int, ...], gone: dict[int, float]) -> None:
        self.book.alive, self.book.dead_now, self.book.gone = alive, dead_now, gone

    # -- the QP -------------------------------------------------------------------------------
    def _build_qp(self, max_rows: int) -> None:
        self.qp = safety_qp(self.solver, self.nu, max(1, max_rows), 1.0, polytope=self.polytope)
        self.relaxed = (relaxed_qp(self.solver, self.nu, self.qp.max_rows, self.qp.normals, self.qp.polytope_offset)
                        if self.fallback == "relaxed" else None)
        self._raw_polytope = True

    def _ensure_rows(self, rows: int) -> None:
        """Grow the QP (doubling its pair rows) when more robots are within R than it holds."""
        if rows > self.qp.max_rows:
            pairs = max(rows - self.n_static, 2 * (self.qp.max_rows - self.n_static))
            self._build_qp(self.n_static + min(pairs, self.n_others))
            if self.guided and self.guide_qp.max_rows < self.qp.max_rows:
                self.guide_qp = safety_qp(self.solver, self.dim, self.qp.max_rows, self.accel_bound,
                                          self.guide_qp.normals.shape[0])

    # -- what the robot is and knows ------------------------------------------------------
    def state(self, x: Array) -> RobotState:
        """Robot i's safety output and y^(r) = drift + G u at state x."""
        from hocbf_swarm.agents.batch import robot_states

        return robot_states([self], [np.asarray(x, dtype=float)])[0][0]

    def static_rows(self, x: Array) -> Rows:
        """The rows of walls and obstacles at state x (3.40)."""
        return self.barrier.static_rows(self.setup, self.state(np.asarray(x, dtype=float)))

    def neighbours(self, y: Array, y_dot: Array, peers: list[PeerState]) -> tuple[list[PeerState], int]:
        """The robots within the sensing radius R that enter the QP, and how many were within R
        (module docstring: nearest first; with a cap, the most urgent)."""
        near, candidates, _ = self.select(y, y_dot, peers)
        return near, candidates

    def select(self, y: Array, y_dot: Array,
               peers: list[PeerState]) -> tuple[list[PeerState], int, PeerTable | None]:
        """`neighbours`, and the chosen ones' states as arrays (None if there is none)."""
        if not peers or not self.inter_robot:
            return [], 0, None
        table = PeerTable.of(peers)
        rel = table.p - y
        dist = np.sqrt(np.einsum("kd,kd->k", rel, rel))
        within = dist <= self.sensing_radius
        candidates = int(within.sum())
        if self.cap is None or candidates <= self.cap:
            order = [k for k in np.lexsort((table.ids, dist)) if within[k]]
        else:
            self.cap_exceeded_steps += 1
            if y_dot is None:  # relative degree 1: y' under the last input is what the robot does
                y_dot = self.last_output_velocity
            urgency, _ = braking.braking_h(braking.pair_distance(y, y_dot, y + rel, table.v), self.d_safe,
                                           self.urgency_capability)
            order = [k for k in np.lexsort((table.ids, urgency)) if within[k]][: self.cap]
        return [peers[k] for k in order], candidates, table.take(order) if order else None

    def estimate(self, peer: PeerState, now_s: float, y: Array) -> NeighbourEstimate:
        return self.book.estimate(peer, now_s, y)

    def near(self, near: list[PeerState], estimates: list[NeighbourEstimate] | Estimates) -> Neighbours:
        """The neighbours in the QP as the barrier takes them, one row each."""
        ids = [q.id for q in near]
        offsets = None if self.neighbour_offsets is None else self.neighbour_offsets[ids]
        kinematic = None if self.book.kinematic_speeds is None else self.book.kinematic_speeds[ids]
        ramps = None if self.book.kinematic_ramps is None else self.book.kinematic_ramps[ids]
        braking = None if self.book.braking_accels is None else self.book.braking_accels[ids]
        if isinstance(estimates, Estimates):  # the estimator's, all at once
            e = estimates
            return Neighbours(p=e.p, v=e.v, u_hat=e.u_hat, share=e.share, margin_m=e.margin_m, age_s=e.age_s,
                              speed_mps=e.speed_mps, extrapolation=(e.extrapolation,) * len(ids)
                              if isinstance(e.extrapolation, str) else e.extrapolation,
                              accel_bound=self._accel_bounds(ids, e.speed_mps, e.age_s), fixed_radius_m=None,
                              offsets_m=offsets,
                              kinematic_speed_mps=kinematic, braking_accel_mps2=braking, kinematic_ramp_mps2=ramps)
        fixed = [e.fixed_radius_m for e in estimates]
        age, speed = np.array([e.age_s for e in estimates]), np.array([e.speed_mps for e in estimates])
        return Neighbours(
            p=np.array([e.p for e in estimates]), v=np.array([e.v for e in estimates]),
            u_hat=np.array([e.u_hat for e in estimates]), share=np.array([e.share for e in estimates]),
            margin_m=np.array([e.margin_m for e in estimates]), age_s=age, speed_mps=speed,
            extrapolation=tuple(e.extrapolation for e in estimates), accel_bound=self._accel_bounds(ids, speed, age),
            fixed_radius_m=np.array(fixed) if any(fixed) else None, offsets_m=offsets, kinematic_speed_mps=kinematic,
            braking_accel_mps2=braking, kinematic_ramp_mps2=ramps)

    def _boxes(self) -> Boxes | None:
        """The boxes the deadlock breaker goes round the shorter way (agents/nominal.py)."""
        if self.dim != 2 or not len(self.obstacles.box_lower):
            return None
        return Boxes(self.obstacles.box_lower, self.obstacles.box_upper, float(self.r_safe),
                     self.lower if self.walls else None, self.upper if self.walls else None)

    def _accel_bounds(self, ids: list[int], speed_mps: Array, age_s: Array) -> Array:
        """What each neighbour's output can accelerate by until this step's input is replaced
        (its state's age + T): what the derived margins integrate (agents/margins.py)."""
        return self.book.accel_bounds_within(ids, speed_mps, np.asarray(age_s) + self.dt_s)

    def shared(self, x: Array, u: Array) -> tuple[Array, Array, Array]:
        """(y, y', y'') under the input just chosen: the world-frame share of (3.41)."""
        xs, us = x[None, :], u[None, :]
        return self.model.output(xs)[0][0], self.model.output_velocity(xs, us)[0], self.model.output_accel(xs, us)[0]

    # -- the nominal ----------------------------------------------------------------------
    def desired(self, x: Array, st: RobotState, p: Array, peers: list[PeerState], now_s: float) -> tuple[Array, Array]:
        """What the output should do, y^(r), before the sidestep and the deadlock breaker, and
        the goal the deadlock breaker judges progress by (module docstring)."""
        law = self.formation_law
        if self.model.relative_degree == 2:
            if law is not None:
                return law.from_topology(st.y, st.y_dot, peers, now_s), self.goal
            target = self.goal
            return -self.kp * (st.y - (target + (st.y - p))) - self.kv * (st.y_dot - np.zeros(self.dim)), target
        target, target_vel = (self.goal, np.zeros(self.dim)) if law is None else law.slot(now_s)
        return target_vel - self.kp * (st.y - (target + (st.y - p))), target

    def adjusted(self, desired: Array, st: RobotState, p: Array, sidestep: Array | None, goal: Array,
                 now_s: float) -> Array:
        """The desired y^(r) with the keep-right sidestep (`sidestep`, from near neighbours
        ahead: agents/batch.sidesteps; None without one) and the deadlock breaker
        (agents/nominal.py)."""
        intent = desired
        if sidestep is not None:
            desired = desired + sidestep
        if self.deadlock is not None:
            velocity = st.y_dot if st.y_dot is not None else self.last_output_velocity
            # stuck or not is judged by the unbiased nominal: a sidestep that cancels the pull to
            # the goal must not hide a standstill from the breaker
            desired = self.deadlock.nominal(now_s, p, velocity, desired, goal, intent)
        return desired

    def point_state(self, st: RobotState) -> RobotState:
        """st with G = I: what the barriers' rows are in y'' rather than in u (`guided_nominal`)."""
        return RobotState(st.x, st.y, st.y_dot, st.drift, np.eye(self.dim))

    def guided_nominal(self, x: Array, st: RobotState, desired: Array, near: Neighbours | None,
                       output_rows: list[Rows] | None = None) -> tuple[Array, float]:
        """u_nom of a model whose inputs cannot steer y at rest (the dynamic unicycle): the
        output y'' a point mass would take here, the same rows' safe minimiser w* of
        ||w - w_nom||^2, tracked through the model's own map. Without it the robot stops in
        front of an obstacle face it points at and stays (its rows do not involve omega at
        rest, so no QP over u ever turns it). `output_rows`: the barrier's rows already made in
        y'' (agents/batch.py makes them once, for both QPs); None: made here. Returns (u_nom,
        the guide's solve time)."""
        parts = output_rows
        if parts is None:
            point = self.point_state(st)
            parts = [self.barrier.static_rows(self.setup, point)]
            if near is not None:
                parts.append(self.barrier.pair_rows(self.setup, point, near))
        A_w, b_w = stack(parts, self.dim)
        result = self.guide_qp.solve(desired, A_w, b_w) if len(b_w) else None
        w = result.u if result is not None and result.status is QPStatus.SOLVED else desired
        return self.model.input_for_output(x, w), (result.solve_time_s if result is not None else 0.0)

    # -- the step -------------------------------------------------------------------------
    def step(self, x: Array, peers: list[PeerState], now_s: float) -> ControlOutput:
        """Robot i's input at state x, knowing `peers` of the others, at world time now_s
        (agents/batch.step_many with this robot alone: one pipeline for one robot or many)."""
        from hocbf_swarm.agents.batch import step_many

        return step_many([self], [x], [peers], [now_s])[0]

    def assumptions(self, near: list[PeerState], nb: Neighbours | None,
                    now_s: float) -> tuple[NeighbourAssumption, ...]:
        """What the step assumed of each neighbour in the QP, for the world (3.41)."""
        if nb is None:
            return ()
        return tuple(NeighbourAssumption(q.id, u_hat, now_s - q.input_stamp_s)
                     for q, u_hat in zip(near, np.asarray(nb.u_hat, dtype=float)))

    def finish(self, x: Array, st: RobotState, desired: Array, static: Rows, pairs: Rows | None,
               nb: Neighbours | None, assumptions: tuple[NeighbourAssumption, ...], candidates: int,
               rows_in_output: bool = False) -> ControlOutput:
        """The step after its barrier rows: the model's own rows and the speed limit's, the
        nominal input, the QP, and the fallback if it has no answer (module docstring).
        `rows_in_output`: static and pairs were made in y'' (`point_state`, for a guided model):
        the guide takes them as they are, the QP as rows in u through y'' = drift + G u, which
        for rows made with G = I is A G (b is the same): the rows made in u, to the bit."""
        out = self._finish(x, st, desired, static, pairs, nb, assumptions, candidates, rows_in_output)
        if self.speed_ramp is not None:
            out = self.keep_ramp(x, out)
        return out

    def speed_cap_mps(self) -> float | None:
        """The speed the polygon keeps ||y'|| below this step: the speed limit, and with a speed
        ramp the last commanded speed plus ramp T, whichever is lower (None: no polygon)."""
        limit = self.speed_limit
        if self.speed_ramp is None:
            return limit
        ramped = self.last_speed_mps + self.speed_ramp * self.dt_s
        return ramped if limit is None else min(limit, ramped)

    def keep_ramp(self, x: Array, out: ControlOutput, speed_mps: float | None = None) -> ControlOutput:
        """The ramp kept whatever answered the step (a relaxed fallback may not meet the polygon,
        and a solver meets it to its tolerance): an input whose ||y'|| is above the cap is scaled
        down to it (y' = G u: no drift at relative degree 1, and the input box holds 0), and the
        speed commanded is what the next step's cap grows from; the neighbours' bounds
        (agents/margins.kinematic_error_bound) rest on it. `speed_mps`: ||y'|| under out.u, if
        the caller has it (the compiled kernel does)."""
        cap = self.speed_cap_mps()
        assert cap is not None
        speed = (float(np.linalg.norm(self.model.output_velocity(x[None, :], out.u[None, :])[0]))
                 if speed_mps is None else speed_mps)
        if speed > cap:
            out = replace(out, u=out.u * (cap / speed))
            speed = cap
        self.last_speed_mps = speed
        return out

    def _finish(self, x: Array, st: RobotState, desired: Array, static: Rows, pairs: Rows | None,
                nb: Neighbours | None, assumptions: tuple[NeighbourAssumption, ...], candidates: int,
                rows_in_output: bool = False) -> ControlOutput:
        """`finish` before the speed ramp is kept."""
        m = self.model
        output_rows = None
        if rows_in_output:
            output_rows = [static] + ([pairs] if pairs is not None else [])
            static = Rows(static.A @ st.gain, static.b)
            pairs = None if pairs is None else Rows(pairs.A @ st.gain, pairs.b)
        parts = [static] + ([pairs] if pairs is not None else [])
        own = m.own_rows(x, self.gamma)
        n_limits = 0  # the model's own rows and the speed limit's: limits, not neighbours
        if own is not None:
            parts.append(Rows(*own))
            n_limits += len(own[1])
        cap = self.speed_cap_mps()
        if cap is not None:
            parts.append(speed_rows(cap, st.y_dot, st.drift, st.gain, self.dt_s, self.accel_bound,
                                    m.relative_degree, self.alpha, self.polygon_sides))
            n_limits += len(parts[-1].b)
        A, b = stack(parts, self.nu)
        self.last_rows = Rows(A, b)  # what the QP was given (for tests and for a user's inspection)
        self._ensure_rows(len(b))
        guide_s = 0.0
        if self.guided:
            u_nom, guide_s = self.guided_nominal(x, st, desired, nb, output_rows)
        else:
            u_nom = m.input_for_output(x, desired)
        result, u = self._solve(u_nom, A, b, st.gain)
        solve_s = result.solve_time_s + guide_s
        if result.status is QPStatus.SOLVED:
            self.last_output_velocity = m.output_velocity(x[None, :], u[None, :])[0]
            return ControlOutput(u, u_nom, result.status, solve_s, assumptions, candidates=candidates, rows=len(b))
        answer = self.barrier.on_infeasible(self.setup, st, self.qp, result.status)
        if answer is not None:
            u_b, status, name = answer
            return ControlOutput(u_b, u_nom, status, solve_s, assumptions, name, candidates=candidates, rows=len(b))
        n_weighed = len(b) - n_limits
        u, fallback = self._fallback(x, u_nom, A, b, result, len(static.b), n_weighed)
        return ControlOutput(u, u_nom, result.status, solve_s, assumptions, fallback, candidates=candidates,
                             rows=len(b))

    def _output_space(self, G: Array) -> bool:
        """Whether the QP is posed in w = G u (module docstring)."""
        if self.model.inputs_are_output_accel or not self.model.qp_in_output_space:
            return False
        det = G[0, 0] * G[1, 1] - G[0, 1] * G[1, 0] if G.shape == (2, 2) else 0.0
        return G.shape == (2, 2) and abs(det) > np.sum(G * G) / CONDITION_MAX

    def _solve(self, u_nom: Array, A: Array, b: Array, G: Array):
        A_poly, b_poly = self.polytope
        if self._output_space(G):
            Ginv = np.linalg.inv(G)
            self.qp.set_polytope(A_poly @ Ginv, b_poly)  # the input box seen through G^-1
            self._raw_polytope = False
            result = self.qp.solve(G @ u_nom, A @ Ginv, b)  # every row is in u: through G^-1
            self._last_space = Ginv
            return result, Ginv @ result.u
        if not self._raw_polytope:
            self.qp.set_polytope(A_poly, b_poly)
            self._raw_polytope = True
        self._last_space = None
        result = self.qp.solve(u_nom, A, b)
        return result, result.u

    def _fallback(self, x: Array, u_nom: Array, A: Array, b: Array, result, n_static: int,
                  n_weighed: int) -> tuple[Array, str]:
        """control.fallback (module docstring): the least-violation input, else braking."""
        u = None
        if self.relaxed is not None:
            weights = np.ones(len(b))
            weights[:n_static] = STATIC_ROW_WEIGHT
            weights[n_weighed:] = STATIC_ROW_WEIGHT  # the model's own rows and the speed limit's
            if self._last_space is None:
                A_n, b_n = result.A_n, result.b_n
            else:  # the relaxed QP is in u: the rows in u, normalised as the QP normalises them
                norms = np.sqrt(np.einsum("kd,kd->k", A, A))
                keep = norms > 1e-12
                A_n, b_n = np.zeros_like(A), np.full(len(b), -np.inf)
                A_n[keep], b_n[keep] = A[keep] / norms[keep, None], b[keep] / norms[keep]
                self.qp.set_polytope(*self.polytope)
                self._raw_polytope = True
            u = self.relaxed.solve(u_nom, A_n, b_n, weights)
        if u is not None:
            return u, "relaxed"
        return self.model.fallback_brake(x, self.dt_s, self.qp.inscribed), "brake"

