"""Recovery from h < 0 with the backup barrier (agents/backup.dcbf_rows, RECOVERY_SHARE):
pairs, triples and fours started inside d_safe move apart instead of freezing, and nobody else is
touched on the way."""

from __future__ import annotations

import warnings

import numpy as np

from hocbf_swarm.scenario import ScenarioWarning, from_dict
from hocbf_swarm.simulate import simulate

D_SAFE = 0.5
# stated in docs/crowds.md: the slowest of 160 random clusters took 0.65 s (pairs), 1.21 s (triples)
# and 1.59 s (four robots inside each other)
RECOVERY_TIME_S = {2: 1.5, 3: 1.5, 4: 2.0}


def _cluster(rng: np.random.Generator, n_inside: int, n_others: int) -> tuple[np.ndarray, np.ndarray]:
    """Robots 0..n_inside-1 within d_safe of robot 0 (0.25-0.48 m out), the others at least
    0.9 m from everyone; speeds up to ~0.3 m/s in random directions."""
    p = [np.zeros(2)]
    for _ in range(1, n_inside):
        angle = rng.uniform(0, 2 * np.pi)
        p.append(rng.uniform(0.25, 0.48) * np.array([np.cos(angle), np.sin(angle)]))
    while len(p) < n_inside + n_others:
        q = rng.uniform(-1.6, 1.6, 2)
        if min(np.linalg.norm(q - r) for r in p) >= 0.9:
            p.append(q)
    return np.array(p), rng.normal(0, 0.15, (len(p), 2))


def _goals_through(rng: np.random.Generator, p0: np.ndarray) -> np.ndarray:
    """Goals 3 m out on the far side of the cluster's centre: every nominal presses inwards."""
    centre = p0.mean(axis=0)
    while True:
        away = centre - p0 + rng.normal(0, 0.05, p0.shape)
        goals = centre + 3.0 * away / np.linalg.norm(away, axis=1)[:, None]
        if min(np.linalg.norm(goals[i] - goals[j]) for i in range(len(p0)) for j in range(i)) > 1.0:
            return goals


def _run(p0: np.ndarray, v0: np.ndarray, goals: np.ndarray, duration_s: float = 3.0):
    n = len(p0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScenarioWarning)
        s = from_dict({
            "workspace": {"lower": [-10.0, -10.0], "upper": [10.0, 10.0], "walls": False},
            "robots": {"start": [[-8.0 + i, -9.0] for i in range(n)], "goal": goals.tolist(), "d_safe": D_SAFE,
                       "sensing_radius": 3.0, "u_max": 2.0},
            "control": {"barrier": "backup", "margin": "auto"}, "estimator": "split_predict", "duration_s": duration_s,
        })
    r = simulate(s, initial=(p0, v0))
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    dist = np.stack([np.linalg.norm(r.p[:, i] - r.p[:, j], axis=1) for i, j in pairs], axis=1)
    return r.t, dist


def test_pairs_triples_and_fours_inside_d_safe_move_apart_in_time_and_touch_nobody_else(rng):
    for trial in range(9):
        n_inside = 2 + trial % 3
        p0, v0 = _cluster(rng, n_inside, 1)
        goals = _goals_through(rng, p0)
        t, dist = _run(p0, v0, goals)
        inside = dist[0] <= D_SAFE
        assert inside.any()
        for k in range(dist.shape[1]):
            if inside[k]:
                out = np.nonzero(dist[:, k] > D_SAFE)[0]
                assert len(out) and t[out[0]] <= RECOVERY_TIME_S[n_inside], (trial, k, dist[:, k].max())
                assert np.all(dist[out[0]:, k] > D_SAFE), (trial, k)  # and it stays out
            else:
                assert dist[:, k].min() > D_SAFE, (trial, k)  # no new contact on the way out


def test_a_row_inside_asks_for_a_push_it_can_give():
    """At rest inside d_safe the full rate gamma T |h| is beyond every admissible input (the old
    rule: infeasible, braking, frozen for good); the recovery row asks for a push out at
    RECOVERY_SHARE of alpha, which the input polygon holds."""
    from hocbf_swarm.agents import backup

    alpha, T, gamma = 1.9, 0.02, 10.0
    p, v = np.zeros(2), np.zeros(2)
    pj, vj = np.array([0.34, 0.0]), np.zeros((1, 2))
    u_b = backup.braking_input(v, alpha, T)
    now = backup.pair_backup(p, v, pj[None], vj, alpha, D_SAFE)
    after = backup.pair_backup(*backup.held(p, v, u_b, T), pj[None], vj, alpha, D_SAFE)
    assert now.h[0] < 0
    full = backup.dcbf_rows(now.h, after, u_b, T, gamma)
    best = float(np.max(np.linalg.norm(full.A, axis=1) * alpha))  # the most G u can be over the disc
    assert full.b[0] > best  # nothing admissible meets it
    recovery = backup.dcbf_rows(now.h, after, u_b, T, gamma, alpha=alpha)
    push = -alpha * backup.RECOVERY_SHARE * np.array([1.0, 0.0]) / 1.0  # away from j, half the capability
    assert recovery.A[0] @ push >= recovery.b[0] - 1e-15
    assert recovery.A[0] @ np.zeros(2) < recovery.b[0]  # standing still is not enough


def test_a_pair_row_inside_pushes_straight_apart_and_leaves_other_rows_alone(rng):
    """With `away` (a pair's vector from j to i) a row with h < 0 asks for n . u >= max(alpha/2,
    n . u_b): a push apart that pushing apart at full meets, and that speeding on beside j (the
    gradient over the braking paths rewarded it: tests/test_cross_at_speed.py) does not. Rows
    with h >= 0 are the rows without `away`, to the bit."""
    from hocbf_swarm.agents import backup

    alpha, T, gamma = 1.96, 0.02, 10.0
    seen_inside = seen_outside = 0
    for _ in range(200):
        p, v = rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2)
        pj, vj = p + rng.uniform(-1.2, 1.2, 2), rng.uniform(-2, 2, (1, 2))
        u_b, u_j = backup.braking_input(v, alpha, T), backup.braking_input(vj, alpha, T)
        now = backup.pair_backup(p, v, pj[None], vj, alpha, D_SAFE)
        after = backup.pair_backup(*backup.held(p, v, u_b, T), *backup.held(pj[None], vj, u_j, T), alpha, D_SAFE)
        n = (p - pj) / np.linalg.norm(p - pj)
        plain = backup.dcbf_rows(now.h, after, u_b, T, gamma, 0.5, True, alpha)
        apart = backup.dcbf_rows(now.h, after, u_b, T, gamma, 0.5, True, alpha, away=n[None])
        if now.h[0] >= 0:
            seen_outside += 1
            assert np.array_equal(plain.A, apart.A) and np.array_equal(plain.b, apart.b)
            continue
        seen_inside += 1
        assert apart.A[0] @ (alpha * n) >= apart.b[0] - 1e-12  # pushing apart at full meets it
        for _ in range(20):  # and nothing that pushes apart by less than alpha/2 does
            u = rng.uniform(-alpha, alpha, 2)
            if n @ u < backup.RECOVERY_SHARE * alpha - 1e-9:
                assert apart.A[0] @ u < apart.b[0]
        if n @ u_b > backup.RECOVERY_SHARE * alpha:  # an approaching pair brakes at least as hard as before
            assert apart.A[0] @ u_b >= apart.b[0] - 1e-12
    assert seen_inside > 20 and seen_outside > 20
