"""What the bridge derives from the target's raw measurements so its topics match `sim_plant`'s.

- `hydraulic_torques`: the joint torque the cylinder exerts, from the measured chamber pressures.
  By virtual work on eq 10 (v_i = f_i(q_i) q_dot_i, f_i of eq 11), a cylinder force
  F_i = A_i1 p_ia - A_i2 p_ib gives tau_i = f_i(q_i) F_i [N m]; for a swing cylinder (f_i = 1, the
  "areas" are the displacement D_i [m^3/rad], eqs 8-9) tau_i = D_i (p_ia - p_ib).
- `EnergyMeter`: E_c = integral of p_s Q_p dt at the pump outlet (eq 38), trapezoidal over the
  target's own sample stamps, so a lost datagram only coarsens the integral (gaps longer than
  `max_gap` are not integrated; a gap is then counted).
"""

from __future__ import annotations

import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_control.bridge.errors import BridgeArgumentError
from hydroarm_control.model.cylinders import CylinderGeometry


def hydraulic_torques(geometry: CylinderGeometry, q: FloatArray,
                      chamber_pressures: FloatArray) -> FloatArray:
    """tau_i = f_i(q_i) (A_i1 p_ia - A_i2 p_ib) [N m]; `chamber_pressures` (n, 2) [Pa]."""
    p = np.asarray(chamber_pressures, dtype=np.float64).reshape(-1, 2)
    force = geometry.area_extend * p[:, 0] - geometry.area_retract * p[:, 1]
    return np.asarray(geometry.velocity_ratios(np.asarray(q, dtype=np.float64)) * force)


class EnergyMeter:
    """Eq 38 from sampled pump-outlet pressure [Pa] and flow [m^3/s] at stamps [ns]."""

    def __init__(self, max_gap: float = 1.0) -> None:
        if not max_gap > 0.0:
            raise BridgeArgumentError(f"max_gap = {max_gap}: expected > 0")
        self._max_gap_ns = int(max_gap * 1e9)
        self._last: tuple[int, float] | None = None
        self.energy = 0.0  # [J]
        self.gaps = 0

    def add(self, stamp_ns: int, pressure: float, flow: float) -> float:
        """Add one sample; returns E_c so far [J]."""
        power = float(pressure) * float(flow)
        if self._last is not None:
            t0, p0 = self._last
            dt = stamp_ns - t0
            if 0 < dt <= self._max_gap_ns:
                self.energy += 0.5 * (p0 + power) * dt * 1e-9
            elif dt != 0:
                self.gaps += 1
        self._last = (stamp_ns, power)
        return self.energy
