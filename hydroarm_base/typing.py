"""Array types shared by every layer (one definition instead of one per module)."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

FloatArray: TypeAlias = NDArray[np.float64]
"""A float64 array: joint vectors [rad, rad/s, m^3/s, ...], points [m], Jacobians."""
