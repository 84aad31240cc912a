"""What every redundancy-resolution method takes and returns.

A method is a small object with a `name` and `solve(model, q, xdot, params) -> Resolution`
(pink-style composition: methods are built from the reusable pieces in this package, the damped
pseudo-inverse, the null-space projector, the flow gradient of eq 29, the joint-limit gradient of
eq 33 and the flow cap of eqs 20-21). The registry maps the names used everywhere (library, node
parameter, experiments, bags) to methods.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.config import HydroarmConfig, OptimalConfig


@dataclass(frozen=True, kw_only=True)
class ResolutionParams:
    """Gains and limits of eqs 20-34 in SI (defaults come from config/hydroarm.yaml);
    keyword-only."""

    k: float  # eq 30 flow-adaptive gain [rad/m^3] (negative: descend the flow)
    k_m: float  # eq 34 joint-limit avoidance gain [rad^2/s]
    q_f: float  # eq 20 flow threshold [m^3/s]
    q_max: float  # maximum supply flow [m^3/s]
    q_leak: float  # Q_l of eq 17 [m^3/s]
    manipulability_threshold: float  # damped least squares below this sqrt(det(J J^T)) [m^3]
    max_damping: float  # damping lambda at zero manipulability [m]
    idle_speed: float  # |xdot| below this [m/s] commands q_dot = 0
    dt: float  # control period [s], for joint-limit bounds over one step
    optimal: OptimalConfig | None = None  # the optimal method's QP settings (None: the model's)
    near_limit_fraction: float = 0.1  # `near_limit`: a joint within this fraction of its range
    # Issue 11: saturation in the null space after every method (`sns`, `limits`); False gives
    # the paper's equations only ("pure eq 14"). Position limits are kept `limit_margin` [rad]
    # inside Table 1's.
    limit_handling: bool = True
    limit_margin: float = 0.0
    valve_flow_fraction: float = 0.0  # a joint's flow <= this x its valve's (0: no valve limit)

    @classmethod
    def from_config(cls, config: HydroarmConfig) -> ResolutionParams:
        r, h = config.resolution, config.hydraulics
        return cls(
            k=r.k, k_m=r.k_m, q_f=h.q_f, q_max=h.q_max, q_leak=h.q_leak,
            manipulability_threshold=r.manipulability_threshold, max_damping=r.max_damping,
            idle_speed=r.idle_speed, dt=config.planner.control_period, optimal=config.optimal,
            near_limit_fraction=r.near_limit_fraction, limit_handling=r.limit_handling,
            limit_margin=r.limit_margin, valve_flow_fraction=r.valve_flow_fraction,
        )


@dataclass(frozen=True, kw_only=True)
class Resolution:
    """One resolved control step. Flows in m^3/s, velocities in rad/s, times in s.

    Keyword-only. Some fields mean different things per method (docs/resolution.md, "What a
    Resolution says"):

    - `flow_scale` (was `k_n`): pseudo_inverse, flow_optimization: 1 (no eq 20).
      anti_saturation, anti_saturation_flow_optimization: eq 20's k_n = min(1, Q_f / (Q_d -
      Q_l)) as applied, times the flow re-cap of the limit handling. optimal (and preview,
      built the same way): the QP's task scale s, which the flow budget and the joint boxes
      decide together, so it is not eq 20's k_n and equals `scale` and `task_scale`. The wire
      key stays `k_n` (flow_estimate).
    - `demand_flow_before`: the paper's methods: Q_d (eq 17) of the method's own velocity
      (eq 14 or eq 34) before eqs 20-21 and the limits. optimal: Q_d of the pseudo-inverse
      velocity of eq 14 (the QP has no "before"), for reference. Every method's `saturated`
      compares this value with Q_max.
    - `damped`: the paper's methods: the velocity came from damped least squares (sqrt(det(J
      J^T)) below the threshold, `pinv`). optimal: always False; the QP uses J itself, not J+
      (its damped J+ gives `demand_flow_before` only), so it does not say how close the arm
      is to a singularity: `manipulability` does, for every method.
    """

    method: str
    qdot: FloatArray  # joint velocities to command (7,)
    joint_flows: FloatArray  # eq 19 flows of `qdot` (7,)
    demand_flow_before: float  # Q_d (eq 17) before the correction (per method: above)
    demand_flow_after: float  # Q_kn (eq 22) of `qdot`
    flow_scale: float  # eq 20's k_n as applied (1.0 when none); optimal: its s (above)
    scale: float  # endpoint velocity actually achieved / commanded, J qdot = scale * xdot
    saturated: bool  # demand_flow_before exceeded Q_max
    manipulability: float  # sqrt(det(J J^T)) [m^3]
    damped: bool  # damped least squares gave the velocity (optimal: never, above)
    near_limit: bool  # some joint is within the joint-limit term's active zone
    compute_time: float  # wall time of the step [s]
    fallback: bool = False  # the method fell back to another for this step (optimal method)
    # Issue 11, joint limits: `limit_active` says the limits changed this step's q_dot (the
    # method's own q_dot would have broken one); `task_scale` is the share of the (flow-corrected)
    # task kept by saturation in the null space, J q_dot = task_scale flow_scale xdot (optimal:
    # s, as `scale`); `saturated_joints` how many joints were held at a bound; `limit_handling`
    # whether limits were handled at all.
    limit_active: bool = False
    task_scale: float = 1.0
    saturated_joints: int = 0
    limit_handling: bool = False
    task_error: float = 0.0  # |J q_dot - scale xdot| [m/s] the limits forced (braking at the
    # end of the reach, when no velocity within them keeps the direction); 0 otherwise

    @property
    def k_n(self) -> float:
        """Deprecated name of `flow_scale` (for `optimal` it is not eq 20's k_n)."""
        warnings.warn("Resolution.k_n is deprecated: use Resolution.flow_scale (for the optimal "
                      "method it is the QP's task scale, not eq 20's k_n)", DeprecationWarning,
                      stacklevel=2)
        return self.flow_scale
