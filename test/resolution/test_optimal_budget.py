"""The `optimal` method against the paper's methods at the same state (issue 13 item 6).

Two guarantees that follow from optimality, checked against the paper's own velocities
(eqs 14, 20-21, 34) computed by the other methods, on random states:

- under saturation the optimal method is never slower than anti_saturation_flow_optimization
  (Figure 5: eq 34, then eqs 20-21) where that method's velocity is a point of the optimal
  method's problem: same direction (eq 24), within its boxes, within its flow budget. This
  needs the same budget as eq 23 gives the paper's methods, sum_i Q_i <= Q_f (total Q_f + Q_l):
  with issue 7's stricter sum_i Q_i + Q_l <= Q_f the optimal method was slower than ASFO
  wherever ASFO's cap bound (checked below as well);
- without saturation it never uses more flow than flow_optimization (eq 34) where that
  method's velocity meets the task within the boxes: exactly for the unsmoothed LP, and for the
  smoothed QP when the previous command is flow_optimization's own (then the smoothing costs
  nothing at that point, so the optimum's flow can only be lower).

The flows are eqs 16/19 computed by hand (test_optimal.flow_by_hand), the task from the
Jacobian; nothing is read back from the optimal method but its q_dot and s.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hydroarm_control.resolution import ResolutionParams, resolve
from hydroarm_control.resolution.optimal import step_problem
from test.resolution.test_optimal import LPM, flow_by_hand, random_states, with_optimal

N = 600
TOL_S = 1e-7


@pytest.fixture(scope="module")
def params(arm) -> ResolutionParams:
    """Shipped settings, no time budget hiccups, no issue 11 acceleration box (random previous
    velocities are not the arm's own), Section 4.3's supply (Q_max 17, Q_f 15 L/min)."""
    shipped = ResolutionParams.from_config(arm.config)
    return dataclasses.replace(
        shipped, optimal=dataclasses.replace(shipped.optimal, time_budget=1.0),
        limit_handling=False, q_max=17 * LPM, q_f=15 * LPM)


def test_shipped_budget_is_eq_23s(arm, params) -> None:
    """sum_i Q_i <= Q_f as eqs 20-23 give the paper's methods (their total is Q_f + Q_l)."""
    for q, xdot, prev in random_states(arm, 20, seed=31):
        assert step_problem(arm, q, xdot, params, prev).flow_budget == params.q_f
    strict = with_optimal(params, cap_includes_leakage=True)
    q, xdot, prev = next(random_states(arm, 1, seed=32))
    assert step_problem(arm, q, xdot, strict, prev).flow_budget == params.q_f - params.q_leak


def _asfo_comparison(arm, p: ResolutionParams, seed: int) -> tuple[int, int, list[float]]:
    """(comparable states, states where ASFO's cap bound, s_opt - k_n at each comparable one)."""
    comparable, capped, gaps = 0, 0, []
    for q, xdot, prev in random_states(arm, N, seed=seed, speed=(0.1, 0.9)):
        asfo = resolve(arm, q, xdot, "anti_saturation_flow_optimization", p, previous=prev)
        jac = arm.position_jacobian(q)
        k_n = asfo.flow_scale
        problem = step_problem(arm, q, xdot, p, prev)
        flow = flow_by_hand(arm, q, asfo.qdot)
        if not (np.max(np.abs(jac @ asfo.qdot - k_n * xdot)) < 1e-9  # eq 24: direction kept
                and np.all(asfo.qdot >= problem.lower) and np.all(asfo.qdot <= problem.upper)
                and flow <= problem.flow_budget * (1 + 1e-12)):
            continue
        opt = resolve(arm, q, xdot, "optimal", p, previous=prev)
        assert not opt.fallback
        comparable += 1
        capped += k_n < 1.0
        gaps.append(opt.scale - k_n)
        # the optimal method's own answer holds its budget (eqs 16/19 by hand)
        assert flow_by_hand(arm, q, opt.qdot) <= problem.flow_budget * (1 + 1e-9)
    return comparable, capped, gaps


def test_never_slower_than_asfo_where_its_velocity_is_feasible(arm, params) -> None:
    comparable, capped, gaps = _asfo_comparison(arm, params, seed=33)
    assert comparable > N // 4 and capped > 50  # both regimes, and many capped states
    assert min(gaps) >= -TOL_S
    # and it is strictly faster somewhere: it picks the null-space velocity, ASFO only scales
    assert sum(g > 1e-3 for g in gaps) > capped // 4


def test_with_issue_7s_stricter_cap_it_was_slower_than_asfo(arm, params) -> None:
    """The diagnosis behind the budget (docs/optimal.md): with sum Q_i + Q_l <= Q_f the
    comparable states are those where ASFO uses at most Q_f - Q_l, and wherever ASFO's cap
    binds it uses exactly Q_f: those states are not comparable at all. So count the states
    where ASFO's eq 23 budget binds and compare the speeds directly."""
    strict = with_optimal(params, cap_includes_leakage=True)
    slower, bound = 0, 0
    for q, xdot, prev in random_states(arm, N, seed=34, speed=(0.1, 0.9)):
        asfo = resolve(arm, q, xdot, "anti_saturation_flow_optimization", strict, previous=prev)
        if asfo.flow_scale >= 1.0:
            continue
        bound += 1
        opt = resolve(arm, q, xdot, "optimal", strict, previous=prev)
        eq23 = resolve(arm, q, xdot, "optimal", params, previous=prev)
        slower += opt.scale < asfo.flow_scale - 1e-6
        assert eq23.scale >= opt.scale - TOL_S  # a larger budget never slows it
    assert bound > 50 and slower > 0


def test_never_more_flow_than_flow_optimization(arm, params) -> None:
    free = dataclasses.replace(params, q_max=62 * LPM, q_f=60 * LPM)
    lp = with_optimal(free, smoothness_weight=0.0)
    compared = 0
    for q, xdot, prev in random_states(arm, N, seed=35, speed=(0.02, 0.8)):
        fo = resolve(arm, q, xdot, "flow_optimization", free, previous=prev)
        jac = arm.position_jacobian(q)
        problem = step_problem(arm, q, xdot, lp, prev)
        if not (np.max(np.abs(jac @ fo.qdot - xdot)) < 1e-9
                and np.all(fo.qdot >= problem.lower) and np.all(fo.qdot <= problem.upper)):
            continue
        compared += 1
        q_fo = flow_by_hand(arm, q, fo.qdot)
        unsmoothed = resolve(arm, q, xdot, "optimal", lp, previous=prev)
        assert unsmoothed.scale >= 1.0 - 1e-9
        assert flow_by_hand(arm, q, unsmoothed.qdot) <= q_fo * (1 + 1e-7) + 1e-13
        # smoothed, from flow_optimization's own command: rho/2 |q_dot - prev|^2 is 0 there
        smoothed = resolve(arm, q, xdot, "optimal", free, previous=fo.qdot)
        assert smoothed.scale >= 1.0 - 1e-9
        assert flow_by_hand(arm, q, smoothed.qdot) <= q_fo * (1 + 1e-7) + 1e-13
    assert compared > N // 2
