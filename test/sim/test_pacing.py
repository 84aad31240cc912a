"""Real-time pacing of the lock-step plant (hydroarm_sim.pacing), on a simulated wall clock.

The loop below plays sim_plant: each step costs the chain `compute` seconds of wall time, then
the plant waits what the pacer says and publishes. Rates are measured from the (wall, sim)
pairs of that loop, not from the pacer's own arithmetic.
"""

from __future__ import annotations

import numpy as np
import pytest

from hydroarm_sim.pacing import MAX_LAG_S, RealTimePacer

T = 0.01  # [s] the paper's control period


def run(factor: float, steps: int, *, compute: float = 0.003, stalls: dict[int, float] | None
        = None, start_wall: float = 0.0) -> np.ndarray:
    """(wall, sim) at each step's publication; `stalls` adds wall time before step k."""
    pacer = RealTimePacer(factor)
    wall = start_wall
    out = []
    for k in range(steps):
        wall += compute + (stalls or {}).get(k, 0.0)
        wall += pacer.delay(k * T, wall)
        out.append((wall, k * T))
    return np.array(out)


def max_rate(trace: np.ndarray, window: float = 1.0) -> float:
    """The fastest sim-time / wall-time ratio over any `window` of wall time."""
    wall, sim = trace[:, 0], trace[:, 1]
    j = np.searchsorted(wall, wall + window)
    ok = j < len(wall)
    return float(np.max((sim[j[ok]] - sim[ok]) / (wall[j[ok]] - wall[ok])))


@pytest.mark.parametrize("factor", [1.0, 2.5])
def test_a_stall_costs_wall_time_but_never_speeds_sim_time_up(factor: float) -> None:
    # the case: 13 s without the chain; then 20 s of sim time at the asked pace
    trace = run(factor, 3000, stalls={500: 13.0})
    after = trace[501:]
    assert max_rate(after) <= factor * 1.001
    span = (after[-1, 1] - after[0, 1]) / (after[-1, 0] - after[0, 0])
    assert span == pytest.approx(factor, rel=1e-3)  # and not slower either
    before = trace[:500]
    assert max_rate(before) == pytest.approx(factor, rel=1e-3)


def test_a_long_wait_before_the_first_step_does_not_count() -> None:
    trace = run(1.0, 2000, start_wall=13.0)
    assert max_rate(trace) <= 1.001


def test_jitter_within_the_lag_limit_is_caught_up_so_the_schedule_holds() -> None:
    hiccup = 0.5 * MAX_LAG_S
    trace = run(1.0, 1000, stalls={300: hiccup, 600: hiccup})
    wall, sim = trace[:, 0], trace[:, 1]
    # the schedule stays anchored at the first step: wall - sim is the same before and after
    assert (wall[-1] - sim[-1]) == pytest.approx(wall[0] - sim[0], abs=1e-9)


def test_factor_zero_never_waits_and_bad_settings_are_refused() -> None:
    pacer = RealTimePacer(0.0)
    assert all(pacer.delay(k * T, 0.0) == 0.0 for k in range(100))
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError):
            RealTimePacer(bad)
    with pytest.raises(ValueError):
        RealTimePacer(1.0, max_lag_s=0.0)
