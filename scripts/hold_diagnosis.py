"""The measurements behind docs/stability.md: which loop rings at the top of the reach, and why.

    .venv/bin/python scripts/hold_diagnosis.py              # isolation + critical gains (~3 min)
    .venv/bin/python scripts/hold_diagnosis.py --poses 8    # fewer random poses

Plant + PID only (no resolution): the plant starts at rest at a pose (chamber pressures
balancing gravity), the PID holds a setpoint that is the pose plus a kick, 10 ms steps, the
shipped config. The schedule is switched off in every run here (this measures the plant the
schedule was designed for), except where a line says "schedule on".

1. Isolation at the pose teleop +z ended in before the null-space limit handling (joint 2
   0.9 deg from its upper limit, the arm stretched): all loops; only joint 2's; only joint 4's
   / 5's; end stops moved 10 deg out; the I term; chamber pressures; small vs large kicks.
2. Critical P scale of joint 2 (bisection over a factor on P, I and D of joint 2 alone) from
   +-0.1 deg (small signal) and +-2 deg kicks (large signal), at the start pose, at poses
   towards the top of the reach and at seeded random poses; compared with the index of
   hydroarm_control.valve_control.schedule (V_B / M_22) and with f^2 / sqrt(M_22).
3. The other joints: at twice their gains (joint 2 scheduled), do +-1 deg kicks still settle at
   the start pose, the top of the reach, stretched and folded poses?
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace

import numpy as np

from hydroarm_control.model import load_config
from hydroarm_control.valve_control import JointPid, PidParams
from hydroarm_sim import kernel as K
from hydroarm_sim.plant import HydraulicArmPlant

DT = 0.01
TOP = [0.0, 39.14, 0.0, 7.07, -39.63, 0.0, 0.0]  # teleop +z 0.5 m/s, 3 s, before SNS [deg]
START = [0.0, -30.0, 0.0, 60.0, 0.0, 0.0, 0.0]


def make_pid(plant: HydraulicArmPlant, scale2: float = 1.0, schedule: bool = False) -> JointPid:
    cfg = load_config()
    pc = cfg.pid if schedule else replace(cfg.pid, gains=tuple(
        replace(g, schedule_floor=0.0) for g in cfg.pid.gains))
    params = PidParams.from_config(pc)
    sc = np.ones(7)
    sc[1] = scale2
    params = replace(params, kp=params.kp * sc, ki=params.ki * sc, kd=params.kd * sc)
    return JointPid(params, plant.model)


def hold(plant: HydraulicArmPlant, pid: JointPid, q_deg: list[float], kick_deg: list[float],
         seconds: float = 5.0, active: np.ndarray | None = None) -> dict[str, np.ndarray]:
    q0 = np.radians(q_deg)
    st = plant.reset(q0)
    q_set = q0 + np.radians(kick_deg)
    rec: dict[str, list[np.ndarray]] = {"x": [], "q": [], "i": [], "p": []}
    for _ in range(round(seconds / DT)):
        u = pid.update(q_set, np.zeros(7), st.q, st.qdot, DT)
        if active is not None:
            u = np.where(active, u, 0.0)
        assert pid.last is not None
        rec["x"].append(plant.model.tool_position(st.q))
        rec["q"].append(np.array(st.q))
        rec["i"].append(np.array(pid.last.i))
        rec["p"].append(np.array(st.chamber_pressures))
        st = plant.step(u, DT)
    return {k: np.array(v) for k, v in rec.items()}


def late(r: dict[str, np.ndarray], key: str = "x") -> np.ndarray:
    return r[key][round(2.0 / DT):]


def ee_ptp_mm(r: dict[str, np.ndarray]) -> float:
    return float(np.linalg.norm(np.ptp(late(r), axis=0)) * 1e3)


def frequency(r: dict[str, np.ndarray], j: int = 1) -> float:
    y = late(r, "q")[:, j] - late(r, "q")[:, j].mean()
    f = np.fft.rfftfreq(len(y), DT)
    return float(f[1 + int(np.argmax(np.abs(np.fft.rfft(y))[1:]))])


def rings(plant: HydraulicArmPlant, q_deg: list[float], scale2: float, kicks: tuple[float, ...]
          ) -> bool:
    """Joint 2 still oscillates 3-5 s after any of the kicks (high-passed p-p > 0.01 deg)."""
    for kick in kicks:
        r = hold(plant, make_pid(plant, scale2), q_deg, [0.0, kick, 0, 0, 0, 0, 0])
        q2 = r["q"][:, 1]
        w = 20
        hp = q2[w:] - np.convolve(q2, np.ones(w) / w, mode="valid")[:-1]
        if np.ptp(hp[280:]) > math.radians(0.01):
            return True
    return False


def critical_scale(plant: HydraulicArmPlant, q_deg: list[float], kicks: tuple[float, ...]
                   ) -> float:
    lo, hi = 0.05, 4.0
    if not rings(plant, q_deg, hi, kicks):
        return hi
    if rings(plant, q_deg, lo, kicks):
        return lo
    for _ in range(7):
        mid = math.sqrt(lo * hi)
        if rings(plant, q_deg, mid, kicks):
            hi = mid
        else:
            lo = mid
    return math.sqrt(lo * hi)


def isolation(plant: HydraulicArmPlant) -> None:
    print(f"1. hold at {TOP} deg (schedule off), endpoint p-p 2-5 s after the kick")
    kick = [0.0, -0.5, 0.0, 0.0, 0.0, 0.0, 0.0]
    r = hold(plant, make_pid(plant), TOP, kick)
    i2 = late(r, "i")[:, 1]
    print(f"   all loops, kick -0.5 deg on joint 2: {ee_ptp_mm(r):6.2f} mm at "
          f"{frequency(r):.1f} Hz; joint 2 p-p {np.degrees(np.ptp(late(r, 'q')[:, 1])):.2f} "
          f"deg; I term of joint 2 {i2.min():+.4f}..{i2.max():+.4f}")
    pa, pb = late(r, "p")[:, 1, 0] / 1e6, late(r, "p")[:, 1, 1] / 1e6
    print(f"   joint 2 chamber pressures: A {pa.min():.2f}..{pa.max():.2f} MPa, "
          f"B (rod side) {pb.min():.2f}..{pb.max():.2f} MPa")
    for j in (1, 3, 4):
        act = np.zeros(7, dtype=bool)
        act[j] = True
        r = hold(plant, make_pid(plant), TOP, [0.0, -0.5, 0.0, 0.5, 0.5, 0.0, 0.0], active=act)
        print(f"   only joint {j + 1}'s loop (other valves closed): {ee_ptp_mm(r):6.2f} mm, "
              f"joint {j + 1} at {frequency(r, j):.1f} Hz")
    wide = HydraulicArmPlant.from_config()
    wide._base_jp[K.J_QLO] -= math.radians(10.0)  # end stops 10 deg beyond the joint limits
    wide._base_jp[K.J_QHI] += math.radians(10.0)
    r = hold(wide, make_pid(wide), TOP, kick)
    print(f"   end stops moved 10 deg out: {ee_ptp_mm(r):6.2f} mm at {frequency(r):.1f} Hz")
    for k in (0.1, -0.1, -0.5, -2.0):  # (+2 would put the setpoint beyond the end stop)
        r = hold(plant, make_pid(plant), TOP, [0.0, k, 0, 0, 0, 0, 0])
        print(f"   kick {k:+.1f} deg: {ee_ptp_mm(r):6.2f} mm")
    r = hold(plant, make_pid(plant, schedule=True), TOP, [0.0, -2.0, 0, 0, 0, 0, 0])
    print(f"   schedule on, kick -2 deg: {ee_ptp_mm(r):6.2f} mm")
    sched = make_pid(plant, schedule=True).schedule
    for qd in (START, TOP):
        q = np.radians(qd)
        print(f"   at {qd}: rod-side volume V_B {sched.rod_volumes(q)[1] * 1e3:.3f} L, "
              f"M_22 {plant.dynamics.mass_matrix(q)[1, 1]:.1f} kg m^2")
    mid = [0.0, 30.0, 0.0, 7.07, -39.63, 0.0, 0.0]
    for k in (0.1, -0.1, 0.5, -0.5, -1.0):  # between the small- and large-signal limits
        r = hold(plant, make_pid(plant, 0.45), mid, [0.0, k, 0, 0, 0, 0, 0])
        print(f"   at {mid}, joint 2 gain x0.45, kick {k:+.1f} deg: {ee_ptp_mm(r):6.2f} mm, "
              f"joint 2 {np.degrees(np.ptp(late(r, 'q')[:, 1])):.2f} deg p-p at "
              f"{frequency(r):.1f} Hz")


def critical_gains(plant: HydraulicArmPlant, n_random: int) -> None:
    sched = make_pid(plant, schedule=True).schedule
    q0 = np.radians(START)
    rho0 = sched.index(q0)[1]
    g0 = plant.model.cylinders.velocity_ratios(q0)[1]
    m0 = plant.dynamics.mass_matrix(q0)[1, 1]
    lo = np.degrees(plant.model.lower) + 0.5
    hi = np.degrees(plant.model.upper) - 0.5
    rng = np.random.default_rng(3)
    poses = [START, [0, 30, 0, 7.1, -39.6, 0, 0], TOP, [0, 20, 0, 0.5, 0, 0, 0],
             [0, 39.5, 0, 0.5, 0, 0, 0], [0, 39.5, 0, 119.5, 0, 0, 0], [0, 0, 0, 0.5, 0, 0, 0]]
    poses += [list(rng.uniform(lo, hi)) for _ in range(n_random)]
    print("\n2. critical P scale of joint 2 (1 = Table 3), schedule off")
    print("   pose [deg] | small-signal | large-signal | V_B/M_22 rel. start | "
          "f^2/sqrt(M_22) rel. start | M_22 [kg m^2]")
    rows = []
    for qd in poses:
        q = np.radians(qd)
        small = critical_scale(plant, list(qd), (0.1,))
        large = critical_scale(plant, list(qd), (2.0, -2.0))
        rho = sched.index(q)[1] / rho0
        f = plant.model.cylinders.velocity_ratios(q)[1]
        alt = (f / g0) ** 2 / math.sqrt(plant.dynamics.mass_matrix(q)[1, 1] / m0)
        rows.append((small, large, rho, alt))
        pose = ", ".join(f"{v:.0f}" for v in qd)
        print(f"   {pose:32s} | {small:5.2f} | {large:5.2f} | {rho:5.2f} | {alt:5.2f} | "
              f"{plant.dynamics.mass_matrix(q)[1, 1]:5.1f}", flush=True)
    a = np.array(rows)
    ok = (a[:, 1] < 3.9) & (a[:, 1] > 0.06)  # bracketed by the bisection
    for label, col, idx in (("large-signal vs V_B/M_22", 1, 2),
                            ("large-signal vs f^2/sqrt(M_22)", 1, 3),
                            ("small-signal vs f^2/sqrt(M_22)", 0, 3)):
        ratio = a[ok, col] / a[ok, idx]
        rel = ratio / ratio[0] if ok[0] else ratio / np.median(ratio)
        print(f"   {label}: log std {np.std(np.log(ratio)):.3f}; ratio to the start pose's "
              f"{rel.min():.2f}..{rel.max():.2f}")
    margin = a[ok, 1] / np.minimum(1.0, a[ok, 2])  # large-signal margin of the scheduled gain
    print(f"   with the schedule (s = min(1, V_B/M_22 rel. start)): large-signal margin "
          f"{margin.min():.2f}..{margin.max():.2f} over {int(ok.sum())} poses")


def other_joints(plant: HydraulicArmPlant) -> None:
    """Joints 1, 3-7 at twice their gains (joint 2 scheduled): do +-1 deg kicks still settle?"""
    print("\n3. joints 1, 3-7 at 2x their gains (joint 2 with the schedule): still ringing "
          "3-5 s after +-1 deg kicks?")
    poses = [START, TOP, [0, 20, 0, 0.5, 0, 0, 0], [0, 39.5, 0, 119.5, 0, 0, 0],
             [40, 0, 40, 0.5, 35, 35, 130]]
    for j in (0, 2, 3, 4, 5, 6):
        bad = []
        for qd in poses:
            for kick in (1.0, -1.0):
                pid = make_pid(plant, schedule=True)
                sc = np.ones(7)
                sc[j] = 2.0
                pid.params = replace(pid.params, kp=pid.params.kp * sc, ki=pid.params.ki * sc,
                                     kd=pid.params.kd * sc)
                k = np.zeros(7)
                k[j] = kick
                r = hold(plant, pid, qd, list(k))
                qj = r["q"][:, j]
                w = 20
                hp = qj[w:] - np.convolve(qj, np.ones(w) / w, mode="valid")[:-1]
                if np.ptp(hp[280:]) > math.radians(0.01):
                    bad.append((qd, kick))
        print(f"   joint {j + 1}: {'rings at ' + str(bad) if bad else 'settles'} "
              f"({len(poses)} poses x 2 kicks)", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=25, help="seeded random poses in part 2")
    args = ap.parse_args(argv)
    plant = HydraulicArmPlant.from_config()
    isolation(plant)
    critical_gains(plant, args.poses)
    other_joints(plant)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
