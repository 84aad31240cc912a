"""Sensors of the rig (Figure 6): joint encoders, chamber and supply pressure, pump outlet flow.

Each reading is the true value plus optional seeded Gaussian noise, then optionally quantised to
a step; a dead sensor (hydroarm_sim.faults) holds its last reading (`freeze`) or reads 0 (`zero`).
With noise and quantisation off (the default) the readings are the true values, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hydroarm_base.typing import FloatArray
from hydroarm_sim.config import SensorConfig
from hydroarm_sim.faults import Fault


def _frozen(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class SensorReadings:
    """What the controller sees [rad, rad/s, Pa, Pa, m^3/s]."""

    q: FloatArray
    qdot: FloatArray
    chamber_pressures: FloatArray  # (n, 2): [A (rodless), B (rod side)]
    supply_pressure: float
    pump_flow: float


@dataclass
class SensorModel:
    """Noise, quantisation and dead-sensor faults applied to true values (stateful: RNG, holds)."""

    config: SensorConfig
    rng: np.random.Generator = field(init=False)
    dead: list[Fault] = field(default_factory=list)
    last: SensorReadings | None = None

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.rng = np.random.default_rng(self.config.seed)
        self.dead = []
        self.last = None

    def kill(self, fault: Fault) -> None:
        self.dead.append(fault)

    def _measure(self, value: FloatArray, std: float, step: float) -> FloatArray:
        out = value
        if std > 0.0:
            out = out + self.rng.normal(0.0, std, size=value.shape)
        if step > 0.0:
            out = np.round(out / step) * step
        return np.array(out, dtype=np.float64, copy=True)

    def read(self, q: FloatArray, qdot: FloatArray, chambers: FloatArray, supply: float,
             pump_flow: float) -> SensorReadings:
        c = self.config
        mq = self._measure(q, c.noise_position, c.quant_position)
        mv = self._measure(qdot, c.noise_velocity, 0.0)
        mp = self._measure(chambers, c.noise_pressure, c.quant_pressure)
        ms = self._measure(np.array([supply]), c.noise_pressure, c.quant_pressure)
        mf = self._measure(np.array([pump_flow]), c.noise_flow, c.quant_flow)
        arrays = {"position": mq, "velocity": mv, "chamber_pressure": mp,
                  "supply_pressure": ms, "pump_flow": mf}
        last = self.last
        for f in self.dead:
            assert f.sensor is not None
            target = arrays[f.sensor]
            idx = slice(None) if f.joint is None else f.joint
            if f.mode == "zero" or last is None:
                target[idx] = 0.0
            else:
                prev = {"position": last.q, "velocity": last.qdot,
                        "chamber_pressure": last.chamber_pressures,
                        "supply_pressure": np.array([last.supply_pressure]),
                        "pump_flow": np.array([last.pump_flow])}[f.sensor]
                target[idx] = prev[idx]
        reading = SensorReadings(q=_frozen(mq), qdot=_frozen(mv), chamber_pressures=_frozen(mp),
                                 supply_pressure=float(ms[0]), pump_flow=float(mf[0]))
        self.last = reading
        return reading
