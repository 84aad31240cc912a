"""Shared set-up of the `preview` tests (test_preview.py, test_preview_qp.py)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hydroarm_control.model import ArmModel
from hydroarm_control.planning.planner import CircleTarget, PotentialFieldPlanner
from hydroarm_control.resolution.preview import Preview, path_points


def with_preview(arm: ArmModel, **changes: object) -> ArmModel:
    """The arm with its config's `preview:` section changed."""
    base = arm.config.preview
    assert base is not None
    return ArmModel(dataclasses.replace(arm.config, preview=dataclasses.replace(base, **changes)))


def path_ahead(arm: ArmModel, t: float, x: np.ndarray, horizon: float) -> Preview:
    """The eq 37 endpoint path ahead on the config's circle from endpoint x at time t."""
    dt = arm.config.planner.control_period
    circle = CircleTarget.from_config(arm.config.planner)
    planner = PotentialFieldPlanner.from_config(arm.config.planner)
    times = dt * np.arange(1, int(math.ceil(horizon / dt - 1e-9)) + 1)
    return Preview(times=times, positions=planner.predict(
        path_points(circle, t + times - dt), x, dt))
