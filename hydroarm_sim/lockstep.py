"""Plant-side lock-step logic of sim_plant (ROS-free; docs/lockstep.md explains the design).

The plant owns time. Step k has the stamp t_k = k T (integer nanoseconds, so every node compares
stamps exactly). `PlantStepper` publishes (through its node) /clock, joint_states, hps_state and
chamber_pressures stamped t_k, then waits for the valve command stamped t_k:

- the command for t_k arrives: the plant steps by T with it and the next step's outputs go out;
- a command with another stamp: older is counted as "late_commands" and ignored, newer than t_k
  is rejected ("stamp_future"); neither moves the plant;
- no command within the node's wall-time `step_timeout` (`on_timeout`): the step's outputs are
  re-sent with the same stamp up to `max_resends` times (a message lost while nodes are still
  being discovered; the chain answers a repeat from its caches). Then, if a valve command has
  ever been received, the timeout rule applies: the plant steps with every valve at null (0: a
  closed-centre valve holds its cylinder), counted as "timeouts". Before the first command ever
  the plant does not advance (it is waiting for the chain) and keeps re-sending step 0.

The plant's command input has its own check (issue 12, the safety envelope's last stage, fed
from config/hydroarm.yaml `safety.valve_rate_per_s`): each step moves a valve opening by at most
valve_rate x T from the opening it applied last (null always at once), counted as
"valve_rate_limited" and said once. The chain's valve controller limits its commands to the
same rate, so only a command from elsewhere is ever changed here.

So the trajectory depends only on the commands, never on how long a node took: results are the
same on a loaded machine, and the loop runs as fast as the chain answers. In free-run mode
(`lockstep` false) `tick()` steps on a wall timer with the newest valid command instead, nulled
when it is older than `command_timeout`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from hydroarm_base.counters import Counters
from hydroarm_msgs_py.convert import (
    ChamberPressures,
    HpsState,
    JointSample,
    ValveCommand,
    ns_to_seconds,
)
from hydroarm_sim.errors import SimArgumentError


class PlantStateLike(Protocol):
    """What the stepper reads of `hydroarm_sim.plant.PlantState` (read-only)."""

    @property
    def q(self) -> np.ndarray: ...
    @property
    def qdot(self) -> np.ndarray: ...
    @property
    def chamber_pressures(self) -> np.ndarray: ...
    @property
    def supply_pressure(self) -> float: ...
    @property
    def pump_flow(self) -> float: ...
    @property
    def relief_flow(self) -> float: ...
    @property
    def energy(self) -> float: ...
    @property
    def faults(self) -> tuple[str, ...]: ...


class PlantLike(Protocol):
    """What the stepper needs of `hydroarm_sim.plant.HydraulicArmPlant`."""

    def reset(self, q0: object | None = None) -> PlantStateLike: ...

    def step(self, valve_cmd: object, dt: float) -> PlantStateLike: ...


@dataclass(frozen=True)
class LockstepSettings:
    period_ns: int  # control period T [ns]
    duration_ns: int | None  # finish after the step at this sim time (None: run forever)
    max_resends: int = 2  # re-sends of a step before the timeout rule applies
    command_timeout_ns: int = 50_000_000  # free-run: older commands are nulled
    valve_rate: float | None = None  # [1/s] largest |du|/dt applied (None: no input limit)


@dataclass(frozen=True)
class StepOutputs:
    """What sim_plant publishes for one step (all stamped `stamp_ns`)."""

    stamp_ns: int
    joint_state: JointSample
    hps: HpsState
    chambers: ChamberPressures
    faults: tuple[str, ...]


CommandOutcome = Literal["stepped", "finished", "late", "future", "ignored"]
TimeoutOutcome = Literal["resend", "stepped_null", "finished", "waiting_for_chain"]


def outputs_of(state: PlantStateLike, stamp_ns: int, names: tuple[str, ...],
               pressure_setpoint: float, q_max: float) -> StepOutputs:
    """The published records of a plant state: the sensors' readings where the plant has them
    (`state.measured`), joint torques in `effort`."""
    measured = getattr(state, "measured", None)
    src = measured if measured is not None else state
    torques = getattr(state, "joint_torques", None)
    return StepOutputs(
        stamp_ns,
        JointSample(stamp_ns, names, src.q, src.qdot, torques),
        HpsState(stamp_ns=stamp_ns, supply_pressure=float(src.supply_pressure),
                 pressure_setpoint=float(getattr(state, "pressure_setpoint", pressure_setpoint)),
                 pump_flow=float(src.pump_flow), relief_flow=float(state.relief_flow),
                 energy=float(state.energy), q_max=float(getattr(state, "q_max", q_max))),
        ChamberPressures(stamp_ns, names, src.chamber_pressures),
        tuple(state.faults),
    )


class PlantStepper:
    """Lock-step (and free-run) stepping of a plant, in integer-nanosecond sim time."""

    def __init__(self, plant: PlantLike, names: Sequence[str], settings: LockstepSettings,
                 q0: object | None = None, *, pressure_setpoint: float = 0.0,
                 q_max: float = 0.0) -> None:
        if settings.period_ns <= 0:
            raise SimArgumentError(f"period must be > 0 ns, got {settings.period_ns}")
        self.plant = plant
        self.names = tuple(names)
        self.settings = settings
        self._p_set = pressure_setpoint
        self._q_max = q_max
        self.counters = Counters("steps", "resends", "timeouts", "late_commands", "rejected")
        self.events: list[str] = []
        self.k = 0
        self._resends = 0
        self._chain_seen = False
        self._finished = False
        self._latest: ValveCommand | None = None  # free-run: newest valid command
        self._applied = np.zeros(len(self.names))  # the opening applied in the last step
        self.current = self._outputs(plant.reset(q0))

    # ---- time -----------------------------------------------------------------------------

    @property
    def stamp_ns(self) -> int:
        return self.k * self.settings.period_ns

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def at_end(self) -> bool:
        d = self.settings.duration_ns
        return d is not None and self.stamp_ns >= d

    @property
    def chain_seen(self) -> bool:
        return self._chain_seen

    # ---- lock-step ------------------------------------------------------------------------

    def on_command(self, command: ValveCommand) -> CommandOutcome:
        """A validated valve command (lock-step)."""
        if self._finished:
            return "ignored"
        t = self.stamp_ns
        if command.stamp_ns < t:
            self.counters.inc("late_commands")
            return "late"
        if command.stamp_ns > t:
            self.counters.reject("valve_command", "stamp_future")
            return "future"
        self._chain_seen = True
        if self.at_end:
            self._finished = True
            return "finished"
        self._advance(np.asarray(command.opening))
        return "stepped"

    def on_timeout(self) -> TimeoutOutcome:
        """The wall-time wait for the current step's command expired (module docstring)."""
        if self._finished:
            return "finished"
        if not self._chain_seen:
            self.counters.inc("waiting_for_chain")
            return "waiting_for_chain"
        if self._resends < self.settings.max_resends:
            self._resends += 1
            self.counters.inc("resends")
            return "resend"
        if self.counters.inc("timeouts") == 1:
            self.events.append(
                f"no valve command for t = {ns_to_seconds(self.stamp_ns):.3f} s after "
                f"{self.settings.max_resends} re-sends: stepping with the valves at null "
                "(counted as timeouts on /diagnostics)")
        if self.at_end:
            self._finished = True
            return "finished"
        self._advance(np.zeros(len(self.names)))
        return "stepped_null"

    # ---- free-run -------------------------------------------------------------------------

    def offer(self, command: ValveCommand) -> None:
        """Free-run: remember the newest command (by stamp); one stamped after the current step
        cannot answer any published step and is rejected ("stamp_future")."""
        if command.stamp_ns > self.stamp_ns:
            self.counters.reject("valve_command", "stamp_future")
            return
        if self._latest is None or command.stamp_ns >= self._latest.stamp_ns:
            self._latest = command
            self._chain_seen = True

    def tick(self) -> bool:
        """Free-run: one step with the newest command if fresh, else null. False at the end."""
        if self._finished:
            return False
        if self.at_end:
            self._finished = True
            return False
        u = np.zeros(len(self.names))
        cmd = self._latest
        if cmd is not None and self.stamp_ns - cmd.stamp_ns <= self.settings.command_timeout_ns:
            u = np.asarray(cmd.opening)
        elif self._chain_seen:
            self.counters.inc("stale_commands")
        self._advance(u)
        return True

    # ---- internals ------------------------------------------------------------------------

    def _limited(self, u: np.ndarray) -> np.ndarray:
        rate = self.settings.valve_rate
        u = np.array(u, dtype=float)
        if rate is None or not np.any(u):
            return u
        step = rate * ns_to_seconds(self.settings.period_ns)
        out = np.clip(u, self._applied - step, self._applied + step)
        if not np.array_equal(out, u) and self.counters.inc("valve_rate_limited") == 1:
            self.events.append(
                f"valve command {u.tolist()} at t = {ns_to_seconds(self.stamp_ns):.3f} s moves "
                f"faster than {rate:g} /s (safety.valve_rate_per_s): applied rate-limited "
                "(counted as valve_rate_limited on /diagnostics)")
        return out

    def _advance(self, u: np.ndarray) -> None:
        u = self._limited(u)
        self._applied = u
        state = self.plant.step(u, ns_to_seconds(self.settings.period_ns))
        self.k += 1
        self._resends = 0
        self.counters.inc("steps")
        self.current = self._outputs(state)

    def _outputs(self, state: PlantStateLike) -> StepOutputs:
        return outputs_of(state, self.stamp_ns, self.names, self._p_set, self._q_max)
