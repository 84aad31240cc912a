"""Plant-side lock-step stepping (hydroarm_sim.lockstep) and the eq 36 target core."""

from __future__ import annotations

import numpy as np

from hydroarm_control.chain.target_core import TargetCore, TargetSettings
from hydroarm_control.planning.planner import CircleTarget
from hydroarm_msgs_py.convert import ValveCommand
from hydroarm_sim.lockstep import LockstepSettings, PlantStepper
from test.nodes.reference import eq36

MS = 1_000_000
T = 10 * MS
NAMES = tuple(f"joint{i}" for i in range(1, 8))


class FakeState:
    def __init__(self, t: float, q: np.ndarray) -> None:
        self.t = t
        self.q = q
        self.qdot = np.zeros(7)
        self.chamber_pressures = np.full((7, 2), 6e6)
        self.supply_pressure = 12e6
        self.pump_flow = 1e-4
        self.relief_flow = 0.0
        self.energy = 10.0 * t
        self.faults: tuple[str, ...] = ()


class FakePlant:
    """q integrates the valve command: q += u dt (enough to see which command was applied)."""

    def __init__(self) -> None:
        self.commands: list[np.ndarray] = []
        self.t = 0.0

    def reset(self, q0=None):
        self.q = np.zeros(7) if q0 is None else np.array(q0, dtype=float)
        self.t = 0.0
        return FakeState(0.0, self.q.copy())

    def step(self, u, dt):
        self.commands.append(np.array(u))
        self.q = self.q + np.asarray(u) * dt
        self.t += dt
        return FakeState(self.t, self.q.copy())


def _stepper(duration_ns: int | None = None, resends: int = 2) -> tuple[PlantStepper, FakePlant]:
    plant = FakePlant()
    s = PlantStepper(plant, NAMES, LockstepSettings(T, duration_ns, max_resends=resends),
                     np.zeros(7), pressure_setpoint=12e6, q_max=4e-4)
    return s, plant


def _cmd(t: int, u: float = 0.5) -> ValveCommand:
    return ValveCommand(t, NAMES, np.full(7, u))


def test_the_plant_steps_only_on_the_command_of_the_current_stamp() -> None:
    s, plant = _stepper()
    assert s.current.stamp_ns == 0 and s.current.joint_state.stamp_ns == 0
    assert s.on_command(_cmd(T)) == "future" and not plant.commands
    assert s.on_command(_cmd(0, 0.5)) == "stepped"
    assert s.stamp_ns == T and s.current.hps.stamp_ns == T
    np.testing.assert_allclose(s.current.joint_state.position, np.full(7, 0.005))
    assert s.on_command(_cmd(0)) == "late"  # a duplicate of the applied command
    assert len(plant.commands) == 1
    assert s.counters["late_commands"] == 1 and s.counters["rejected"] == 1


def test_step_stamps_are_exact_multiples_of_the_period() -> None:
    s, _ = _stepper()
    for k in range(1000):
        assert s.stamp_ns == k * T
        s.on_command(_cmd(s.stamp_ns, 0.0))
    assert s.current.chambers.stamp_ns == 1000 * T


def test_before_the_first_command_the_plant_waits_for_the_chain() -> None:
    s, plant = _stepper()
    for _ in range(10):
        assert s.on_timeout() == "waiting_for_chain"
    assert s.stamp_ns == 0 and not plant.commands


def test_timeouts_resend_then_step_with_null_valves() -> None:
    s, plant = _stepper(resends=2)
    s.on_command(_cmd(0, 1.0))
    assert s.on_timeout() == "resend"
    assert s.on_timeout() == "resend"
    assert s.stamp_ns == T  # re-sends do not advance
    assert s.on_timeout() == "stepped_null"
    np.testing.assert_array_equal(plant.commands[-1], np.zeros(7))
    assert s.stamp_ns == 2 * T and s.counters["timeouts"] == 1 and len(s.events) == 1
    assert s.on_timeout() == "resend"  # a new step gets its re-sends again


def test_the_stepper_finishes_at_the_duration() -> None:
    s, plant = _stepper(duration_ns=3 * T)
    for _ in range(3):
        assert s.on_command(_cmd(s.stamp_ns)) == "stepped"
    assert s.at_end and s.stamp_ns == 3 * T
    assert s.on_command(_cmd(3 * T)) == "finished" and s.finished
    assert len(plant.commands) == 3
    assert s.on_command(_cmd(3 * T)) == "ignored"


def test_free_run_uses_the_newest_fresh_command_and_nulls_old_ones() -> None:
    s, plant = _stepper()
    s.offer(_cmd(0, 0.5))
    s.offer(_cmd(0, 0.2))  # same stamp: the newest wins
    assert s.tick()
    np.testing.assert_array_equal(plant.commands[-1], np.full(7, 0.2))
    for _ in range(10):  # 100 ms later the 0 ms command is older than 50 ms
        s.tick()
    np.testing.assert_array_equal(plant.commands[-1], np.zeros(7))
    assert s.counters["stale_commands"] > 0
    s.offer(_cmd(s.stamp_ns + T, 0.9))  # from the future: refused, never applied
    s.tick()
    np.testing.assert_array_equal(plant.commands[-1], np.zeros(7))
    assert s.counters["rejected/valve_command/stamp_future"] == 1


def test_outputs_carry_the_plant_state() -> None:
    s, _ = _stepper()
    out = s.current
    assert out.hps.supply_pressure == 12e6 and out.hps.pressure_setpoint == 12e6
    assert out.hps.q_max == 4e-4
    np.testing.assert_array_equal(out.chambers.pressures, np.full((7, 2), 6e6))


def test_the_target_core_samples_eq36_at_the_clock_stamps_inside_its_window() -> None:
    circle = CircleTarget((0.0, 1.4, 1.4), 0.4, 1.27)
    core = TargetCore(TargetSettings(circle, 10_000 * MS, 30_000 * MS))
    assert core.on_tick(9_990 * MS) is None  # before the window: nothing
    for k in range(0, 3001, 37):
        t = 10_000 * MS + k * T
        p = core.on_tick(t)
        assert p is not None and p.stamp_ns == t
        np.testing.assert_allclose(p.position, eq36((0.0, 1.4, 1.4), 0.4, 1.27, k * 0.01),
                                   atol=1e-12)
    last = core.on_tick(40_000 * MS)
    assert last is not None  # the window's last stamp is included
    again = core.on_tick(40_000 * MS)  # a re-sent clock tick: the same point once more
    assert again is not None and again.stamp_ns == last.stamp_ns
    np.testing.assert_array_equal(again.position, last.position)
    assert core.on_tick(39_990 * MS) is None  # an older tick: nothing
    assert core.on_tick(40_010 * MS) is None and core.finished(40_010 * MS)
    sched = core.schedule()
    assert (sched.start_ns, sched.end_ns) == (10_000 * MS, 40_000 * MS)
    assert TargetCore(TargetSettings(circle, 0, None)).schedule().end_ns is None
    core.rewind()
    assert core.on_tick(10_000 * MS) is not None
