"""Real-time factor of the hydraulic plant with the Table 3 PID in the loop (the 40 s experiment).

The experiment of Section 4.2: 10 s holding at the start joints, then 30 s on the eq 36 circle
(12 MPa, Q_max 26.5 L/min, 10 ms control period). The joint reference is the kinematic circle
of `hydroarm_control.kinematic_loop.run_circle` (flow_optimization method), clipped to the joint
limits; every 10 ms the JointPid turns it into valve commands and the plant steps 10 ms
(40 sub-steps of 0.25 ms). Goal: >= 20x real time (40 s simulated in <= 2 s).

Baselines timed in the same run:
- the plant alone (zero commands, no PID): the cost of the PID and the reference lookup;
- the same sub-step kernel run by CPython instead of numba (`integrate(compiled=False)`, its small
  helpers still compiled) over 0.5 s of the same loop, extrapolated: why numba is used.

    python -m bench sim
"""

from __future__ import annotations

import functools
import math
import statistics
import time

import numpy as np

from hydroarm_control.kinematic_loop import run_circle
from hydroarm_control.model import LPM, ArmModel
from hydroarm_control.valve_control import JointPid
from hydroarm_sim import kernel
from hydroarm_sim.plant import HydraulicArmPlant

DT = 0.01
HOLD_S = 10.0
CIRCLE_S = 30.0
REPS = 3
GOAL_RTF = 20.0
METHOD = "flow_optimization"


def _reference(model: ArmModel) -> tuple[np.ndarray, np.ndarray]:
    """(q_ref, qdot_ref) for every 10 ms step of the 40 s experiment, within the limits."""
    circle = run_circle(model, METHOD, duration=CIRCLE_S)
    hold = int(round(HOLD_S / DT))
    q = np.vstack([np.repeat(circle.q[:1], hold, axis=0), circle.q[1:]])
    qdot = np.vstack([np.zeros((hold, model.n)), circle.qdot])
    return np.clip(q, model.lower, model.upper), qdot


def closed_loop(plant: HydraulicArmPlant, pid: JointPid, q_ref: np.ndarray,
                qdot_ref: np.ndarray, steps: int | None = None) -> tuple[float, list[float], list]:
    """Run plant + PID; returns (wall time [s], per-step wall times [s], states)."""
    n = q_ref.shape[0] if steps is None else steps
    state = plant.reset(q_ref[0])
    pid.reset()
    states = []
    per_step = []
    start = time.perf_counter()
    for k in range(n):
        t0 = time.perf_counter()
        u = pid.update(q_ref[k], qdot_ref[k], state.measured.q, state.measured.qdot, DT)
        state = plant.step(u, DT)
        per_step.append(time.perf_counter() - t0)
        states.append(state)
    return time.perf_counter() - start, per_step, states


def plant_only(plant: HydraulicArmPlant, q0: np.ndarray, steps: int) -> float:
    plant.reset(q0)
    zero = np.zeros(plant.n)
    start = time.perf_counter()
    for _ in range(steps):
        plant.step(zero, DT)
    return time.perf_counter() - start


def kernel_call(plant: HydraulicArmPlant, n_sub: int, calls: int = 2000) -> dict[str, float]:
    """Median wall time [us] of one kernel call of n_sub sub-steps at the plant's state, through
    `kernel.integrate` (the structs as plain tuples, what the plant calls) and with the
    NamedTuple structs handed to numba's dispatch directly (the form it avoids)."""
    h = plant.substep
    mass = plant.dynamics.mass_matrix(plant.state.q)
    bias = plant.dynamics.bias(plant.state.q, plant.state.qdot)
    phi, gam = plant._spool(h)  # noqa: SLF001 - the plant's own arguments, as step() passes them
    jp, sp, arrays = plant._jp, plant._sp, plant._arrays  # noqa: SLF001
    u = np.zeros(plant.n)
    forms = {
        "integrate": lambda: kernel.integrate(n_sub, h, jp, sp, mass, bias, u, phi, gam, arrays),
        "namedtuple dispatch": lambda: kernel.named_substeps(n_sub, h, jp, sp, mass, bias, u,
                                                             phi, gam, arrays),
    }
    out = {}
    for name, call in forms.items():
        call()
        samples = []
        for _ in range(calls):
            t0 = time.perf_counter()
            call()
            samples.append(time.perf_counter() - t0)
        out[name] = float(np.median(samples)) * 1e6
    return out


def main() -> int:
    model = ArmModel.from_config()
    plant = HydraulicArmPlant.from_config()
    plant.set_supply(q_max=26.5 * LPM, pressure=12.0e6)
    pid = JointPid.from_config(model=plant.model)
    q_ref, qdot_ref = _reference(model)
    steps = q_ref.shape[0]
    sim_s = steps * DT
    closed_loop(plant, pid, q_ref, qdot_ref, steps=10)  # compile / load the numba cache

    walls, all_steps, states = [], [], []
    for _ in range(REPS):
        wall, per_step, states = closed_loop(plant, pid, q_ref, qdot_ref)
        walls.append(wall)
        all_steps += per_step
    wall = statistics.median(walls)
    rtf = sim_s / wall
    us = np.array(all_steps) * 1e6
    base = statistics.median(plant_only(plant, q_ref[0], steps) for _ in range(REPS))

    interp_steps = 50
    compiled = plant.integrator
    plant.integrator = functools.partial(kernel.integrate, compiled=False)
    interp_wall, _, _ = closed_loop(plant, pid, q_ref, qdot_ref, steps=interp_steps)
    plant.integrator = compiled
    interp_rtf = interp_steps * DT / interp_wall

    circle = slice(int(HOLD_S / DT) + 300, steps)  # after the first 3 s on the circle
    err = np.array([np.linalg.norm(model.tool_position(q_ref[k]) - model.tool_position(s.q))
                    for k, s in enumerate(states)])[circle]
    flow = np.array([s.pump_flow for s in states]) / LPM
    ps = np.array([s.supply_pressure for s in states]) / 1e6

    print(f"40 s experiment ({steps} steps of {DT * 1e3:.0f} ms, {METHOD} reference, "
          f"Q_max 26.5 L/min, 12 MPa), median of {REPS}:")
    print(f"  plant + PID          wall {wall:6.3f} s   real-time factor {rtf:6.1f}x"
          f"   per step median {np.median(us):6.1f} us  p99 {np.percentile(us, 99):6.1f} us")
    print(f"  baseline plant only  wall {base:6.3f} s   real-time factor {sim_s / base:6.1f}x")
    print(f"  baseline CPython kernel ({interp_steps} steps) real-time factor {interp_rtf:6.2f}x"
          f"   -> numba speed-up {rtf / interp_rtf:6.0f}x")
    for n_sub in (0, 40):
        plant.reset(q_ref[0])
        calls = kernel_call(plant, n_sub)
        print(f"  kernel call, {n_sub:2d} sub-steps: integrate {calls['integrate']:6.2f} us, "
              f"NamedTuples through numba's dispatch {calls['namedtuple dispatch']:6.2f} us")
    print(f"  tracking |f(q_ref) - f(q)|: mean {err.mean() * 1e3:5.1f} mm  "
          f"p99 {np.percentile(err, 99) * 1e3:5.1f} mm  max {err.max() * 1e3:5.1f} mm")
    print(f"  pump flow mean {flow[int(HOLD_S / DT):].mean():5.2f} L/min  max {flow.max():5.2f}"
          f"  supply pressure min {ps.min():5.2f} MPa  energy 10-40 s "
          f"{(states[-1].energy - states[int(HOLD_S / DT) - 1].energy) / 1e3:6.1f} kJ")
    ok = rtf >= GOAL_RTF and all(math.isfinite(s.energy) for s in states)
    print(f"  goal >= {GOAL_RTF:.0f}x real time: {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
