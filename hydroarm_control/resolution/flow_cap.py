"""The anti-flow-saturation correction of eqs 20-23.

    k_n   = min(1, Q_f / (Q_d - Q_l))                      eq 20 (Q_d - Q_l = Q_n, eqs 17-18)
    q_k   = k_n q_dot                                       eq 21
    Q_kn  = sum_i Q_i(q_i, q_k) + Q_l = k_n Q_n + Q_l       eqs 22-23

The paper introduces k_n "when Q_d > Q_max". Applying it only above Q_max would make the joint
velocities jump at the threshold (from 1 to Q_f / (Q_max - Q_l) < 1), so hydroarm applies it
whenever Q_n > Q_f: k_n is then continuous in q_dot and equals 1 at Q_n = Q_f. Because every
Q_i is positively homogeneous of degree 1 in q_dot (eq 19; scaling by k_n > 0 keeps each
direction and so each area), Q_kn <= Q_f + Q_l however large Q_d is (eq 23), and J q_k = k_n xdot
keeps the endpoint velocity's direction (eq 24).
"""

from __future__ import annotations

from dataclasses import dataclass

from hydroarm_base.typing import FloatArray


def correction_coefficient(joint_flow_sum: float, q_f: float) -> float:
    """Eq 20 made continuous: k_n = min(1, Q_f / Q_n) with Q_n = Q_d - Q_l [m^3/s]."""
    if joint_flow_sum <= q_f:
        return 1.0
    return q_f / joint_flow_sum


@dataclass(frozen=True)
class FlowCap:
    """Velocities and flows after eqs 20-21."""

    qdot: FloatArray  # q_k of eq 21 [rad/s]
    joint_flows: FloatArray  # Q_i(q_i, q_k) [m^3/s]
    k_n: float  # eq 20 (1.0: no correction)
    demand_before: float  # Q_d of the uncorrected q_dot [m^3/s]
    demand_after: float  # Q_kn of eq 22 [m^3/s]


def cap_flow(qdot: FloatArray, joint_flows: FloatArray, q_f: float, q_leak: float) -> FlowCap:
    """Apply eqs 20-22 to `qdot` whose eq 19 flows are `joint_flows` (both SI)."""
    q_n = float(joint_flows.sum())
    k_n = correction_coefficient(q_n, q_f)
    if k_n < 1.0:
        qdot = qdot * k_n
        joint_flows = joint_flows * k_n  # eq 23: Q_i(q, k_n q_dot) = k_n Q_i(q, q_dot)
    return FlowCap(qdot=qdot, joint_flows=joint_flows, k_n=k_n, demand_before=q_n + q_leak,
                   demand_after=k_n * q_n + q_leak)
