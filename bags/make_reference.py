"""Generate the small reference runs in bags/reference/ (offline, no ROS, deterministic).

    .venv/bin/python bags/make_reference.py            # all five runs, about half a minute
    .venv/bin/python bags/make_reference.py --hold 10 --seconds 30   # Section 4's full timing

The Section 4 loop of the node graph, in one process: every 10 ms the eq 36 circle target
(from t = hold, 10 s in the paper; 2 s here to keep the files small), the eq 37 planner on the forward kinematics of the measured joints, the
resolution method (`Resolver`), the joint setpoint integrated over the step, the Table 3 PID with
feed-forward, and the simulated hydraulic plant (`hydroarm_sim.plant`) stepping 10 ms. The topics
are the contract's, stamped with sim time, written with hydroarm's BagWriter (zstd MCAP chunks):
joint_states, joint_setpoint, flow_estimate, hps_state, ee_velocity_cmd, target_point,
valve_command, status and /clock.

These are reference data for tests and README examples, not the main job: the experiments
(`hydroarm-experiments`) run the real node graph over DDS and write their own bags.
Runs: Section 4.2 (Q_max 26.5 L/min) pseudo_inverse and flow_optimization; Section 4.3
(Q_max 17, Q_f 15 L/min) pseudo_inverse, anti_saturation, anti_saturation_flow_optimization.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from hydroarm_control.bags import encode
from hydroarm_control.bags.writer import BagWriter
from hydroarm_control.model import LPM, ArmModel
from hydroarm_control.planning.planner import CircleTarget, PotentialFieldPlanner
from hydroarm_control.resolution import ResolutionParams, Resolver
from hydroarm_control.valve_control import JointPid
from hydroarm_msgs_py import topics as contract
from hydroarm_msgs_py.status import Status
from hydroarm_sim.plant import HydraulicArmPlant

HERE = Path(__file__).resolve().parent
OUT = HERE / "reference"
DT = 0.01
RUNS = (  # (bag name, method, Q_max [L/min], Q_f [L/min])
    ("nosat_pseudo_inverse", "pseudo_inverse", 26.5, 25.0),
    ("nosat_flow_optimization", "flow_optimization", 26.5, 25.0),
    ("sat_pseudo_inverse", "pseudo_inverse", 17.0, 15.0),
    ("sat_anti_saturation", "anti_saturation", 17.0, 15.0),
    ("sat_anti_saturation_flow_optimization", "anti_saturation_flow_optimization", 17.0, 15.0),
)


def _v(x: float | bool | str) -> str:
    return encode.value_text(x)


def run_one(model: ArmModel, name: str, method: str, q_max_lpm: float, q_f_lpm: float,
            hold: float, seconds: float, out: Path) -> Path:
    cfg = model.config
    params = replace(ResolutionParams.from_config(cfg), q_max=q_max_lpm * LPM, q_f=q_f_lpm * LPM)
    resolver = Resolver(model, method, params)
    circle = CircleTarget.from_config(cfg.planner)
    planner = PotentialFieldPlanner.from_config(cfg.planner)
    plant = HydraulicArmPlant.from_config()
    plant.set_supply(q_max=q_max_lpm * LPM, pressure=12e6)
    pid = JointPid.from_config(model=plant.model)
    q0 = np.array(cfg.planner.start_joints)
    state = plant.reset(q0)
    pid.reset()
    q_set = q0.copy()
    names = model.joint_names
    p = contract.DEFAULT_PREFIX
    start = hold
    end = start + seconds
    info = {"method": method, "q_max_lpm": q_max_lpm, "q_f_lpm": q_f_lpm,
            "supply_pressure_mpa": 12.0, "window": [start, end],
            # The simulated arm has a 12.7 Hz joint 2 ripple (see config/experiments): Figure 14's
            # direction error needs velocities and reference tangents filtered over 0.3 s.
            "direction_filter_s": 0.3, "generator": "bags/make_reference.py",
            "note": "offline reference run (plant + PID + resolution in one process)"}
    path = out / name
    if path.exists():
        shutil.rmtree(path)
    with BagWriter(path, run_info=info) as w:
        ch = {t.name: w.add_topic(t.resolve(p), t.msg_type) for t in (
            contract.JOINT_STATES, contract.JOINT_SETPOINT, contract.FLOW_ESTIMATE,
            contract.HPS_STATE, contract.EE_VELOCITY_CMD, contract.TARGET_POINT,
            contract.VALVE_COMMAND, contract.STATUS, contract.CLOCK)}
        steps = int(round(end / DT)) + 1
        for k in range(steps):
            t = k * DT
            ns = int(round(t * 1e9))
            meas = state.measured
            w.write(ch["/clock"], ns, encode.clock(ns))
            w.write(ch["joint_states"], ns, encode.joint_state(
                ns, names, meas.q, meas.qdot, state.joint_torques, "base_link"))
            w.write(ch["hps_state"], ns, encode.diagnostic_array(ns, [(0, "hps", "", "", [
                ("supply_pressure", _v(meas.supply_pressure)),
                ("pressure_setpoint", _v(state.pressure_setpoint)),
                ("pump_flow", _v(meas.pump_flow)), ("relief_flow", _v(state.relief_flow)),
                ("energy", _v(state.energy)), ("q_max", _v(state.q_max))])]))
            x = model.tool_position(meas.q)
            active = start <= t < end
            target = circle.point(t - start) if active else x
            xdot = planner.velocity(target, x) if active else np.zeros(3)
            res = resolver.step(meas.q, xdot)
            q_set = q_set + res.qdot * DT
            w.write(ch["target_point"], ns, encode.point_stamped(ns, target))
            w.write(ch["ee_velocity_cmd"], ns, encode.twist_stamped(ns, xdot))
            w.write(ch["joint_setpoint"], ns, encode.joint_state(ns, names, q_set, res.qdot))
            flows = [(f"joint_flow/{j}", _v(f)) for j, f in zip(names, res.joint_flows)]
            w.write(ch["flow_estimate"], ns, encode.diagnostic_array(ns, [(
                1 if res.saturated else 0, "flow_optimizer", "", "", [
                    ("method", method), ("demand_flow_before", _v(res.demand_flow_before)),
                    ("demand_flow_after", _v(res.demand_flow_after)), ("q_f", _v(params.q_f)),
                    ("q_max", _v(params.q_max)), ("q_leak", _v(params.q_leak)),
                    ("k_n", _v(res.k_n)), ("scale", _v(res.scale)),
                    ("saturated", _v(res.saturated)), ("compute_time", _v(res.compute_time)),
                    ("manipulability", _v(res.manipulability)), ("fallback", _v(res.fallback)),
                    *flows])]))
            code = Status.FLOW_SATURATED if res.saturated else Status.OK
            w.write(ch["status"], ns, encode.int8(int(code)))
            u = pid.update(q_set, res.qdot, meas.q, meas.qdot, DT)
            w.write(ch["valve_command"], ns, encode.joint_state(ns, names, (), (), u))
            state = plant.step(u, DT)
            if not all(math.isfinite(v) for v in state.q):
                raise RuntimeError(f"{name}: the simulation diverged at t = {t:.2f} s")
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hold", type=float, default=2.0,
                        help="seconds at the start joints before the algorithm (paper: 10)")
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="seconds of the algorithm on the circle (paper: 30)")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--only", nargs="*", help="bag names to make (default: all)")
    args = parser.parse_args(argv)
    model = ArmModel.from_config()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, method, q_max, q_f in RUNS:
        if args.only and name not in args.only:
            continue
        t0 = time.perf_counter()
        path = run_one(model, name, method, q_max, q_f, args.hold, args.seconds, args.out)
        size = sum(f.stat().st_size for f in path.iterdir()) / 1e6
        print(f"{path}: {size:.2f} MB in {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
