"""`swarm bench split`: where an in-process lockstep run's CPU goes, per robot-step, split into
controller, codec, transport and world.

One run of the scenario (in process, lockstep: every robot and the world in this interpreter;
`ring:N` and `lattice:N` are `swarm bench lockstep`'s layouts with N robots, 5 s)
under cProfile; each function's own time is put in the part its source file belongs to
(`PARTS`), and a C function's (numpy, msgpack, DAQP, OSQP) in the part of the Python function
that called it, in proportion to what each caller spent in it. Divided by robot-steps (robots
x control steps). cProfile slows call-heavy Python more than numpy-heavy code, so the split
is a guide to where the time goes, not a timing: the same run without the profiler is timed
first, and split by stage with a clock around each (`STAGES`, `stage_clocks`): the
controllers (`step_many`), the robots' inbound path (each node's `pump`: the codec's decoding,
the intake, the fault injector, the peer table), their outbound path (`end_step`: encoding and
publishing the share and the actuation), the rest of the robots' side (the host, `begin_tick`),
and the world (the lockstep clock less the robots' answers: actuation in, physics, monitor,
recorder, sensing out). Neither run writes figures or a rerun recording (`world.figures`,
`world.recording`), which are made after the clock stops and are not the run's cost.
"""

from __future__ import annotations

import contextlib
import cProfile
import io
import json
import logging
import pstats
import tempfile
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

# (part, path fragments of the source files it holds), first match wins
PARTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("transport", ("agents/node.py", "agents/host.py", "protocol/inproc.py", "protocol/inbox.py",
                   "protocol/faults.py", "protocol/stats.py", "protocol/windows.py", "protocol/keys.py",
                   "protocol/scoped.py", "hocbf_swarm/inproc.py", "heapq")),
    ("codec", ("protocol/messages.py", "protocol/intake.py", "msgpack")),
    ("controller", ("agents/", "models/", "geometry/", "daqp", "osqp", "scipy")),
    ("world", ("world/",)),
)
OTHER = "other"  # start-up: imports, the scenario, the launcher, the record's files


def part_of(filename: str) -> str:
    """The part a function's source file belongs to (PARTS), or OTHER."""
    name = filename.replace("\\", "/")
    for part, fragments in PARTS:
        if any(f in name for f in fragments):
            return part
    return OTHER


def split_stats(stats: pstats.Stats) -> dict[str, float]:
    """Seconds of own time per part. A library function's (C, or numpy's Python wrappers) goes
    to the parts of the functions that called it, in proportion to the time each spent in it,
    through chains of library calls (memoised; a cycle counts as OTHER)."""
    table = stats.stats  # type: ignore[attr-defined]
    memo: dict[tuple, dict[str, float]] = {}

    def shares(func: tuple, visiting: frozenset) -> dict[str, float]:
        if func in memo:
            return memo[func]
        filename = func[0]
        part = part_of(filename)
        if part != OTHER or not (filename == "~" or "site-packages" in filename) or func in visiting:
            memo[func] = {part: 1.0}
            return memo[func]
        callers = table.get(func, (0, 0, 0.0, 0.0, {}))[4]
        weights = {c: (t[2] or t[3]) for c, t in callers.items()}
        total = sum(weights.values())
        out: dict[str, float] = {}
        for caller, w in weights.items():
            for p, f in shares(caller, visiting | {func}).items():
                out[p] = out.get(p, 0.0) + f * (w / total if total > 0 else 1.0 / len(weights))
        memo[func] = out or {OTHER: 1.0}
        return memo[func]

    totals: dict[str, float] = {}
    for func, (_, _, own, _, _) in table.items():
        for part, fraction in shares(func, frozenset()).items():
            totals[part] = totals.get(part, 0.0) + own * fraction
    return totals


# (stage, what its clock wraps) of the unprofiled run; "robots, other" and "world" are differences
STAGES = ("controller", "robots' inbound", "robots' outbound", "robots, other", "world")


@contextlib.contextmanager
def stage_clocks() -> Iterator[dict[str, float]]:
    """Seconds spent in each of `STAGES` while the block runs (wall clock, perf_counter), by
    wrapping the functions that mark them for its duration: the controllers' `step_many` as the
    host calls it, a node's `pump` and `end_step`, the host's `answer_due`, the lockstep clock."""
    from hocbf_swarm import inproc
    from hocbf_swarm.agents import host
    from hocbf_swarm.agents.node import RobotNode

    spent = {"controller": 0.0, "robots' inbound": 0.0, "robots' outbound": 0.0, "robots": 0.0, "clock": 0.0}
    patches = [(host, "step_many", "controller"), (RobotNode, "pump", "robots' inbound"),
               (RobotNode, "end_step", "robots' outbound"), (host.NodeHost, "answer_due", "robots"),
               (inproc, "run_lockstep", "clock")]
    originals = [(owner, name, getattr(owner, name)) for owner, name, _ in patches]

    def clocked(function, stage: str):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                spent[stage] += time.perf_counter() - start
        return wrapper

    for (owner, name, stage), (_, _, function) in zip(patches, originals):
        setattr(owner, name, clocked(function, stage))
    out: dict[str, float] = {}
    try:
        yield out
    finally:
        for owner, name, function in originals:
            setattr(owner, name, function)
        # a node's pump runs inside answer_due (the host's `running`) and after the clock
        # (the stop); only the part inside the answers counts as the robots'
        robots = spent["robots"]
        out.update({k: spent[k] for k in ("controller", "robots' inbound", "robots' outbound")})
        out["robots, other"] = max(0.0, robots - sum(out.values()))
        out["world"] = max(0.0, spent["clock"] - robots)


def _run(scenario, out: Path) -> dict:
    from hocbf_swarm.inproc import run_inproc

    with contextlib.redirect_stdout(io.StringIO()):
        run_inproc(scenario, out)
    return json.loads((out / "summary.json").read_text())


LAYOUT_DURATION_S = 5.0  # simulated seconds of a `ring:N` or `lattice:N` run (duration_s=... changes it)


def load_split_scenario(name: str, sets: list[str]):
    """A scenario by name or file, or `ring:N` / `lattice:N`: the layouts of `swarm bench
    lockstep` (hocbf_swarm/bench.py) with N robots; always lockstep, in process, no figures."""
    from hocbf_swarm.scenario import from_dict, load
    from hocbf_swarm.spec.files import apply_overrides

    fixed = ["time.mode=lockstep", "time.transport=inproc", "world.figures=false", "world.recording=false"]
    layout, _, count = name.partition(":")
    if layout in ("ring", "lattice") and count:
        from hocbf_swarm.bench import lattice_scenario, ring_swap_scenario

        try:
            n = int(count)
        except ValueError:
            raise ValueError(f"{name!r}: the robot count after '{layout}:' must be an integer") from None
        make = ring_swap_scenario if layout == "ring" else lattice_scenario
        return from_dict(apply_overrides(make(n, LAYOUT_DURATION_S), [*fixed, *sets]))
    return load(name, [*fixed, *sets])


def bench_split(scenario_name: str, sets: list[str]) -> dict:
    """Time the run, then profile it; the split per robot-step (module docstring)."""
    logging.disable(logging.WARNING)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        s = load_split_scenario(scenario_name, sets)
    robot_steps = s.n_robots * int(round(s.duration_s * s.control.rate_hz))
    with tempfile.TemporaryDirectory() as tmp:
        with stage_clocks() as stages:
            start = time.perf_counter()
            plain = _run(s, Path(tmp) / "plain")
            wall_s = time.perf_counter() - start
        profiler = cProfile.Profile()
        profiler.enable()
        profiled = _run(s, Path(tmp) / "profiled")
        profiler.disable()
    logging.disable(logging.NOTSET)
    totals = split_stats(pstats.Stats(profiler))
    return {"scenario": s.name, "robots": s.n_robots, "robot_steps": robot_steps, "wall_s": wall_s,
            "wall_us_per_robot_step": wall_s / robot_steps * 1e6,
            "stage_us_per_robot_step": {k: stages[k] / robot_steps * 1e6 for k in STAGES},
            "profiled_us_per_robot_step": {k: v / robot_steps * 1e6 for k, v in sorted(totals.items())},
            "same_trajectory": plain["trajectory_sha256"] == profiled["trajectory_sha256"],
            "collisions": plain["collisions"]}


def main_split(scenario_name: str, sets: list[str]) -> int:
    r = bench_split(scenario_name, sets)
    print(f"in-process lockstep run of {r['scenario']}: {r['robots']} robots, {r['robot_steps']} robot-steps")
    print(f"  unprofiled: {r['wall_s']:.2f} s wall, {r['wall_us_per_robot_step']:.0f} us per robot-step "
          f"(collisions {r['collisions']})")
    stages = r["stage_us_per_robot_step"]
    clock = sum(stages.values())
    print("  unprofiled, by stage, wall time per robot-step (the lockstep clock; start-up and the end's files aside):")
    for stage in STAGES:
        print(f"    {stage:17s} {stages[stage]:8.0f} us  {100 * stages[stage] / clock:5.1f} %")
    print(f"    {'clock':17s} {clock:8.0f} us")
    parts = r["profiled_us_per_robot_step"]
    total = sum(parts.values())
    print("  under cProfile, own time per robot-step (a guide to the split, not a timing):")
    for part in ("controller", "codec", "transport", "world", OTHER):
        us = parts.get(part, 0.0)
        print(f"    {part:10s} {us:8.0f} us  {100 * us / total:5.1f} %")
    print(f"    {'total':10s} {total:8.0f} us")
    if not r["same_trajectory"]:
        print("  the profiled run's trajectory differed from the plain run's: profile not representative")
        return 1
    return 0
