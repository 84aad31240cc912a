"""Time one full control step of each paper method against a plain-numpy DH reference.

A "step" is what the flow_optimizer does every 10 ms: `Resolver.step(q, xdot)`, i.e. input
validation, the Pinocchio Jacobian (eq 13), the method (eqs 14-34) and the eq 19 flows / eq 17
demand it reports. The baseline, timed in the same run on the same states, is the textbook
numpy version of the pseudo-inverse step: FK and Jacobian from the DH products of eqs 1-3 (the
Jacobian column i is z_{i-1} x (p_7 - p_{i-1})), numpy.linalg.pinv, and the eq 19 flows. The
paper reports 3 ms per step (Intel Core i7, 2.6 GHz, Simulink). Goal: median <= 50 us per method.

    python -m bench resolution
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import numpy as np

from hydroarm_control.model import ArmModel
from hydroarm_control.resolution import ResolutionParams, Resolver, get_method
from hydroarm_control.resolution.flow_gradient import FlowRates
from hydroarm_control.resolution.joint_limits import limit_gradient, near_limit
from hydroarm_control.resolution.paper import PAPER_METHODS, task_jacobian
from hydroarm_control.resolution.pinv import damped_pseudo_inverse, project_null

STATES = 10_000
GOAL_US = 50.0
PAPER_STEP_US = 3000.0


class NumpyDhReference:
    """The straightforward numpy pseudo-inverse step (eqs 1-3, 13, 14, 19) for comparison."""

    def __init__(self, model: ArmModel) -> None:
        cfg = model.config
        self.offset = np.array([j.theta_offset for j in cfg.joints])
        self.d = np.array([j.d for j in cfg.joints])
        self.a = np.array([j.a for j in cfg.joints])
        self.alpha = np.array([j.alpha for j in cfg.joints])
        self.cyl = model.cylinders

    def fk_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.eye(4)
        origins = [t[:3, 3].copy()]
        axes = [t[:3, 2].copy()]
        for th, d, a, al in zip(q + self.offset, self.d, self.a, self.alpha, strict=True):
            ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(al), math.sin(al)
            t = t @ np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                              [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]])
            origins.append(t[:3, 3].copy())
            axes.append(t[:3, 2].copy())
        p = t[:3, 3]
        jac = np.stack([np.cross(axes[i], p - origins[i]) for i in range(7)], axis=1)
        return p, jac

    def step(self, q: np.ndarray, xdot: np.ndarray) -> tuple[np.ndarray, float]:
        _, jac = self.fk_jacobian(q)
        qdot = np.linalg.pinv(jac) @ xdot
        f = self.cyl.velocity_ratios(q)
        area = np.where(qdot >= 0.0, self.cyl.area_extend, self.cyl.area_retract)
        flows = np.abs(f) * area * np.abs(qdot)
        return qdot, float(flows.sum())


def random_states(model: ArmModel, n: int, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q = rng.uniform(model.lower, model.upper, size=(n, model.n))
    d = rng.normal(size=(n, 3))
    xdot = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(0.05, 1.0, (n, 1))
    return q, xdot


def time_calls(fn: Callable[[np.ndarray, np.ndarray], object], qs: np.ndarray,
               xs: np.ndarray) -> np.ndarray:
    """Per-call wall times [us] of fn over all states (after a short warm-up)."""
    for i in range(min(200, len(qs))):
        fn(qs[i], xs[i])
    out = np.empty(len(qs))
    clock = time.perf_counter_ns
    for i in range(len(qs)):
        q, x = qs[i], xs[i]
        t0 = clock()
        fn(q, x)
        out[i] = clock() - t0
    return out * 1e-3


def stats(us: np.ndarray) -> tuple[float, float]:
    return float(np.median(us)), float(np.percentile(us, 99))


def check_against_reference(model: ArmModel, ref: NumpyDhReference, qs: np.ndarray,
                            xs: np.ndarray) -> float:
    """Largest |q_dot| difference between `pseudo_inverse` (pure eq 14, no limit handling) and
    the numpy reference [rad/s]."""
    pure = dataclasses.replace(ResolutionParams.from_config(model.config), limit_handling=False)
    resolver = Resolver(model, "pseudo_inverse", pure)
    worst = 0.0
    for i in range(0, len(qs), 10):
        a = resolver.step(qs[i], xs[i]).qdot
        b, _ = ref.step(qs[i], xs[i])
        worst = max(worst, float(np.max(np.abs(a - b))))
    return worst


def breakdown(model: ArmModel, qs: np.ndarray, xs: np.ndarray) -> list[tuple[str, float]]:
    """Median cost of the pieces of one flow_optimization step [us] (where the time goes)."""
    p = ResolutionParams.from_config(model.config)
    q0, x0 = qs[0], xs[0]
    jac = task_jacobian(model, q0)
    inv = damped_pseudo_inverse(jac, p.manipulability_threshold, p.max_damping)
    rates = FlowRates.at(model.cylinders, q0)
    qs0 = inv.matrix @ x0
    pieces: list[tuple[str, Callable[[np.ndarray, np.ndarray], object]]] = [
        ("Jacobian (Pinocchio, eq 13)", lambda q, x: task_jacobian(model, q)),
        ("damped J+ (closed-form 3x3)", lambda q, x: damped_pseudo_inverse(
            jac, p.manipulability_threshold, p.max_damping)),
        ("f_i and G_i (eqs 7, 16)", lambda q, x: FlowRates.at(model.cylinders, q)),
        ("grad M (eq 33)", lambda q, x: limit_gradient(q, model.lower, model.upper)),
        ("N v (eq 25)", lambda q, x: project_null(jac, inv.matrix, qs0)),
        ("flows (eq 19)", lambda q, x: rates.joint_flows(qs0)),
        ("near_limit", lambda q, x: near_limit(q, model.lower, model.upper, 0.1)),
    ]
    n = min(2000, len(qs))
    return [(name, stats(time_calls(fn, qs[:n], xs[:n]))[0]) for name, fn in pieces]


def main() -> int:
    model = ArmModel.from_config()
    ref = NumpyDhReference(model)
    qs, xs = random_states(model, STATES)
    print(f"{STATES} random states inside the joint limits, |xdot| 0.05..1 m/s; "
          f"one step = Resolver.step (validation, Jacobian, method, flows)")
    worst = check_against_reference(model, ref, qs, xs)
    print(f"pseudo_inverse vs numpy DH reference: max |q_dot difference| = {worst:.2e} rad/s")
    if not worst < 1e-9:
        print("ERROR: pseudo_inverse disagrees with the numpy reference")
        return 1

    rows: list[tuple[str, float, float]] = []
    ref_med, ref_p99 = stats(time_calls(ref.step, qs, xs))
    shipped = ResolutionParams.from_config(model.config)
    pure = dataclasses.replace(shipped, limit_handling=False)
    for name in PAPER_METHODS:
        resolver = Resolver(model, name, pure)
        med, p99 = stats(time_calls(resolver.step, qs, xs))
        rows.append((name, med, p99))
    # With the joint-limit handling of issue 11 (the shipped default): the bounds every step,
    # saturation in the null space where the method's q_dot breaks one. Independent random
    # states, so no previous velocity (an acceleration limit between unrelated states would make
    # every step an SNS step); `limited` says how many steps the limits changed.
    for name in PAPER_METHODS:
        method = get_method(name)
        med, p99 = stats(time_calls(
            lambda q, x, m=method: m.solve(model, q, x, shipped, None), qs, xs))
        limited = sum(method.solve(model, q, x, shipped, None).limit_active
                      for q, x in zip(qs[::10], xs[::10], strict=True))
        rows.append((f"{name} + limits ({100 * limited / len(qs[::10]):.0f} % limited)", med,
                     p99))
    rows.append(("numpy DH reference (pinv step)", ref_med, ref_p99))

    width = max(len(r[0]) for r in rows)
    print(f"{'':{width}}  {'median us':>9}  {'p99 us':>8}  {'vs numpy':>8}  {'vs paper':>8}  goal")
    for name, med, p99 in rows:
        goal = "" if name.startswith("numpy") else (
            f"<= {GOAL_US:g} us {'met' if med <= GOAL_US else 'MISSED'}")
        print(f"{name:{width}}  {med:9.1f}  {p99:8.1f}  {ref_med / med:7.1f}x  "
              f"{PAPER_STEP_US / med:7.0f}x  {goal}")
    print(f"{'paper (Section 4.3, i7 2.6 GHz)':{width}}  {PAPER_STEP_US:9.0f}")
    print("where a flow_optimization step goes (median us):")
    for name, med in breakdown(model, qs, xs):
        print(f"  {name:30s} {med:6.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
