"""Cylinder driving model and flows (Section 2.2 and 3.1, eqs 4-11 and 15-19).

Vectorised over the seven joints. Linear cylinders (joints 2, 4, 5, 6) sit on the rotating
guide-bar mechanism of Figure 3; swing cylinders (joints 1, 3, 7) drive their joint directly.

Sign convention (checked in the tests over every joint's whole range): beta_i = q_i + phi_i stays
inside (0, pi) for q_i within its Table 1 limits (joint 2: 42.8..142.8 deg, joint 4: 22.0..142.0,
joint 5: 40.3..120.3, joint 6: 50..130), so sin(beta_i) > 0 and a positive joint velocity
*extends* the cylinder (eq 6). Extension fills the rodless chamber, so eq 19 uses A_i1 for
q_dot_i >= 0 and A_i2 for q_dot_i < 0, exactly as the paper writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hydroarm_base.typing import FloatArray
from hydroarm_control.model.config import HydroarmConfig


@dataclass(frozen=True)
class CylinderGeometry:
    """Table 2 as arrays (SI). For swing joints b = c = phi = 0 and the areas are m^3/rad."""

    linear: NDArray[np.bool_]
    b: FloatArray  # [m]
    c: FloatArray  # [m]
    phi: FloatArray  # [rad]
    area_extend: FloatArray  # A_i1 [m^2] (linear) or displacement [m^3/rad] (swing)
    area_retract: FloatArray  # A_i2
    # Constants of eq 7 precomputed once (the control loop evaluates f_i every step):
    # f_i = bc_i sin(beta_i) / sqrt(b2c2_i - 2bc_i cos(beta_i)) + swing_i.
    _bc: FloatArray = field(init=False, repr=False, compare=False)
    _two_bc: FloatArray = field(init=False, repr=False, compare=False)
    _b2c2: FloatArray = field(init=False, repr=False, compare=False)
    _swing: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lin = self.linear
        bc = np.where(lin, self.b * self.c, 0.0)
        consts = {"_bc": bc, "_two_bc": 2.0 * bc,
                  "_b2c2": np.where(lin, self.b**2 + self.c**2, 1.0),
                  "_swing": np.where(lin, 0.0, 1.0)}
        for name, value in consts.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def from_config(cls, config: HydroarmConfig) -> CylinderGeometry:
        cyl = config.cylinders
        arrays = [
            np.array([c.kind == "linear" for c in cyl]),
            np.array([c.b for c in cyl]),
            np.array([c.c for c in cyl]),
            np.array([c.phi for c in cyl]),
            np.array([c.area_extend for c in cyl]),
            np.array([c.area_retract for c in cyl]),
        ]
        for a in arrays:
            a.setflags(write=False)
        return cls(*arrays)

    def lengths(self, q: FloatArray) -> FloatArray:
        """Eq 4 for linear joints: l_i = sqrt(b^2 + c^2 - 2 b c cos(q_i + phi_i)) [m].

        Swing joints return their swing angle alpha_i = q_i [rad] (eq 8).
        """
        beta = q + self.phi
        l_lin = np.sqrt(self.b**2 + self.c**2 - 2.0 * self.b * self.c * np.cos(beta))
        return np.where(self.linear, l_lin, q)

    def velocity_ratios(self, q: FloatArray) -> FloatArray:
        """f_i(q_i) of eq 11: gamma_i of eq 7 [m/rad] for linear joints, 1 for swing joints."""
        beta = q + self.phi
        length = np.sqrt(self._b2c2 - self._two_bc * np.cos(beta))
        return self._bc * np.sin(beta) / length + self._swing

    def joint_angles(self, lengths: FloatArray) -> FloatArray:
        """Eq 5, the inverse of eq 4: q_i = arccos((b^2 + c^2 - l^2) / (2 b c)) - phi_i."""
        with np.errstate(divide="ignore", invalid="ignore"):
            cos_beta = (self.b**2 + self.c**2 - lengths**2) / (2.0 * self.b * self.c)
            q_lin = np.arccos(np.clip(cos_beta, -1.0, 1.0)) - self.phi
        return np.where(self.linear, q_lin, lengths)

    def velocities(self, q: FloatArray, qdot: FloatArray) -> FloatArray:
        """Eq 10: v_i = f_i(q_i) q_dot_i [m/s linear, rad/s swing]."""
        return self.velocity_ratios(q) * qdot

    def rates(self, q: FloatArray) -> FlowRates:
        """f_i(q_i) and both flow consumption rates of eq 16 at `q`, for any number of q_dot."""
        f = self.velocity_ratios(q)
        af = np.abs(f)
        return FlowRates(ratio=f, extend=af * self.area_extend, retract=af * self.area_retract)

    def flow_consumption_rates(self, q: FloatArray, qdot: FloatArray) -> FloatArray:
        """Eq 16 with the direction-dependent area of eq 19: G_i = f_i(q_i) A_i [m^3/rad].

        A_i = A_i1 when the cylinder extends (q_dot_i >= 0 within the limits), A_i2 otherwise.
        """
        return self.rates(q).gradient(qdot)

    def joint_flows(self, q: FloatArray, qdot: FloatArray) -> FloatArray:
        """Eq 19 (eq 15 by direction): Q_i = G_i |q_dot_i| >= 0 [m^3/s]."""
        return self.rates(q).joint_flows(qdot)


@dataclass(frozen=True)
class FlowRates:
    """f_i(q_i) and both FCRs G_i = |f_i| A_i of eq 16 at one joint position (SI).

    The one home of eq 19: `CylinderGeometry.joint_flows`, the resolution methods (through
    `hydroarm_control.resolution.flow_gradient`) and the analysis all evaluate flows here.
    Arrays broadcast, so `q` may also be a (steps, n) batch.
    """

    ratio: FloatArray  # f_i(q_i) of eq 11 [m/rad linear, 1 swing]
    extend: FloatArray  # |f_i| A_i1 [m^3/rad]
    retract: FloatArray  # |f_i| A_i2 [m^3/rad]

    @classmethod
    def at(cls, cylinders: CylinderGeometry, q: FloatArray) -> FlowRates:
        return cylinders.rates(q)

    def gradient(self, qdot: FloatArray) -> FloatArray:
        """Eq 29 (and eq 16 with eq 19's area): G_i for the direction of `qdot` [m^3/rad].

        A_i1 (rodless) when the cylinder extends, f_i q_dot_i >= 0; A_i2 (rod side) otherwise.
        """
        return np.where(self.ratio * qdot >= 0.0, self.extend, self.retract)

    def joint_flows(self, qdot: FloatArray) -> FloatArray:
        """Eq 19: Q_i = G_i |q_dot_i| >= 0 [m^3/s]."""
        return self.gradient(qdot) * np.abs(qdot)
