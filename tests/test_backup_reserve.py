"""The backup barrier's derived margins over a step (agents/barriers/backup.py): the clearance
is held at one level, the one reached control.margin_reserve_s after the step ends, so a pair
at rest whose knowledge keeps a steady age may close to that level (not to where the growth
over one step, paid from gamma T h, would stop it); braking meets the row wherever the
clearance of what is known now is met; inside that, the row asks for a push out."""

from __future__ import annotations

import numpy as np
import pytest

from hocbf_swarm.agents.barriers.backup import Backup
from hocbf_swarm.agents.barriers.base import Neighbours
from hocbf_swarm.agents.controller import Controller
from hocbf_swarm.scenario import ScenarioError, from_dict

AGE_S = 0.12  # a 100 ms share delay and the sensing period: what knowledge is, steadily


def pair_controller(reserve_s: float) -> Controller:
    return Controller(from_dict({
        "workspace": {"lower": [-5.0, -5.0], "upper": [5.0, 5.0]},
        "robots": {"start": [[0.0, 0.0], [2.0, 0.0]], "goal": [[2.0, 0.0], [0.0, 0.0]], "d_safe": 0.5},
        "control": {"barrier": "backup", "margin": "auto", "margin_reserve_s": reserve_s},
        "estimator": "split_predict",
    }), 0)


def at_rest(ctrl: Controller, distance_m: float) -> Neighbours:
    """Robot 1 at rest `distance_m` ahead of robot 0 along x, known AGE_S late, split responsibility."""
    return Neighbours(p=np.array([[distance_m, 0.0]]), v=np.zeros((1, 2)), u_hat=np.zeros((1, 2)),
                      share=np.array([0.5]), margin_m=np.zeros(1), age_s=np.array([AGE_S]), speed_mps=np.zeros(1),
                      extrapolation=("velocity",), accel_bound=np.array([ctrl.accel_bound]), fixed_radius_m=None,
                      offsets_m=None)


def clearance(ctrl: Controller, ahead_s: float) -> float:
    near = at_rest(ctrl, 1.0)
    return float(Backup._clearance(ctrl.setup, near, near.age_s + ahead_s, ctrl.accel_bound * np.array([ahead_s]))[0])


def row(ctrl: Controller, distance_m: float) -> tuple[np.ndarray, float]:
    rows = ctrl.barrier.pair_rows(ctrl.setup, ctrl.state(np.zeros(4)), at_rest(ctrl, distance_m))
    return rows.A[0], float(rows.b[0])


@pytest.mark.parametrize("reserve_s", [0.0, 0.04, 0.1])
def test_a_pair_at_rest_may_close_to_the_level_and_no_further(reserve_s):
    ctrl = pair_controller(reserve_s)
    T = ctrl.dt_s
    level, need = clearance(ctrl, T + reserve_s), clearance(ctrl, 0.0)
    assert level >= need > ctrl.d_safe
    toward = np.array([0.5, 0.0])  # m/s^2 toward the neighbour
    # 5 mm outside the level: approaching is allowed. Rows with the clearance at the age now and
    # at its end (a + T), the growth paid from gamma T h, stopped such a pair at
    # (c(a + T) - c(a)) / (gamma T) ~ 0.1 m outside c(a).
    G, b = row(ctrl, level + 0.005)
    assert G @ toward >= b
    # between the two clearances: hold (braking, here rest, meets the row; approaching does not)
    if level - need > 0.002:
        G, b = row(ctrl, 0.5 * (level + need))
        assert 0.0 >= b and G @ toward < b
    # inside what is known now needs: a push out, which rest does not give and moving
    # away at the braking capability does
    G, b = row(ctrl, need - 0.01)
    assert b > 0.0 and G @ np.array([-ctrl.alpha, 0.0]) >= b


def test_braking_meets_the_row_wherever_what_is_known_now_is_safe():
    ctrl = pair_controller(0.04)
    need = clearance(ctrl, 0.0)
    for distance in np.linspace(need, need + 1.0, 41):
        _, b = row(ctrl, distance)
        assert b <= 1e-12, distance  # rest (the braking input at rest) meets it


def test_the_reserve_is_checked_by_name():
    base = {"workspace": {"lower": [0.0, 0.0], "upper": [2.0, 2.0]},
            "robots": {"start": [[0.5, 0.5]], "goal": [[1.5, 0.5]]}}
    for bad in (-0.01, float("inf"), float("nan"), "soon"):
        with pytest.raises(ScenarioError, match="control.margin_reserve_s"):
            from_dict({**base, "control": {"margin_reserve_s": bad}})
    assert from_dict(base).control.margin_reserve_s == 0.04
