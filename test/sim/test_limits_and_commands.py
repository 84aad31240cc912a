"""End stops are never passed; bad commands are clamped or rejected, counted, never NaN."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hydroarm_control.model import InputError
from test.sim.conftest import DT


def test_end_stops_are_never_passed_under_random_full_commands(plant) -> None:
    rng = np.random.default_rng(11)
    lower, upper = plant.model.lower, plant.model.upper
    touched = np.zeros(7, dtype=bool)
    for _ in range(60):  # 60 random full-scale commands held 0.1-1 s: ~33 s
        u = rng.choice([-1.0, 1.0], size=7) * rng.uniform(0.5, 1.0, size=7)
        for _ in range(int(rng.integers(10, 100))):
            s = plant.step(u, DT)
            assert np.all(np.isfinite(s.q)) and np.all(np.isfinite(s.chamber_pressures))
            assert np.all(s.q >= lower) and np.all(s.q <= upper)
            touched |= (s.q == lower) | (s.q == upper)
    assert touched.sum() >= 5  # the commands did drive most joints onto their stops


def test_a_long_step_at_full_command_stops_at_the_limit(plant) -> None:
    s = plant.step(np.ones(7), 5.0)  # saturated at first: joint 2 needs ~4 s
    np.testing.assert_array_equal(s.q, plant.model.upper)
    assert np.all(s.chamber_pressures <= s.supply_pressure + 1.0)


@pytest.mark.parametrize("bad, counter", [
    ([math.nan] * 7, "nonfinite_commands"),
    ([0.0, math.inf, 0.0, -math.inf, 0.0, 0.0, 0.0], "nonfinite_commands"),
    ([5.0, -3.0, 0.0, 0.0, 1.5, 0.0, 0.0], "clamped_commands"),
    ([0.1] * 6, "rejected_commands"),
    ([0.1] * 8, "rejected_commands"),
    ("open", "rejected_commands"),
    (None, "rejected_commands"),
    ([[0.1] * 7], "rejected_commands"),
])
def test_bad_commands_are_counted_and_never_make_the_state_nan(plant, bad, counter) -> None:
    before = getattr(plant, counter)
    for _ in range(20):
        s = plant.step(bad, DT)
    assert getattr(plant, counter) == before + 20
    for value in (s.q, s.qdot, s.chamber_pressures, s.spool_positions, s.valve_flows):
        assert np.all(np.isfinite(value))
    assert np.all(np.abs(s.spool_positions) <= 1.0)
    assert math.isfinite(s.energy) and math.isfinite(s.supply_pressure)


def test_non_finite_entries_close_only_their_valve(plant) -> None:
    cmd = [0.5, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0]
    s = plant.step(cmd, 0.2)
    assert s.spool_positions[0] > 0.4 and s.spool_positions[1] == 0.0


def test_clamped_command_opens_the_valve_fully_not_more(plant) -> None:
    s = plant.step([3.0, 0, 0, 0, 0, 0, 0], 0.2)
    assert 0.99 < s.spool_positions[0] <= 1.0


@pytest.mark.parametrize("dt", [0.0, -0.01, math.nan, math.inf, "0.01", 100.0])
def test_bad_step_length_raises_a_clear_error(plant, dt) -> None:
    with pytest.raises(InputError, match="dt"):
        plant.step(np.zeros(7), dt)


def test_bad_supply_settings_raise_and_keep_the_old_ones(plant) -> None:
    old = (plant.q_max, plant.pressure_setpoint)
    for kwargs in ({"q_max": -1.0}, {"q_max": math.nan}, {"pressure": 0.0},
                   {"pressure": 50e6}):
        with pytest.raises(InputError):
            plant.set_supply(**kwargs)
    assert (plant.q_max, plant.pressure_setpoint) == old


def test_reset_outside_the_limits_or_nan_raises(plant) -> None:
    q = plant.model.upper + 0.1
    with pytest.raises(InputError, match="limits"):
        plant.reset(q)
    with pytest.raises(InputError):
        plant.reset([math.nan] * 7)
