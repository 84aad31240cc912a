"""Unit conversion constants: everything in code and on the wire is SI (m, rad, s, Pa, m^3/s).

The paper's units (L/min, MPa, cm) appear only in config key names and reports; multiply a value
in such a unit by its constant here to get SI (`q_max_lpm * LPM` is m^3/s), divide to display.
"""

from __future__ import annotations

import math

LPM = 1.0e-3 / 60.0  # one litre per minute in m^3/s
MPA = 1.0e6  # one megapascal in Pa
CM = 1.0e-2  # one centimetre in m
CM2 = 1.0e-4  # one square centimetre in m^2
CM3_PER_DEG = 1.0e-6 * 180.0 / math.pi  # one cm^3/deg in m^3/rad
NS_PER_S = 1_000_000_000  # nanoseconds per second (ROS stamps and the UDP codec count ns)
