"""Hydraulic power station: pressure-compensated, flow-limited pump and a relief valve.

Pump (Figure 6 HPS, Section 4 settings): the compensator delivers the full Q_max while the
supply pressure p_s is below p_set - droop and nothing above p_set, with the smoothed ramp

    Q_pump = Q_max * sigma((p_set - p_s) / droop),
    sigma(z) = [softplus(k z) - softplus(k (z - 1))] / k,  k = 16,

so below Q_max the pump holds p_s within about `droop` of p_set, and when the demand exceeds
Q_max it delivers Q_max and p_s falls until the valve orifices pass just Q_max (Section 1: the
least loaded actuator then takes the flow).

Relief valve: Q_relief = K_r * w * softplus((p_s - p_crack) / w), p_crack = p_set + offset: a
linear characteristic (K_r = full flow / full-open overpressure) smoothed over w.

These numpy functions are the readable reference; hydroarm_sim.kernel compiles the same
formulas (the tests check they agree).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

SHARPNESS = 16.0


def pump_flow(ps: ArrayLike, p_set: float, q_max: float, droop: float) -> NDArray[np.float64]:
    """Q_pump [m^3/s] at supply pressure ps [Pa]."""
    z = (p_set - np.asarray(ps, dtype=float)) / droop
    return q_max * (np.logaddexp(0.0, SHARPNESS * z)
                    - np.logaddexp(0.0, SHARPNESS * (z - 1.0))) / SHARPNESS


def relief_flow(ps: ArrayLike, p_crack: float, gain: float, width: float) -> NDArray[np.float64]:
    """Q_relief [m^3/s] at supply pressure ps [Pa]."""
    return gain * width * np.logaddexp(0.0, (np.asarray(ps, dtype=float) - p_crack) / width)
