"""Pinned trajectories: the full `trajectory_sha256` of the regression runs, in process.

Each case is a lockstep run over the in-process transport (bit-identical to the same run over
real processes and Zenoh: tests/test_inproc.py), chosen so that together they pass through
every model, barrier, estimator, margin rule, fault kind, formation topology, process fault
and share scope, each with the default QP solver ("exact") and the reference one ("osqp"). A
refactoring must leave every hash as it is; a change that means to move a trajectory changes
its hash here in the same commit and says why in the commit message.

The suite checks every case with the default solver and the compiled core, and with OSQP the
cases of OSQP_IN_SUITE (the solver's fault-heavy, fallback-heavy, 3-D, planar and formation
runs: its answers elsewhere go through the same pipeline, and cost ~55 s of CPU more);
`PINNED_ALL=1 pytest tests/test_pinned_trajectories.py`, or `python
tests/test_pinned_trajectories.py` (which prints the table: name, hash, seconds, result), checks
every row of every table.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import multiprocessing
import os
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from hocbf_swarm import numerics

DATA = Path(__file__).parent / "data"
THESIS = ["control.barrier=hocbf", "control.margin=0.02", "estimator=last"]
# the stress suite's (scenarios/stress/suite.toml); the ramp last (a case drops it)
RECOMMENDED = ["control.barrier=backup", "control.margin=auto", "estimator=split_predict", "control.speed_limit=auto",
               "world.command_lease_s=auto", "control.speed_ramp_mps2=2"]
DELAY_LOSS = ["network.delay=100ms", "network.loss=30%"]
BURSTS = ["network.loss_model=gilbert_elliott", "network.ge_p=5%", "network.ge_r=20%", "network.ge_1_h=100%"]
THREE_D = ["robots.sensing_radius=10.0", "dim=3", "workspace.lower=[0.0, 0.0, 0.0]",
           "workspace.upper=[10.0, 10.0, 10.0]", "robots.start=[[2.0, 5.0, 5.0], [8.0, 5.1, 5.0], [5.0, 2.0, 5.1]]",
           "robots.goal=[[8.0, 5.0, 5.2], [2.0, 5.0, 4.9], [5.0, 8.0, 5.0]]", "obstacles=[]",
           "control.polygon_sides=32"]
LATTICE = str(DATA / "lattice_12.toml")

# name: (scenario, overrides)
CASES: dict[str, tuple[str, list[str]]] = {
    # the chapter 3 case study and the crossing (keep-right), double integrators, thesis law
    "case_study": ("case_study", ["duration_s=12"]),
    "crossing": ("crossing", ["duration_s=8"]),
    "swap_circle": ("swap_circle", ["duration_s=8"]),
    # three robots in 3-D (the Fibonacci-sphere input polytope)
    "three_d": ("case_study", [*THREE_D, "duration_s=6"]),
    # estimators and network faults on the share channel (and on every channel)
    "swap_circle_predict_jitter": ("swap_circle", ["estimator=predict", "network.delay=40ms", "network.jitter=20ms",
                                                   "network.duplicate=10%", "network.reorder=10%", "duration_s=6"]),
    "swap_circle_robust_sensed": ("swap_circle", ["estimator=robust", "network.neighbour_states=sensed",
                                                  "network.delay=50ms", "duration_s=6"]),
    "swap_circle_zero_corrupt_all_channels": ("swap_circle", ["estimator=zero", "network.corrupt=5%", "network.loss=5%",
                                                              'network.channels=["share", "sense", "act"]',
                                                              "duration_s=6"]),
    # one stress cell per configuration of the suite, and the braking barrier
    "stress_swap8_thesis_delay_loss": ("stress/swap8", [*THESIS, *DELAY_LOSS, "duration_s=6"]),
    "stress_swap8_recommended_delay_loss": ("stress/swap8", [*RECOMMENDED, *DELAY_LOSS, "duration_s=6"]),
    "stress_swap8_braking_split_bursts": ("stress/swap8", ["control.barrier=braking", "estimator=split", *BURSTS,
                                                           "duration_s=6"]),
    "stress_corridor_pass_recommended": ("stress/corridor_pass", [*RECOMMENDED, "duration_s=6"]),
    # chapter 4: formations, deformation, morphing, topologies, a killed leader
    "formation_rigid": ("formation_rigid", ["duration_s=6"]),
    "formation_scale_rotate": ("formation_scale_rotate", ["duration_s=6"]),
    "formation_morph": ("formation_morph", ["duration_s=6"]),
    "formation_gap": ("formation_gap", ["duration_s=6"]),
    "convoy": ("convoy", ["duration_s=6"]),
    "hierarchy": ("hierarchy", ["duration_s=6"]),
    "leader_failure": ("leader_failure", ["duration_s=6"]),
    # robot models: a mixed swarm, the Robotarium's differential drives, each planar model alone
    "heterogeneous": ("heterogeneous", ["duration_s=6"]),
    "robotarium_like": ("robotarium_like", ["duration_s=6"]),
    "case_study_unicycle": ("case_study", ["robots.model=unicycle", "duration_s=6"]),
    "case_study_omni": ("case_study", ["robots.model=omni", "duration_s=6"]),
    "case_study_unicycle_dynamic": ("case_study", ["robots.model=unicycle_dynamic", "duration_s=6"]),
    "stress_swap10_unicycle_recommended_delay_loss": ("stress/swap10_unicycle", [*RECOMMENDED, *DELAY_LOSS,
                                                                                  "duration_s=6"]),
    # the same before the speed ramp: a kinematic neighbour anywhere its top speed reaches
    "stress_swap10_unicycle_no_ramp_delay_loss": ("stress/swap10_unicycle", [*RECOMMENDED[:-1], *DELAY_LOSS,
                                                                              "duration_s=6"]),
    "stress_swap10_dynamic_recommended_delay": ("stress/swap10_unicycle_dynamic",
                                                         [*RECOMMENDED, "network.delay=100ms", "duration_s=6"]),
    # every model in one swarm under the backup barrier: each neighbour braking as its model does
    "stress_swap10_mixed_recommended": ("stress/swap10_mixed", [*RECOMMENDED, "duration_s=6"]),
    # scoped shares on a lattice, with the thesis law and with the recommended configuration
    "lattice_12_scoped": (LATTICE, ["network.share_scope=cells"]),
    "lattice_12_scoped_recommended": (LATTICE, ["network.share_scope=cells", *RECOMMENDED]),
    # the run tests/test_hosting_runs.py repeats over processes, two robots per process
    "case_study_6s": ("case_study", ["duration_s=6"]),
}

# trajectory_sha256 of each case with control.solver = "osqp", the reference solver (the
# default until commit "Exact QP solver..."). Computed before the restructuring of the package (commit fef7143),
# and unchanged by it, except the five runs of planar robot models, which moved once, on purpose,
# when one controller took over every model (commit "One controller..."): its rows come in one
# order for every model (walls, obstacles, neighbours, the model's own), the walls as e|e| - r^2
# (the planar path had the foot-point form e^2 - r^2: equal inside the workspace, but blind
# outside it), its QP sized and grown as the double integrator's, each neighbour's estimate
# bounded by that neighbour's own acceleration. Over the full scenarios the outcomes are those of
# before (collisions, goals, infeasible steps; min h within 1e-4): see that commit.
# R (RECOVERY): four hashes of the recommended configuration moved on purpose when it gained the
# speed bound (control.speed_limit = "auto", agents/speed_limit.py) and the backup barrier its
# recovery from h < 0 (agents/backup.dcbf_rows). stress_swap8_recommended_delay_loss: the
# robots' own h (with derived margins) went below 0 under 100 ms + 30 % loss, where the
# full-rate row was infeasible: 17 -> 4 infeasible steps (exact; 17 -> 4 with OSQP), min h in
# the world 0.18036 -> 0.18036 (equal to 1e-8), 0 collisions either way.
# stress_corridor_pass_recommended and lattice_12_scoped_recommended moved with OSQP only: one
# more (inactive) row changes ADMM's iterates; DAQP's answer is the same to the bit, and so are
# their outcomes (min h within 1e-8).
# S (SHIFT): the nine hashes of the three recommended cases (here, in PINNED and in
# PINNED_COMPILED) moved on purpose when the backup barrier's bound on how far a velocity error
# moves a braking path became the tight one, e_v (|v_j| + e_v / 2) / alpha instead of
# e_v (|v_j| + e_v) / alpha (agents/backup.braking_path_shift_m): the derived clearances shrink
# (by e_v^2 / (2 alpha), 0.02 m at rest with a 0.14 s old state). Outcomes, exact / OSQP /
# compiled alike: 0 collisions and the same goals; stress_swap8_recommended_delay_loss min h
# 0.1803 -> 0.1282, infeasible steps 4 -> 9 (OSQP: 4 + 2 backup -> 9 + 5 backup);
# stress_corridor_pass_recommended min h 0.0424 -> 0.0355; lattice_12_scoped_recommended
# 0.0318 -> 0.0261. Over the stress suite at five seeds: docs/crowds.md.
# P (RAMP): the three hashes of the recommended cases with kinematic robots (here in PINNED and
# PINNED_COMPILED) moved on purpose when the recommended configuration gained the speed ramp
# (control.speed_ramp_mps2 = 2, agents/margins.kinematic_error_bound): their old hashes held in
# stress_swap10_unicycle_no_ramp_delay_loss until J, and in the git history. Over these 6 s, 0 collisions
# either way; stress_swap10_unicycle_recommended_delay_loss min h 0.527 -> 0.286 m^2 and 0 -> 31
# infeasible steps (the neighbours' clearance shrinks: they pass nearer, and brake where the
# QP has no answer); stress_swap10_mixed_recommended min h 0.0156 -> 0.0216, backup steps 8 -> 6.
# Over the stress suite at five seeds: docs/crowds.md ("The speed ramp").
# A (APART): five hashes of two recommended cases (here, in PINNED and in PINNED_COMPILED) moved
# on purpose when the backup barrier's recovery row for a pair (h < 0 in the robot's own view)
# became a push straight apart, n . u >= max(alpha / 2, n . u_b), instead of a push along the
# gradient over the braking paths, which rewarded overtaking: two double integrators crossing at
# right angles under 100 ms of delay both sped on and met at 0.00 m (agents/backup.dcbf_rows,
# docs/crowds.md "Crossing at speed"). Over these 6 s, 0 collisions either way:
# stress_swap8_recommended_delay_loss min h 0.1282 -> 0.1282, 9 -> 21 infeasible steps (OSQP:
# 9 + 5 backup -> 21 + 1); stress_swap10_dynamic_recommended_delay min h 0.0750 -> 0.0757,
# 170 -> 156 infeasible and 407 -> 421 backup steps. No other hash moves: the row differs only
# where a robot sees a pair inside its derived clearance.
# J (JIGGLE): the two hashes of stress_swap10_unicycle_no_ramp_delay_loss (in PINNED and in
# PINNED_COMPILED) moved on purpose when the deadlock breaker took a robot whose net motion over
# 3 s is below 5 cm for stuck, however it jiggles (agents/nominal.DeadlockBreaker, STILL_WINDOWS):
# without the ramp these unicycles hardly move in 6 s, and at 3 s they detour. 0 collisions and
# 0 goals either way, 0 infeasible steps, min h 0.5272 -> 0.5327. No other hash moves.
PINNED_OSQP: dict[str, str] = {
    "case_study": "73065ad22d6d9cdf0cd7843747a6c69f869a6f5e4781cf729ae81b3afe88aca2",
    "crossing": "994d929b1eb1a6b96767c68d08142e7dfb5dff38e7ba3221c9dfc1600871c5c4",
    "swap_circle": "404eec4356bac8ad42a79b3646fe99bfe46c7612c5f76b1b829874023a7d3474",
    "three_d": "a10d939fcca647af13c85bce05d2b598f14e67ee80ff8aee35f581d590acfb69",
    "swap_circle_predict_jitter": "fb8c3df0b0bb40b95bec3e03f82b68a745fa45469619b30732a846ac297d0264",
    "swap_circle_robust_sensed": "d4ac8b8f12807175f04a1f3a27a2774121408ea4f6dffeb58de5f11a232be49a",
    "swap_circle_zero_corrupt_all_channels": "6889b6252ba8446af12dc5a322b5a035e69309b2bb122754ff6d53c0624e2d1d",
    "stress_swap8_thesis_delay_loss": "ead97608187d127777f6841358867b80fccf735b7ad68e34fb36cac2ceabeb8e",
    "stress_swap8_recommended_delay_loss": "ac4d9a0ac4376f4098a217a938dc5f187761d9e8bcc51b4b2481eeef04bbee58",  # R,S,A
    "stress_swap8_braking_split_bursts": "1d2b4481c798f5646383d94038938ebb3b300727ca6772b1eac47f6f4ffa4915",
    "stress_corridor_pass_recommended": "cc325ee0bc3d54add0c4f7e7e5f04ecd6eed0a1c740b70a040fa401ff2b0c029",  # R, S
    "formation_rigid": "20c9fc56585bf994dc476bac0fcc665f3013771a0d17c4ba451c8fba95abf07b",
    "formation_scale_rotate": "cda94b150a65d0a864eaf39b874c206c139431f773468abdd1ccc9d5b898ab19",
    "formation_morph": "ad212ccfa85a707b5304216373a680eeaf9f7ce4c799244abb0732c8343e9fd6",
    "formation_gap": "ea3259c0d6ee4126c7c9504ff908814ef54839cd52e3204092c833665830a3f4",
    "convoy": "bf2fdeb4f3c795f3be4d38f1e0e96d51ce9606b220fd8e199a7002944e8773b9",
    "hierarchy": "de1571ef1cf86c5b0e65cc52ce61b9368c1e86077567ef5e4df5748fafc477d2",
    "leader_failure": "cee40d02757d5efaf807d19a349efa7c2e1ac8b5c7f025253488ad81fd24f437",
    "heterogeneous": "95e94ca21330e1b82198d1185937bad1c2e74cda97000728fe5c0e1df0653be3",
    "robotarium_like": "f14800f5011af0d34965daef08ab293e6d2c95075829b625831deacf040f6b71",
    "case_study_unicycle": "9b407ed52d9d5d42d82820e69b629d6f1f964f96476b31c04fee39535a70c354",
    "case_study_omni": "b45d604dd9b7ad2835855024abdea5e471b77b3df1e2511eee15f4d604f67120",
    "case_study_unicycle_dynamic": "e20f734f7f8ca952e8b7f3ec4940d260ce551b40a638fe49c3c052346868909d",
    "lattice_12_scoped": "3b7cc03bffa5056740db459e260148485dbd50b201117c9878e877110884873a",
    "lattice_12_scoped_recommended": "e4ae86191e9452f4fc97a3e982432dea6ff6d938b2d7b0103b470e1c1d2b6502",  # R, S
    "case_study_6s": "d39689e15cd8129e101a98b595e4c414a863a2cbd1f908a5369a542ad68dedbb",
}

# trajectory_sha256 of each case with the default solver, "exact" (DAQP, agents/qp_exact.py).
# Every case moved when it became the default: the exact optimum differs from OSQP's answer at
# eps 1e-5 by up to ~1e-3 in u, which the interacting robots carry on. Outcomes over these cases
# (collisions, goals, min h, fallback steps) are compared in that commit's message.
PINNED: dict[str, str] = {
    "case_study": "04397086b78c58aafcc99966dfb011a40ea8f53c5d1cad9a0e16ed6ba2c2e3bf",
    "crossing": "e68a2bf66a5e22eaf635eb37fd9cb27aaa4b34fcf3dc129b0e0a4db3b7c0a44f",
    "swap_circle": "944120765921184320861645bf801371fa41c4fc9ad60edebd6b250371bd76d5",
    "three_d": "8510abc4ab8cf1e554587f8004447225c55d69d663fa427c694fe14c517038d8",
    "swap_circle_predict_jitter": "eea5eae44f00ea47e64135aa7dbf08ee9f1b9371686310cad93b8a9b9553fb57",
    "swap_circle_robust_sensed": "d5a8cb0e4b2478ef25f3177489c10f62fde01633f8e841cc91bcf5dd111dda5d",
    "swap_circle_zero_corrupt_all_channels": "70f5c8871208cd8abf787d482fea6b967b40206373ae4c4d54cd5ec51e943bbf",
    "stress_swap8_thesis_delay_loss": "c76936c30207286e0028b33cb7776dc7504105c32977accadf3e7478d442a51b",
    "stress_swap8_recommended_delay_loss": "2c1ba4bfae5f43e5e74e06c5b463e0f49b0ea19ed39e5c6dfc2ce4ab944fb67d",  # R,S,A
    "stress_swap8_braking_split_bursts": "556cbbcaec3e25330be419a0d47c6379ae1ee91d09fd5d47620cfd5c27e2e0d5",
    "stress_corridor_pass_recommended": "07aa5072719c3150aa1ec360e147a603cac5334e864c20882dc85e1401c96828",  # S
    "formation_rigid": "5a1982d4254960debe9b705968d53412a352d4f34ae463aa2905192f46e7aedc",
    "formation_scale_rotate": "e92f1d9249e631d6d1c4903de06b40c03545a8af0a8f0ed1ea83ffe22b4cf6ed",
    "formation_morph": "1a40683fead4b98b502907bed348fa44996d9dbc0713e9eb6ebf58bf23fe02f2",
    "formation_gap": "dc1741d1743f12bb47bde718173835aba541f29fe3a9fb216466fbd804451b99",
    "convoy": "e94780b64687a74ced6f0075c86873da65c8b882f4e4a50071e7da2f5ff2143c",
    "hierarchy": "f60ebd1e961f309753fdd90bffb9a2369b8748a98626491d638820a5f9985067",
    "leader_failure": "280340da064f1e5d199372708961766730e004fdb48225ccca8fa9ab80987880",
    "heterogeneous": "481849f7e7ac0c84f909c05f4fa965b2c6d364ff58051957c8df8bea1c8d2615",
    "robotarium_like": "b4a4688cf85653eec69c762853dd02590c415b9a3389389ab1217eef4b6b57e0",
    "case_study_unicycle": "6152e56d009d53dbac1245bf0291e2c6b57fc11f314add94c1aa1350e8de57cc",
    "case_study_omni": "d164e0183a9b0918643a226fc64ebb62c64bbc120ed2441da9a63812bad73a7a",
    "case_study_unicycle_dynamic": "226aea59eaa4fa0d18fb86a3f83b8237608428279006154c2c3ee48eafa8b9e5",
    "lattice_12_scoped": "1bdb2cf0637894fc32800c4818a785f483485429e0843db6a281d61198ebd5c1",
    "lattice_12_scoped_recommended": "233b3e2bc6d41f1ffded39b3a3b88fc8be646e322acf7197dcb32a78d8e4d0bc",  # S
    "case_study_6s": "9d0dbb9c8d4e8bdbc4f062c616a9b4bf6641ca11f6b30f98e9bb38747466a85b",
    # P
    "stress_swap10_unicycle_recommended_delay_loss": "c8312337523f2ff3b81dbb4efda03ff2f3d0022d9e327d00f13cccc9a59a7031",
    # J
    "stress_swap10_unicycle_no_ramp_delay_loss": "8b3a4e64b9f88188f9d9773a6ee103600c32890985442f96ddbedafc3d4c95f4",
    "stress_swap10_dynamic_recommended_delay": "35de1d838cdf75f6969a8562d62b292dfb38a89e6703072ada7b549c30740131",  # A
    # P
    "stress_swap10_mixed_recommended": "a6edab5f64d2b1813d5cbf1dd497e685821396874ec20a81143f0e902fb05633",
}


# trajectory_sha256 with control.core = "compiled" (agents/compiled.py; the solver "exact" for
# what it leaves to Python): its own hashes, since its sums and its QP method round otherwise
# than the Python pipeline's (tests/test_compiled_core.py compares the two step by step). The
# braking barrier is not one it covers: that run is the Python pipeline's, to the bit (PINNED's).
# Against PINNED's runs: the same collisions, goals, min h (to 1e-4) and QP outcomes, step for
# step (e.g. 2,051 solved and 349 infeasible in stress_swap8_thesis_delay_loss, both).
PINNED_COMPILED: dict[str, str] = {
    "case_study": "4c6a405a0a24beae68ce459a87d3173026bf40a367cdf98c78ef26eebce233f6",
    "swap_circle": "399b91b4b05937a798a1206821e4f4bad8634e6de074691f9a8f14cb4f58a71f",
    "three_d": "94adb3a13d01d149c7f117032d3bafa97d8232816ffebae8983764e397c5ef18",
    "swap_circle_predict_jitter": "9e893026be41605e140b3a24a21bf21aa47ba8f0104625b3f3c8d32c150f3afb",
    "swap_circle_robust_sensed": "8f41973bd41bc62065c4d695ed45cb41ae6e365a7e5ed7a89fc6cb6fb8eb5a67",
    "stress_swap8_thesis_delay_loss": "cb028d2f1f564bfb4d52c847ea4783cbdaff1d5d1acb371823b42c537cc2e1fa",
    "stress_swap8_braking_split_bursts": PINNED["stress_swap8_braking_split_bursts"],
    # the recommended configuration (the backup barrier): the Python runs' collisions, goals,
    # QP statuses, and min h to 1e-14
    "stress_swap8_recommended_delay_loss": "2a01c0e8e955ad1224c5047fe3a616f76c67194c9dbd1f90e7ed5621a5dc36c6",  # S, A
    "stress_corridor_pass_recommended": "6d4d2b26ea2ad891996a3d04ed457ee4199c3696279d9fd8d43d48db4c262f3f",  # S
    "lattice_12_scoped_recommended": "a7fe9834dfcad9bc333326d7fad0a92d7c0c957116c927fab1fc9cbe4c0ac921",  # S
    # kinematic robots (agents/compiled_kinematic.py) and the dynamic unicycle (agents/compiled_guided.py):
    # PINNED's collisions, goals, QP statuses (backup steps too) and min h
    "robotarium_like": "8e2ec4d0d8d8c0064854853c3df1e83334d913046aa839463a271360eb3eff8f",
    "case_study_unicycle": "be3811e260c43cc23e7a95134d823843d995eace2e0f943a272e4abc4650248e",
    "case_study_omni": "0cddfbf5e59950d9b9fe2ec29921e9e049159578412f76de489559f105aad4c5",
    # P
    "stress_swap10_unicycle_recommended_delay_loss": "6fa8f1881cc470aad67cf2da5c065f40e94f1dae5a51110be40e7c03020a0874",
    # J
    "stress_swap10_unicycle_no_ramp_delay_loss": "adfede063b437651bf991883fabbaf8eca7dede3ade3f68184c40c2d3d308c92",
    "case_study_unicycle_dynamic": "d484568ee41cb1cb94bb920974f0c5e016c79e12268e10135dc21ea3c61c043c",
    "stress_swap10_dynamic_recommended_delay": "4c586066bf28ce162a9195db10c3619f868738b3b4fe9669b643e8ebe5803ef9",  # A
}


def run_case(name: str, solver: str = "exact") -> dict:
    """Pinned case `name` with `solver` ("compiled": the compiled core, with "exact"), run in
    process in a fresh directory; its summary."""
    import tempfile

    from hocbf_swarm.inproc import run_inproc
    from hocbf_swarm.scenario import load

    scenario, overrides = CASES[name]
    core = ["control.core=compiled"] if solver == "compiled" else []
    sets = ["time.mode=lockstep", "time.transport=inproc", "world.figures=false",
            f"control.solver={'exact' if solver == 'compiled' else solver}", *core, *overrides]
    logging.disable(logging.CRITICAL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # e.g. the sensing-radius rule: a warning, not the subject here
        s = load(scenario, sets)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
        run_inproc(s, Path(tmp))
        summary = json.loads((Path(tmp) / "summary.json").read_text())
    summary["pinned_wall_s"] = time.perf_counter() - start
    return summary


SOLVERS = {"exact": PINNED, "osqp": PINNED_OSQP, "compiled": PINNED_COMPILED}
OSQP_IN_SUITE = ("case_study", "three_d", "swap_circle_robust_sensed", "stress_swap8_thesis_delay_loss",
                 "stress_swap8_recommended_delay_loss", "stress_swap8_braking_split_bursts", "formation_morph",
                 "case_study_unicycle")
ALL_KEYS = [(name, solver) for solver, table in SOLVERS.items() for name in CASES if name in table]
KEYS = (ALL_KEYS if os.environ.get("PINNED_ALL") or __name__ == "__main__"
        else [(name, solver) for name, solver in ALL_KEYS if solver != "osqp" or name in OSQP_IN_SUITE])


def run_all() -> dict[tuple[str, str], dict]:
    """Every pinned case with each solver, two at a time (fresh interpreters: the runs share nothing)."""
    keys = KEYS
    with ProcessPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1)),
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        return dict(zip(keys, pool.map(run_case, *zip(*keys))))


@pytest.fixture(scope="module")
def summaries() -> dict[tuple[str, str], dict]:
    return run_all()


@pytest.mark.parametrize("name,solver", KEYS)
def test_the_pinned_run_has_its_trajectory(name, solver, summaries):
    summary = summaries[name, solver]
    assert summary["status"] == "completed"
    assert summary["trajectory_sha256"] == SOLVERS[solver][name], (
        f"{name} ({solver}): the trajectory moved; numeric profile {numerics.profile()} (hocbf_swarm/numerics.py)")


if __name__ == "__main__":  # the table: name, hash, whether it is the pinned one, wall seconds, the run
    sys.path.insert(0, str(Path(__file__).parent.parent))
    start = time.perf_counter()
    for (name, solver), s in run_all().items():
        mark = "=" if s["trajectory_sha256"] == SOLVERS[solver].get(name) else "MOVED"
        print(f"{name:38s} {solver:8s} {s['trajectory_sha256']} {mark:5s} {s['pinned_wall_s']:5.1f} s "
              f"collisions={s['collisions']} goals={s['goals_reached']}/{s['robots']} "
              f"min_h={s.get('min_h_robot', float('nan')):.4f} "
              f"qp={ {k: sum(v) for k, v in s.get('qp_status_counts', {}).items() if sum(v)} }")
    print(f"{len(KEYS)} runs in {time.perf_counter() - start:.1f} s")
