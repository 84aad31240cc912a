"""Issue 11 item 1: task-consistent joint-limit handling (saturation in the null space, SNS).

Checked against values computed independently: the braking distance summed step by step, a
linear program for the largest feasible task scale, J q_dot against the commanded xdot, the
paper's own methods with limit handling off, and straight-line teleop integrated q += q_dot dt.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import yaml
from scipy.optimize import linprog

from hydroarm_control.model import ConfigError, default_config_path, load_config
from hydroarm_control.resolution import Resolution, ResolutionParams, Resolver, resolve
from hydroarm_control.resolution.joint_limits import joint_velocity_bounds
from hydroarm_control.resolution.limit_handling import hard_bounds, limit_bounds
from hydroarm_control.resolution.limits import JointLimits, braking_speed
from hydroarm_control.resolution.paper import PAPER_METHODS, task_jacobian
from hydroarm_control.resolution.sns import saturate_in_null_space, within

METHODS = (*PAPER_METHODS, "optimal")
DT = 0.01
# Straight-line teleop from the start pose, each running into a different joint's limit first
# (kinematic loop, anti_saturation_flow_optimization: +z/+y/+x+z joint 5, -z/-y+z joint 2,
# -y joints 2 and 4, +x/-x joints 1 and 5, +x-y joint 1), then on to the end of the reach.
DIRECTIONS = {
    "+z": (0.0, 0.0, 1.0), "-z": (0.0, 0.0, -1.0), "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0), "+x": (1.0, 0.0, 0.0), "-x": (-1.0, 0.0, 0.0),
    "+x+z": (1.0, 0.0, 1.0), "-y+z": (0.0, -1.0, 1.0), "+x-y": (1.0, -1.0, 0.0),
}
SPEED = 0.5  # [m/s], the speed of the reported teleop swerve


@pytest.fixture(scope="module")
def params(arm) -> ResolutionParams:
    shipped = ResolutionParams.from_config(arm.config)
    assert shipped.limit_handling  # the shipped default
    return dataclasses.replace(
        shipped, optimal=dataclasses.replace(shipped.optimal, time_budget=1.0))


@pytest.fixture(scope="module")
def pure(params) -> ResolutionParams:
    return dataclasses.replace(params, limit_handling=False)


def random_states(arm, count: int, seed: int, prev_scale: float = 0.5):
    """(q, xdot, previous): q anywhere inside the limits (also right at them), xdot up to 2 m/s,
    previous velocity within the speed limits or None."""
    rng = np.random.default_rng(seed)
    for i in range(count):
        q = rng.uniform(arm.lower, arm.upper)
        edge = rng.integers(0, 7)
        if i % 3 == 0:  # a joint close to (or on) a limit
            q[edge] = (arm.upper if rng.random() < 0.5 else arm.lower)[edge] \
                - np.sign(rng.random() - 0.5) * rng.uniform(0.0, 0.02)
            q = np.clip(q, arm.lower, arm.upper)
        xdot = rng.normal(size=3)
        xdot *= rng.uniform(0.01, 2.0) / np.linalg.norm(xdot)
        prev = None if i % 4 == 0 else rng.uniform(-1, 1, 7) * prev_scale * arm.velocity_limits
        yield q, xdot, prev


# ---- config ---------------------------------------------------------------------------------

def test_acceleration_limits_come_from_config_in_si(arm) -> None:
    shipped = yaml.safe_load(default_config_path().read_text(encoding="utf-8"))
    deg = shipped["arm"]["acceleration_limits_deg_s2"]
    np.testing.assert_allclose(arm.acceleration_limits, np.radians(deg))
    assert not arm.acceleration_limits.flags.writeable


@pytest.mark.parametrize("bad", [[300] * 6, [300, 300, 300, 0, 300, 300, 300],
                                 [300, -1, 300, 300, 300, 300, 300], "fast"])
def test_a_bad_acceleration_limit_is_a_clear_config_error(tmp_path, bad) -> None:
    data = yaml.safe_load(default_config_path().read_text(encoding="utf-8"))
    data["arm"]["acceleration_limits_deg_s2"] = bad
    path = tmp_path / "hydroarm.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    with pytest.raises(ConfigError, match="acceleration_limits_deg_s2"):
        load_config(path)


# ---- the limits -----------------------------------------------------------------------------

def braking_distance(v: float, a: float, dt: float) -> float:
    """Distance covered braking by a dt per step from v until stopped (summed step by step)."""
    total = 0.0
    while v > 0.0:
        total += v * dt
        v -= a * dt
    return total


def test_braking_speed_stops_within_the_distance_and_tends_to_sqrt_2ad() -> None:
    rng = np.random.default_rng(3)
    for _ in range(2000):
        d, a, dt = rng.uniform(0.0, 1.0), rng.uniform(0.5, 20.0), rng.choice([0.001, 0.01, 0.02])
        v = float(braking_speed(np.array([d]), a, dt)[0])
        assert 0.0 <= v and braking_distance(v, a, dt) <= d + 1e-12
        assert v * dt <= d + 1e-12  # also inside after one step
    # the continuous limit and how close to the exact discrete answer it is
    d, a = 0.3, 5.0
    assert float(braking_speed(np.array([d]), a, 1e-6)[0]) == pytest.approx(math.sqrt(2 * a * d),
                                                                          rel=1e-5)
    v = float(braking_speed(np.array([d]), a, DT)[0])
    assert braking_distance(v * 1.01, a, DT) > d * 0.99  # not far from tight


def test_position_limits_are_braking_consistent(arm, params) -> None:
    """Riding the bound towards a limit, the next step's bound never asks for more than one
    step of deceleration, and braking from any allowed speed stops before the limit."""
    limits = JointLimits.for_model(arm, DT, params.limit_margin, acceleration=None)
    a = arm.acceleration_limits
    upper = arm.upper - params.limit_margin
    rng = np.random.default_rng(4)
    for _ in range(500):
        q = rng.uniform(arm.lower + params.limit_margin, upper)
        v = limits.hard_bounds(q).upper
        nxt = limits.hard_bounds(q + v * DT).upper
        assert np.all(nxt >= v - a * DT - 1e-9)
        for i in range(arm.n):
            assert q[i] + braking_distance(float(v[i]), float(a[i]), DT) <= upper[i] + 1e-9


def test_hard_bounds_hold_still_and_keep_every_joint_inside_over_one_step(arm, params) -> None:
    for q, _, prev in random_states(arm, 1000, seed=5):
        hb = hard_bounds(arm, q, params)
        assert np.all(hb.lower <= 0.0) and np.all(hb.upper >= 0.0)
        one_step = joint_velocity_bounds(arm, q, DT, params.limit_margin)
        assert np.all(hb.lower >= one_step.lower - 1e-12)
        assert np.all(hb.upper <= one_step.upper + 1e-12)
        b = limit_bounds(arm, q, prev, params)
        assert np.all(b.lower <= b.upper)
        if prev is not None:  # the acceleration box, clamped into the hard one
            step = arm.acceleration_limits * DT
            assert np.all(b.upper <= np.maximum(prev + step, hb.lower) + 1e-12)
            assert np.all(b.lower >= np.minimum(prev - step, hb.upper) - 1e-12)


# ---- the SNS algorithm ----------------------------------------------------------------------

def largest_scale(jac, xdot, lo, hi) -> float:
    """max s s.t. J q_dot = s xdot, lo <= q_dot <= hi, 0 <= s <= 1 (HiGHS, independent)."""
    c = np.zeros(8)
    c[-1] = -1.0
    res = linprog(c, A_eq=np.hstack([jac, -xdot[:, None]]), b_eq=np.zeros(3),
                  bounds=[*zip(lo, hi, strict=True), (0.0, 1.0)], method="highs")
    assert res.status == 0
    return float(res.x[-1])


def test_sns_never_claims_more_than_possible_and_keeps_the_full_task_when_it_can(arm) -> None:
    rng = np.random.default_rng(6)
    full = kept = 0
    for _ in range(1500):
        q = rng.uniform(arm.lower + 0.05, arm.upper - 0.05)
        jac = task_jacobian(arm, q)
        xdot = rng.normal(size=3)
        xdot *= rng.uniform(0.05, 2.0) / np.linalg.norm(xdot)
        v = rng.uniform(0.05, 1.0, 7)
        lo, hi = -v * rng.uniform(0, 1, 7), v * rng.uniform(0, 1, 7)
        res = saturate_in_null_space(jac, xdot, np.zeros(7), lo, hi, 0.01, 0.05)
        assert res.feasible
        assert np.all(res.qdot >= lo) and np.all(res.qdot <= hi)
        np.testing.assert_allclose(jac @ res.qdot, res.scale * xdot, atol=1e-9)
        best = largest_scale(jac, xdot, lo, hi)
        assert res.scale <= best + 1e-7
        if best > 1.0 - 1e-9:
            full += 1
            kept += res.scale == 1.0
    assert full > 100 and kept >= 0.97 * full  # the null space absorbs the limits (greedy SNS)


def test_sns_saturates_the_critical_joint_and_the_others_take_over(arm) -> None:
    """Joint 5 held at its bound: the task is still met exactly, by the other joints."""
    q = np.radians([0, -30, 0, 60, -39, 0, 0])
    jac = task_jacobian(arm, q)
    xdot = np.array([0.0, 0.0, 0.5])
    free = np.linalg.pinv(jac) @ xdot
    lo, hi = -arm.velocity_limits.copy(), arm.velocity_limits.copy()
    lo[4] = -0.05  # joint 5 wants to move faster towards its lower limit than allowed
    assert free[4] < lo[4]
    res = saturate_in_null_space(jac, xdot, np.zeros(7), lo, hi, 0.01, 0.05)
    assert res.scale == 1.0 and res.saturated == 1
    assert res.qdot[4] == pytest.approx(lo[4])
    np.testing.assert_allclose(jac @ res.qdot, xdot, atol=1e-12)


# ---- the methods with limit handling --------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
def test_every_method_keeps_the_direction_and_its_bounds_at_random_states(arm, params,
                                                                          method) -> None:
    """J q_dot = s xdot with 0 <= s <= 1 (the direction of xdot, never faster) and q_dot within
    the hard limits, whatever the previous velocity; within the acceleration limits too when the
    command changes smoothly (the previous step's answer to a command 0.005 m/s away), the
    direction given up (task_error > 0, braking) only in a few of those steps."""
    rng = np.random.default_rng(17)
    outside_accel = count = braked = 0
    for i, (q, xdot, prev) in enumerate(random_states(arm, 1500, seed=7)):
        if i % 2:
            nearby = xdot + 0.005 * rng.normal(size=3)  # 0.5 m/s^2 of command change
            prev = resolve(arm, q, nearby, method, params).qdot
        res = resolve(arm, q, xdot, method, params, previous=prev)
        hb = hard_bounds(arm, q, params)
        assert np.all(res.qdot >= hb.lower - 1e-9) and np.all(res.qdot <= hb.upper + 1e-9)
        assert -1e-12 <= res.scale <= 1.0 + 1e-12
        assert 0.0 <= res.task_scale <= 1.0 and res.limit_handling
        achieved = task_jacobian(arm, q) @ res.qdot
        if res.task_error > 0.0:  # braking within the limits, no velocity along xdot left
            braked += i % 2  # counted for the smooth commands only
            assert res.task_error == pytest.approx(
                float(np.linalg.norm(achieved - res.scale * xdot)), rel=1e-6, abs=1e-12)
        elif not res.damped:
            np.testing.assert_allclose(achieved, res.scale * xdot,
                                       atol=1e-8 * max(1.0, float(np.linalg.norm(xdot))))
        if i % 2:
            count += 1
            b = limit_bounds(arm, q, prev, params)
            outside_accel += not (np.all(res.qdot >= b.lower - 1e-9)
                                  and np.all(res.qdot <= b.upper + 1e-9))
    assert outside_accel <= 0.01 * count, outside_accel
    assert braked <= 0.1 * count, braked


@pytest.mark.parametrize("method", PAPER_METHODS)
def test_where_no_limit_is_active_the_paper_methods_are_bit_identical(arm, params, pure,
                                                                      method) -> None:
    same = 0
    for q, xdot, prev in random_states(arm, 1500, seed=8):
        paper = resolve(arm, q, xdot, method, pure, previous=prev)
        held = resolve(arm, q, xdot, method, params, previous=prev)
        b = limit_bounds(arm, q, prev, params)
        inside = within(paper.qdot, b.lower, b.upper)
        assert held.limit_active == (not inside)
        if inside:
            same += 1
            assert np.array_equal(held.qdot, paper.qdot)
            assert held.scale == paper.scale and held.flow_scale == paper.flow_scale
    assert same > 50


def test_resolution_fields_default_to_no_limit_handling() -> None:
    res = Resolution(method="x", qdot=np.zeros(7), joint_flows=np.zeros(7),
                     demand_flow_before=0.0, demand_flow_after=0.0, flow_scale=0.5, scale=0.5,
                     saturated=False, manipulability=1.0, damped=False, near_limit=False,
                     compute_time=0.0)
    assert (res.limit_active, res.task_scale, res.saturated_joints, res.limit_handling) == \
        (False, 1.0, 0, False)


def test_resolution_is_keyword_only_and_k_n_is_a_deprecated_name_of_flow_scale() -> None:
    fields = dict(method="x", qdot=np.zeros(7), joint_flows=np.zeros(7), demand_flow_before=0.0,
                  demand_flow_after=0.0, flow_scale=0.25, scale=0.5, saturated=False,
                  manipulability=1.0, damped=False, near_limit=False, compute_time=0.0)
    with pytest.raises(TypeError):
        Resolution(*fields.values())  # type: ignore[misc]
    res = Resolution(**fields)  # type: ignore[arg-type]
    with pytest.deprecated_call(match="flow_scale"):
        assert res.k_n == 0.25


# ---- the circle (Section 4.2) ---------------------------------------------------------------

def test_the_circle_is_unchanged_where_no_limit_binds_and_pi_stops_at_joint_5(arm, params,
                                                                              pure) -> None:
    from hydroarm_control.kinematic_loop import run_circle
    for method in ("flow_optimization", "anti_saturation_flow_optimization"):
        a = run_circle(arm, method, params=params, duration=15.0)
        b = run_circle(arm, method, params=pure, duration=15.0)
        assert np.array_equal(a.qdot, b.qdot), method  # bit-identical: no limit ever binds
    free = run_circle(arm, "pseudo_inverse", params=pure, duration=15.0)
    held = run_circle(arm, "pseudo_inverse", params=params, duration=15.0)
    assert free.worst_limit_margin < math.radians(-4.0)  # eq 14 drives joint 5 past its limit
    assert held.worst_limit_margin >= params.limit_margin - 1e-9
    assert np.max(np.linalg.norm(held.position - free.position, axis=1)) < 2e-3
    # the acceleration limits hold on the circle (after the first step from rest)
    accel = np.abs(np.diff(held.qdot, axis=0)) / held.dt
    assert np.all(accel <= arm.acceleration_limits * (1 + 1e-9))


# ---- straight-line teleop into the limits, kinematic (perfect tracking) ----------------------

def teleop_segment(arm, method: str, params: ResolutionParams, direction, speed: float,
                   duration: float, clip_like_before: bool = False):
    """q += q_dot dt from the start pose under a constant xdot; returns per-step records."""
    d = np.asarray(direction, dtype=float)
    d /= np.linalg.norm(d)
    resolver = Resolver(arm, method, params)
    q = np.array(arm.config.planner.start_joints)
    x0 = arm.tool_position(q)
    qs, xs, qdots, guard = [q], [x0], [], 0
    for _ in range(int(round(duration / DT))):
        res = resolver.step(q, speed * d)
        qdot = res.qdot
        box = joint_velocity_bounds(arm, q, DT, params.limit_margin)
        if clip_like_before:  # what optimizer_core did before issue 11
            qdot = box.clip(qdot)
        guard += not box.contains(qdot, 1e-9)  # what the optimizer core's guard would catch
        q = q + qdot * DT
        qs.append(q)
        qdots.append(qdot)
        xs.append(arm.tool_position(q))
    return d, np.array(qs), np.array(xs), np.array(qdots), guard


def line_figures(d, xs, speed: float) -> tuple[float, float]:
    rel = xs - xs[0]
    deviation = float(np.max(np.linalg.norm(rel - np.outer(rel @ d, d), axis=1)))
    peak = float(np.max(np.linalg.norm(np.diff(xs, axis=0), axis=1)) / DT)
    return deviation, peak / speed


@pytest.mark.parametrize("method", METHODS)
def test_kinematic_teleop_into_the_limits_stays_on_the_line(arm, params, method) -> None:
    for name, direction in DIRECTIONS.items():
        d, qs, xs, qdots, guard = teleop_segment(arm, method, params, direction, SPEED, 3.5)
        deviation, ratio = line_figures(d, xs, SPEED)
        # first-order integration, and braking at the end of the reach (-z: 13 mm)
        assert deviation < 0.015, (name, deviation)
        assert ratio <= 1.01, (name, ratio)
        assert np.all(qs >= arm.lower + params.limit_margin - 1e-9), name
        assert np.all(qs <= arm.upper - params.limit_margin + 1e-9), name
        assert guard == 0, name
        assert (xs[-1] - xs[0]) @ d > 0.4, name  # it did travel, up to the end of the reach
        accel = np.abs(np.diff(qdots, axis=0)) / DT  # no sudden stop, not even at the reach end
        assert np.all(accel <= arm.acceleration_limits * (1 + 1e-9) + 1e-9), name


def test_clipping_joints_one_by_one_is_what_sent_the_endpoint_sideways(arm, params) -> None:
    """The ablation: the old per-joint clip of the optimizer core, on the eq 14 velocity."""
    pure_pi = dataclasses.replace(params, limit_handling=False)
    d, _, xs, _, _ = teleop_segment(arm, "flow_optimization", pure_pi, DIRECTIONS["+z"], SPEED,
                                    3.5, clip_like_before=True)
    deviation, ratio = line_figures(d, xs, SPEED)
    assert deviation > 0.1 and ratio > 1.5
