"""The [formation] table (thesis ch. 4): shape, deformation Gamma(t) (4.24), morphing (4.25),
the formation graph and the topology of §2.4 (agents/topology.py)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

from hocbf_swarm.geometry import graph as g
from hocbf_swarm.geometry.formation import SHAPES, shape_points
from hocbf_swarm.spec.units import IdGroups, Points, Seconds, Vector, check_len, check_positive, fail

TOPOLOGIES = ("distributed", "leader_follower", "hierarchical", "switched")
FAILURE_RULES = ("succession", "distributed")


@dataclass(frozen=True)
class ShapeConfig:
    """A formation shape (geometry/formation.py): robots spread on it, centred on its mean."""

    kind: str = "circle"  # circle | polygon | line | triangle | rectangle | points
    radius: float = 2.0  # m: circle, polygon, triangle (circumradius)
    length: float = 4.0  # m: line
    width: float = 4.0  # m: rectangle
    height: float = 2.0  # m: rectangle
    angle: float = 0.0  # rad, rotates the shape
    points: Points | None = None  # m, kind = "points": one per robot

    def check(self, path: str, dim: int) -> None:
        if self.kind not in SHAPES:
            fail(path + "kind", f"must be one of {list(SHAPES)}", self.kind)
        for key in ("radius", "length", "width", "height"):
            check_positive(getattr(self, key), path + key)
        if self.kind == "points" and not self.points:
            fail(path + "points", "is required for kind = points")


@dataclass(frozen=True)
class DeformationConfig:
    """Gamma(t) = s(t) R(theta(t)) (4.24)."""

    kind: str = "none"  # none | linear (s = 1 + scale_rate t, theta = turn_rate t) | sigmoid | obstacles
    scale_rate: float = 0.0  # 1/s, linear
    turn_rate: float = 0.0  # rad/s, linear
    rate: float = 1.0  # 1/s, sigmoid steepness
    midpoint_s: float = 5.0  # s, sigmoid midpoint t0
    s0: float = 1.0  # sigmoid: scale before ...
    s1: float = 1.0  # ... and after
    theta0: float = 0.0  # rad, sigmoid: angle before
    turn: float = 0.0  # rad, sigmoid: added angle after
    lookahead_s: float = 1.5  # obstacles: clearance looked up along the centre's next lookahead_s
    min_scale: float = 0.25  # obstacles: never shrink below this
    clearance_margin: float = 0.4  # m, obstacles: kept between the shrunk formation and obstacles

    def check(self, path: str, dim: int) -> None:
        if self.kind not in ("none", "linear", "sigmoid", "obstacles"):
            fail(path + "kind", "must be none, linear, sigmoid or obstacles", self.kind)
        if not 0 < self.min_scale <= 1:
            fail(path + "min_scale", "must be in (0, 1]", self.min_scale)
        if self.kind == "sigmoid" and (self.s0 <= 0 or self.s1 <= 0):
            fail(path + "s1", "scales must stay > 0 (Gamma invertible, Remark 4.3)", [self.s0, self.s1])


@dataclass(frozen=True)
class MorphConfig:
    """Shape morphing (4.25): from the formation's shape to `to`, with beta(t) of Remark 4.4."""

    to: ShapeConfig | None = None  # the target shape; unset = no morph
    transition: str = "linear"  # linear: min{1, t / duration_s}; sigmoid: between start_s and end_s
    duration_s: float = 5.0
    rate: float = 1.0  # 1/s, sigmoid
    midpoint_s: float = 5.0
    start_s: float = 0.0
    end_s: float = 10.0

    def check(self, path: str, dim: int) -> None:
        if self.transition not in ("linear", "sigmoid"):
            fail(path + "transition", "must be linear or sigmoid", self.transition)
        check_positive(self.duration_s, path + "duration_s")
        if self.end_s <= self.start_s:
            fail(path + "end_s", f"must exceed start_s={self.start_s}", self.end_s)


@dataclass(frozen=True)
class TopologySwitch:
    """A scheduled change of sigma(t) (topology = "switched"): at `at_s` every robot switches
    to `topology` (distributed or leader_follower), led by `leader` (default: the current one)."""

    at_s: Seconds
    topology: str
    leader: int | None = None

    def check(self, path: str, dim: int) -> None:
        if self.topology not in ("distributed", "leader_follower"):
            fail(path + "topology", "must be distributed or leader_follower", self.topology)
        if self.leader is not None and self.leader < 0:
            fail(path + "leader", "must be a robot id >= 0", self.leader)


@dataclass(frozen=True)
class Formation:
    """A formation travelling from centre_start to centre_goal (thesis ch. 4), in one of the
    topologies of §2.4 (agents/topology.py)."""

    count: int  # number of robots
    centre_start: Vector  # m
    centre_goal: Vector  # m
    graph: str = "complete"  # complete | ring | edges (then `edges`)
    edges: IdGroups = ()  # explicit formation graph, pairs of robot ids
    shape: ShapeConfig = field(default_factory=ShapeConfig)
    deformation: DeformationConfig = field(default_factory=DeformationConfig)
    morph: MorphConfig = field(default_factory=MorphConfig)
    weight: float = 5.0  # lambda of (4.19), on the predicted edge errors
    horizon_s: float = 0.5  # tau: (4.19) is evaluated on p + v tau + u tau^2 / 2
    tolerance: float = 0.3  # m, epsilon of (4.20), enforced softly
    relaxed_weight: float = 50.0  # lambda on an edge whose error exceeds epsilon
    topology: str = "distributed"  # distributed | leader_follower | hierarchical | switched
    leader: int = 0  # leader_follower, switched: the robot that tracks the goal
    parents: tuple[int, ...] = ()  # hierarchical: each robot's supervisor, -1 for the root
    succession: tuple[int, ...] = ()  # switched: who leads next (first not failed); default all ids
    on_leader_failure: str = "succession"  # switched: succession | distributed
    switches: tuple[TopologySwitch, ...] = ()  # switched: [[formation.switches]] at_s, topology, leader

    def check(self, path: str, dim: int) -> None:
        if self.count < 1:
            fail(path + "count", "must be >= 1", self.count)
        self._check_topology(path)
        check_len(self.centre_start, dim, path + "centre_start")
        check_len(self.centre_goal, dim, path + "centre_goal")
        if self.graph not in ("complete", "ring", "edges"):
            fail(path + "graph", "must be complete, ring or edges", self.graph)
        if self.shape.kind == "points" and len(self.shape.points or ()) != self.count:
            fail(path + "shape.points", f"needs {self.count} points", self.shape.points)
        try:
            A = g.adjacency(self.count, self.edge_list())
        except ValueError as exc:
            fail(path + "edges", str(exc), [list(e) for e in self.edges])
        if self.count > 1 and not g.is_connected(A):
            fail(path + ("edges" if self.graph == "edges" else "graph"),
                  f"the formation graph must be connected (lambda_2 = {g.algebraic_connectivity(A):.3g}, "
                  "Theorem 2.1)", [list(e) for e in self.edge_list()])
        self._warn_if_flexible(path, dim)
        for key in ("weight", "relaxed_weight"):
            if getattr(self, key) < 0:
                fail(path + key, "must be >= 0", getattr(self, key))
        for key in ("horizon_s", "tolerance"):
            check_positive(getattr(self, key), path + key)

    def _check_topology(self, path: str) -> None:
        if self.topology not in TOPOLOGIES:
            fail(path + "topology", f"must be one of {list(TOPOLOGIES)}", self.topology)
        if not 0 <= self.leader < self.count:
            fail(path + "leader", f"must be a robot id in 0..{self.count - 1}", self.leader)
        if self.topology == "hierarchical":
            if len(self.parents) != self.count:
                fail(path + "parents", f"needs one supervisor per robot ({self.count}), -1 for the root",
                      list(self.parents))
            try:
                g.tree_levels(self.parents)
            except ValueError as exc:
                fail(path + "parents", str(exc), list(self.parents))
            if list(self.parents).count(-1) != 1:
                fail(path + "parents", "must have exactly one root (-1)", list(self.parents))
        elif self.parents:
            fail(path + "parents", "is for topology = \"hierarchical\"", list(self.parents))
        for j in self.succession:
            if not 0 <= j < self.count:
                fail(path + "succession", f"ids must be in 0..{self.count - 1}", list(self.succession))
        if len(set(self.succession)) != len(self.succession):
            fail(path + "succession", "lists a robot twice", list(self.succession))
        if self.on_leader_failure not in FAILURE_RULES:
            fail(path + "on_leader_failure", f"must be one of {list(FAILURE_RULES)}", self.on_leader_failure)
        if self.topology != "switched" and (self.switches or self.succession):
            fail(path + ("switches" if self.switches else "succession"), "is for topology = \"switched\"",
                  self.topology)
        for k, s in enumerate(self.switches):
            if s.leader is not None and s.leader >= self.count:
                fail(f"{path}switches.{k}.leader", f"must be a robot id in 0..{self.count - 1}", s.leader)

    @property
    def initial_leader(self) -> int:
        """The robot that tracks the goal at the start: the hierarchy's root, else `leader`."""
        return list(self.parents).index(-1) if self.topology == "hierarchical" else self.leader

    def tracking_arcs(self) -> list[tuple[int, int]]:
        """The arcs (reference, follower) of the initial structure: leader to every follower,
        or supervisor to robot; the formation graph's edges for the distributed topology."""
        if self.topology in ("leader_follower", "switched"):
            return [(self.leader, i) for i in range(self.count) if i != self.leader]
        if self.topology == "hierarchical":
            return g.tree_arcs(self.parents)
        return self.edge_list()

    def _warn_if_flexible(self, path: str, dim: int) -> None:
        """Offsets delta_ij fix a shape on any connected graph, but the same graph with
        distances only ||p_i - p_j|| = ||delta_ij|| fixes it only if the framework is
        infinitesimally rigid (rank 2n - 3, §2.4.3): say so when it is not."""
        if self.count < 3 or self.shape.kind == "line" or self.topology != "distributed":
            return  # a follower holds a full offset to its reference: rigidity is not the question
        pts = shape_points(self.shape.kind, self.count, self.shape.radius, self.shape.length, self.shape.width,
                           self.shape.height, self.shape.points, self.shape.angle)
        if not g.is_infinitesimally_rigid(pts, self.edge_list()):
            rank = g.rigidity_rank(pts, self.edge_list())
            warnings.warn(f"{path}graph: as a distance-only specification this formation graph is not "
                          f"infinitesimally rigid (rigidity rank {rank} < 2n - 3 = {2 * self.count - 3}); "
                          "the displacement offsets used here still define the shape", stacklevel=2)

    def edge_list(self) -> list[tuple[int, int]]:
        if self.graph == "complete":
            return g.complete_edges(self.count)
        if self.graph == "ring":
            return g.ring_edges(self.count)
        return [(int(e[0]), int(e[1])) for e in self.edges]
