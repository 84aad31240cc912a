"""The paper's four methods through the public API (`resolve`, `Resolver`), against the
equations written out here with numpy (eqs 14, 19-24, 29-35)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hydroarm_control.model import InputError
from hydroarm_control.resolution import (
    ResolutionParams,
    Resolver,
    UnknownMethodError,
    get_method,
    methods,
    resolve,
)
from hydroarm_control.resolution.paper import PAPER_METHODS

LPM = 1e-3 / 60.0
NON_SCALING = ("pseudo_inverse", "flow_optimization")
SCALING = ("anti_saturation", "anti_saturation_flow_optimization")


@pytest.fixture(scope="module")
def params(arm) -> ResolutionParams:
    """The shipped gains without limit handling: these tests check the paper's equations as
    written ("pure eq 14"); the limit-handled methods are tested in test_joint_limits_sns.py."""
    return dataclasses.replace(ResolutionParams.from_config(arm.config), limit_handling=False)


def random_states(arm, count: int, seed: int, speed: tuple[float, float] = (0.01, 1.0),
                  margin: float = 0.0):
    """(q, xdot) pairs inside the limits, xdot in random directions with |xdot| in `speed`."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = arm.random_configuration(rng, margin=margin)
        d = rng.normal(size=3)
        yield q, d / np.linalg.norm(d) * rng.uniform(*speed)


def eq_34_by_hand(arm, q, xdot, k, k_m) -> np.ndarray:
    """Eq 34 from numpy's SVD pseudo-inverse, eq 7/19 areas and eq 32's gradient by hand."""
    jac = arm.position_jacobian(q)
    jp = np.linalg.pinv(jac)
    qs = jp @ xdot
    grad_h = arm.flow_consumption_rates(q, qs)  # eq 29: f_i A_i, area by the direction of q_s
    lo, hi = arm.lower, arm.upper
    n = len(q)
    grad_m = (hi - lo) ** 2 * (2 * q - hi - lo) / ((hi - q) ** 2 * (q - lo) ** 2) / n
    # hydroarm clips the joint-limit term to the joint velocity limits (docs/resolution.md).
    limit_term = np.clip(k_m * grad_m, -arm.velocity_limits, arm.velocity_limits)
    return qs + (np.eye(n) - jp @ jac) @ (k * np.diag(qs) @ grad_h - limit_term)


def test_the_four_paper_methods_are_registered_under_their_names() -> None:
    for name in ("pseudo_inverse", "anti_saturation", "flow_optimization",
                 "anti_saturation_flow_optimization"):
        assert name in methods() and get_method(name).name == name
    assert set(PAPER_METHODS) <= set(methods())


@pytest.mark.parametrize("method", PAPER_METHODS)
def test_every_method_tracks_or_scales_xdot_at_1000_random_states(arm, params, method) -> None:
    """Eq 35 (J q_dot = xdot) for non-scaling methods, eq 24 (J q_dot = k_n xdot) for the rest."""
    for q, xdot in random_states(arm, 1000, seed=41):
        res = resolve(arm, q, xdot, method, params)
        assert res.manipulability > params.manipulability_threshold and not res.damped
        achieved = arm.position_jacobian(q) @ res.qdot
        if method in NON_SCALING:
            np.testing.assert_allclose(achieved, xdot, rtol=0, atol=1e-9)
            assert res.flow_scale == 1.0 and res.scale == 1.0
        else:
            np.testing.assert_allclose(achieved, res.scale * xdot, rtol=0, atol=1e-9)


def test_pseudo_inverse_is_the_minimum_norm_solution_of_eq_14(arm, params) -> None:
    for q, xdot in random_states(arm, 300, seed=42):
        res = resolve(arm, q, xdot, "pseudo_inverse", params)
        np.testing.assert_allclose(res.qdot, np.linalg.lstsq(arm.position_jacobian(q), xdot,
                                                             rcond=None)[0], atol=1e-10)


def test_flow_optimization_is_eq_34_by_hand(arm, params) -> None:
    clipped = 0
    for q, xdot in random_states(arm, 500, seed=43, margin=0.01):
        res = resolve(arm, q, xdot, "flow_optimization", params)
        want = eq_34_by_hand(arm, q, xdot, params.k, params.k_m)
        np.testing.assert_allclose(res.qdot, want, rtol=1e-8, atol=1e-10)
        clipped += int(np.any(np.abs(params.k_m * eq_34_grad_m(arm, q)) > arm.velocity_limits))
    assert 0 < clipped < 250  # both regimes are exercised


def eq_34_grad_m(arm, q):
    lo, hi = arm.lower, arm.upper
    return (hi - lo) ** 2 * (2 * q - hi - lo) / ((hi - q) ** 2 * (q - lo) ** 2) / len(q)


def test_away_from_the_limits_flow_optimization_is_eq_34_without_any_clipping(arm, params) -> None:
    for q, xdot in random_states(arm, 300, seed=50, margin=0.1):
        assert np.all(np.abs(params.k_m * eq_34_grad_m(arm, q)) <= arm.velocity_limits)
        jac = arm.position_jacobian(q)
        jp = np.linalg.pinv(jac)
        qs = jp @ xdot
        want = qs + (np.eye(7) - jp @ jac) @ (
            params.k * qs * arm.flow_consumption_rates(q, qs) - params.k_m * eq_34_grad_m(arm, q))
        np.testing.assert_allclose(resolve(arm, q, xdot, "flow_optimization", params).qdot, want,
                                   rtol=1e-8, atol=1e-10)


def test_the_joint_limit_term_never_asks_more_than_the_velocity_limits(arm, params) -> None:
    """On, near and beyond a limit the null-space push stays bounded (eq 32 alone is not)."""
    rng = np.random.default_rng(51)
    p = dataclasses.replace(params, k=0.0)  # isolate the joint-limit term
    bound = np.linalg.norm(arm.velocity_limits)  # |N v| <= |v| for an orthogonal projector
    for _ in range(300):
        q = rng.uniform(arm.lower - 0.05, arm.upper + 0.05)
        res = resolve(arm, q, [0.0, 0.05, 0.0], "flow_optimization", p)
        qs = np.linalg.pinv(arm.position_jacobian(q)) @ np.array([0.0, 0.05, 0.0])
        assert np.linalg.norm(res.qdot - qs) <= bound + 1e-9


def test_flow_optimization_lowers_the_flow_when_far_from_the_limits(arm, params) -> None:
    """With k < 0 and no joint-limit term the null-space step descends the flow (eq 31)."""
    p = dataclasses.replace(params, k_m=0.0)
    lower = 0
    states = list(random_states(arm, 500, seed=44))
    for q, xdot in states:
        pi = resolve(arm, q, xdot, "pseudo_inverse", p)
        fo = resolve(arm, q, xdot, "flow_optimization", p)
        lower += fo.demand_flow_after < pi.demand_flow_after
    assert lower >= 0.8 * len(states)


def test_reported_flows_are_eq_19_and_22_of_the_commanded_velocity(arm, params) -> None:
    for method in PAPER_METHODS:
        for q, xdot in random_states(arm, 200, seed=45, speed=(0.01, 3.0)):
            res = resolve(arm, q, xdot, method, params)
            np.testing.assert_allclose(res.joint_flows, arm.joint_flows(q, res.qdot), rtol=1e-12)
            assert res.demand_flow_after == pytest.approx(arm.demand_flow(q, res.qdot), rel=1e-12)
            assert np.all(res.joint_flows >= 0.0)
            # "before" is the uncorrected velocity: qdot / k_n.
            before = arm.demand_flow(q, res.qdot / res.flow_scale)
            assert res.demand_flow_before == pytest.approx(before, rel=1e-9)
            assert res.saturated == (res.demand_flow_before > params.q_max)
            assert res.compute_time > 0.0 and res.method == method


@pytest.mark.parametrize("method", SCALING)
def test_anti_saturation_caps_the_demand_for_any_xdot_however_large(arm, params, method) -> None:
    """Eq 23: Q_kn <= Q_f + Q_l; eq 24: the endpoint velocity keeps its direction."""
    p = dataclasses.replace(params, q_max=17 * LPM, q_f=15 * LPM)
    capped = 0
    for q, xdot in random_states(arm, 1000, seed=46, speed=(0.01, 1e4)):
        res = resolve(arm, q, xdot, method, p)
        assert arm.demand_flow(q, res.qdot) <= p.q_f + p.q_leak + 1e-15
        achieved = arm.position_jacobian(q) @ res.qdot
        cos = achieved @ xdot / (np.linalg.norm(achieved) * np.linalg.norm(xdot))
        assert cos == pytest.approx(1.0, abs=1e-12)
        unscaled = resolve(arm, q, xdot, method.replace("anti_saturation_", "").replace(
            "anti_saturation", "pseudo_inverse"), p)
        if unscaled.demand_flow_after - p.q_leak > p.q_f:
            capped += 1
            assert res.flow_scale == pytest.approx(p.q_f / (unscaled.demand_flow_after - p.q_leak))
            assert res.demand_flow_after == pytest.approx(p.q_f + p.q_leak, rel=1e-12)
            np.testing.assert_allclose(res.qdot, res.flow_scale * unscaled.qdot, rtol=1e-12)
        else:
            assert res.flow_scale == 1.0
            np.testing.assert_array_equal(res.qdot, unscaled.qdot)
    assert capped > 500  # the sample really exercises the cap


def test_the_correction_starts_at_q_f_and_is_continuous_there(arm, params) -> None:
    """k_n applies as soon as Q_n > Q_f (below Q_max), so q_dot does not jump (eq 20)."""
    q = np.radians([0, -30, 0, 60, 0, 0, 0])
    direction = np.array([0.0, 0.6, 0.8])
    unit = resolve(arm, q, direction, "pseudo_inverse", params)
    s_star = params.q_f / (unit.demand_flow_after - params.q_leak)  # Q_n = Q_f here (eq 19 is
    eps = 1e-7                                                      # linear along a ray)
    below = resolve(arm, q, s_star * (1 - eps) * direction, "anti_saturation", params)
    above = resolve(arm, q, s_star * (1 + eps) * direction, "anti_saturation", params)
    assert below.flow_scale == 1.0 and above.flow_scale < 1.0
    assert not above.saturated  # between Q_f + Q_l and Q_max: corrected, not saturated
    np.testing.assert_allclose(above.qdot, below.qdot, rtol=3 * eps)


def test_idle_command_holds_the_arm_still(arm, params) -> None:
    q = arm.upper - 0.01  # near the limits, where the null-space term would push hardest
    for method in PAPER_METHODS:
        res = resolve(arm, q, [0.0, 0.0, 0.0], method, params)
        assert np.all(res.qdot == 0.0)
        assert res.demand_flow_after == pytest.approx(params.q_leak)
        tiny = resolve(arm, q, [params.idle_speed * 0.5, 0.0, 0.0], method, params)
        assert np.all(tiny.qdot == 0.0)


def test_near_limit_flags_a_joint_within_ten_percent_of_its_range(arm, params) -> None:
    mid = 0.5 * (arm.lower + arm.upper)
    xdot = np.array([0.0, 0.1, 0.0])
    assert not resolve(arm, mid, xdot, "flow_optimization", params).near_limit
    q = mid.copy()
    q[3] = arm.lower[3] + 0.05 * (arm.upper[3] - arm.lower[3])
    assert resolve(arm, q, xdot, "flow_optimization", params).near_limit


def test_resolver_remembers_the_last_command_and_matches_resolve(arm, params) -> None:
    resolver = Resolver(arm, "anti_saturation_flow_optimization", params)
    for q, xdot in random_states(arm, 20, seed=47):
        res = resolver.step(q, xdot)
        np.testing.assert_array_equal(res.qdot, resolve(arm, q, xdot, resolver.method,
                                                        params).qdot)
        np.testing.assert_array_equal(resolver.previous, res.qdot)
    resolver.method = "pseudo_inverse"
    assert resolver.method == "pseudo_inverse"


def test_params_default_to_the_config(arm) -> None:
    q, xdot = np.radians([0, -30, 0, 60, 0, 0, 0]), np.array([0.0, 0.2, 0.1])
    a = resolve(arm, q, xdot, "flow_optimization")
    b = resolve(arm, q, xdot, "flow_optimization", ResolutionParams.from_config(arm.config))
    np.testing.assert_array_equal(a.qdot, b.qdot)


def test_near_a_singularity_every_method_stays_bounded_and_finite(arm, params) -> None:
    # The arm's singular poses all lie outside its joint limits (sqrt(det(J J^T)) >= 0.049 inside);
    # k_m = 0 isolates the damped inverse from the (clipped) joint-limit push there.
    q_sing = np.array([-0.871104, -1.673621, 0.0, 3.401533, -1.032598, 0.0, -0.093578])
    p = dataclasses.replace(params, k_m=0.0)
    rng = np.random.default_rng(48)
    for method in PAPER_METHODS:
        for _ in range(50):
            q = q_sing + rng.normal(0.0, 1e-4, 7)
            d = rng.normal(size=3)
            res = resolve(arm, q, d / np.linalg.norm(d) * 0.5, method, p)
            assert res.damped
            assert np.all(np.isfinite(res.qdot))
            # |J#| <= 1 / (2 lambda) ~ 10 rad/m: q_s <= 5 rad/s; the flow term adds |k| G q_s.
            assert np.linalg.norm(res.qdot) < 5.0 * (1.0 + 3000.0 * 7e-4) + 1e-6


# ---- bad inputs ----------------------------------------------------------------------------

BAD_Q = [
    [0.0] * 6,
    [0.0] * 8,
    [0.0, 0.0, 0.0, float("nan"), 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, float("inf"), 0.0, 0.0],
    "seven",
    [[0.0] * 7],
    None,
]
BAD_XDOT = [[0.0, 0.0], [0.1, 0.2, 0.3, 0.4], [float("nan"), 0.0, 0.0],
            [0.0, -float("inf"), 0.0], "up", None]


@pytest.mark.parametrize("method", sorted(methods()))
@pytest.mark.parametrize("q", BAD_Q)
def test_bad_q_raises_input_error(arm, method, q) -> None:
    with pytest.raises(InputError, match="q"):
        resolve(arm, q, [0.1, 0.0, 0.0], method)
    with pytest.raises(InputError):
        Resolver(arm, method).step(q, [0.1, 0.0, 0.0])


@pytest.mark.parametrize("method", sorted(methods()))
@pytest.mark.parametrize("xdot", BAD_XDOT)
def test_bad_xdot_raises_input_error(arm, method, xdot) -> None:
    with pytest.raises(InputError, match="xdot"):
        resolve(arm, np.zeros(7), xdot, method)


def test_an_absurdly_large_xdot_is_an_input_error_or_finite_never_nan(arm, params) -> None:
    q = np.radians([0, -30, 0, 60, 0, 0, 0])
    raised = 0
    for method in PAPER_METHODS:
        for xdot in ([1e308, 1e308, 1e308], [-1e308, 1e308, -1e308], [0.0, 1e300, 0.0]):
            try:
                res = resolve(arm, q, xdot, method, params)
            except InputError as err:
                assert "finite" in str(err)
                raised += 1
                continue
            assert np.all(np.isfinite(res.qdot)) and math.isfinite(res.demand_flow_after)
    assert raised > 0


def test_an_unknown_method_names_the_available_ones(arm) -> None:
    with pytest.raises(UnknownMethodError) as err:
        resolve(arm, np.zeros(7), [0.1, 0.0, 0.0], "pseudo_inverze")
    assert "pseudo_inverze" in str(err.value)
    for name in PAPER_METHODS:
        assert name in str(err.value)
    with pytest.raises(UnknownMethodError):
        Resolver(arm, "nope")


def test_outside_the_limits_every_method_still_returns_finite_velocities(arm, params) -> None:
    rng = np.random.default_rng(49)
    for method in PAPER_METHODS:
        for _ in range(100):
            q = rng.uniform(arm.lower - 0.2, arm.upper + 0.2)
            res = resolve(arm, q, rng.normal(size=3), method, params)
            assert np.all(np.isfinite(res.qdot)) and math.isfinite(res.demand_flow_after)
