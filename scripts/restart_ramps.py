"""Joint accelerations around a restart, a lost target stream or a pause (issue 12 item 6).

    .venv/bin/python scripts/restart_ramps.py                      # every scenario, default method
    .venv/bin/python scripts/restart_ramps.py pause --method anti_saturation_flow_optimization

In-process lock-step (sim plant + the chain cores, no DDS), the arm on the eq 36 circle from
1 s. At 3 s, for `--down` seconds (sim time): `planner` the planner is gone (the plant steps with
null valves, its timeout rule) and a new planner core starts; `target` the target stream stops
and starts again; `pause` the optimizer is paused and resumed. Printed: the peak joint speed and
acceleration over their limits (arm.velocity_limits_deg_s, arm.acceleration_limits_deg_s2) in
the windows before, during, and after, from finite differences of the plant's joint positions.
The multi-process counterpart is test/safety/test_restart_multiprocess.py.
"""

from __future__ import annotations

import argparse

import numpy as np

from hydroarm_control.chain.composed import ChainParameters, ComposedChain, planner_core
from hydroarm_control.chain.target_core import TargetCore, TargetSettings
from hydroarm_control.model import ArmModel, load_config
from hydroarm_control.planning.planner import CircleTarget
from hydroarm_msgs_py.convert import ValveCommand, seconds_to_ns
from hydroarm_sim.config import load_sim_config
from hydroarm_sim.lockstep import LockstepSettings, PlantStepper
from hydroarm_sim.plant import HydraulicArmPlant

T = 0.01
STOP = 3.0
END = 8.0


def run(kind: str, down: float, method: str | None) -> tuple[np.ndarray, np.ndarray]:
    """(t [s], q [rad]) of one run."""
    cfg = load_config()
    model = ArmModel(cfg)
    p = ChainParameters(control_period_s=T, optimal_time_budget_ms=0.0,
                        **({"method": method} if method else {}))
    chain = ComposedChain.build(p, model)
    plant = HydraulicArmPlant(model, load_sim_config(None, model.joint_names))
    plant.set_supply(q_max=cfg.hydraulics.q_max, pressure=cfg.hydraulics.supply_pressure)
    stepper = PlantStepper(plant, model.joint_names,
                           LockstepSettings(seconds_to_ns(T), seconds_to_ns(END)),
                           np.array(cfg.planner.start_joints),
                           pressure_setpoint=plant.pressure_setpoint, q_max=plant.q_max)

    def targets() -> TargetCore:
        return TargetCore(TargetSettings(CircleTarget.from_config(cfg.planner),
                                         seconds_to_ns(1.0), None, cfg.base_frame))

    tc = targets()
    chain.on_schedule(tc.schedule())
    ts, qs = [], []
    back = False
    while not stepper.finished:
        out = stepper.current
        t = out.stamp_ns * 1e-9
        down_now = STOP <= t < STOP + down
        ts.append(t)
        qs.append(np.array(out.joint_state.position))
        if kind == "planner" and down_now:
            chain.on_sample(out.joint_state, out.stamp_ns)  # optimizer, controller see it
            stepper.on_command(ValveCommand.null(out.stamp_ns, model.joint_names))
            continue
        target = None
        if kind == "planner" and not down_now and t >= STOP and not back:
            chain.planner = planner_core(model, p.resolved(cfg))  # a new planner
            chain.on_schedule(tc.schedule())
            back = True
        if kind == "target" and down_now:
            chain.planner.forget_schedule()
        else:
            if kind == "target" and t >= STOP and not back:
                tc = targets()  # target_generator restarted
                chain.on_schedule(tc.schedule())
                back = True
            target = tc.on_tick(out.stamp_ns)
        if kind == "pause" and chain.optimizer.paused != down_now:
            chain.optimizer.pause(down_now)
        step = chain.on_joint_state(out.joint_state, out.stamp_ns, target=target)
        if step is None:
            step = chain.on_wait_timeout(out.stamp_ns)
        valve = step.valve_command if step is not None else None
        stepper.on_command(valve if valve is not None else
                           ValveCommand.null(out.stamp_ns, model.joint_names))
    return np.array(ts), np.array(qs)


def peaks(t: np.ndarray, q: np.ndarray, model: ArmModel, w0: float, w1: float
          ) -> tuple[float, float]:
    v = np.diff(q, axis=0) / np.diff(t)[:, None]
    tv = 0.5 * (t[1:] + t[:-1])
    a = np.diff(v, axis=0) / np.diff(tv)[:, None]
    ta = 0.5 * (tv[1:] + tv[:-1])
    mv, ma = (tv >= w0) & (tv < w1), (ta >= w0) & (ta < w1)
    return (float(np.max(np.abs(v[mv]) / model.velocity_limits)),
            float(np.max(np.abs(a[ma]) / model.acceleration_limits)))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", default=["planner", "target", "pause"])
    parser.add_argument("--down", type=float, default=1.0, help="seconds (sim time) down")
    parser.add_argument("--method", default=None, help="resolution method (default: config)")
    args = parser.parse_args()
    model = ArmModel(load_config())
    print("scenario  window                  peak speed/limit  peak acceleration/limit")
    for kind in args.scenarios:
        t, q = run(kind, args.down, args.method)
        back = STOP + args.down
        for name, w in (("before", (2.0, STOP)), ("down", (STOP, back)),
                        ("first 0.5 s after", (back, back + 0.5)),
                        ("then to the end", (back + 0.5, END))):
            v, a = peaks(t, q, model, *w)
            print(f"{kind:9s} {name:22s} {v:17.2f} {a:24.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
