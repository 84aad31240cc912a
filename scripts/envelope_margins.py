"""How close normal runs come to the safety envelope (config/hydroarm.yaml `safety:`).

    .venv/bin/python scripts/envelope_margins.py [bag directories...]   (default: bags/reference/*)

Per bag: the largest |q_dot| and step-to-step position change of the joint states, the largest
setpoint rate and excursion past a joint limit, and the largest valve-command rate |du|/dt, each
as the figure the envelope compares with its bound.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from hydroarm_control.bags.reader import Bag
from hydroarm_control.model import load_config
from hydroarm_msgs_py import topics


def main(argv: list[str]) -> int:
    cfg = load_config()
    lo, hi = np.array(cfg.lower_limits), np.array(cfg.upper_limits)
    v = np.array([j.velocity_limit for j in cfg.joints])
    dirs = [Path(a) for a in argv] or sorted(Path("bags/reference").iterdir())
    for d in dirs:
        with Bag(d) as b:
            js = b.joint_series(topics.JOINT_STATES.resolve("/hydroarm")).last_per_stamp()
            vc = b.joint_series(topics.VALVE_COMMAND.resolve("/hydroarm")).last_per_stamp()
            sp = b.joint_series(topics.JOINT_SETPOINT.resolve("/hydroarm")).last_per_stamp()
        t, q = js.time_ns * 1e-9, js.position
        jump = np.abs(np.diff(q, axis=0)) / (v * np.diff(t)[:, None])
        ok = np.all(np.isfinite(sp.position), axis=1)  # hold setpoints carry NaN
        ts, qs, vs = sp.time_ns[ok] * 1e-9, sp.position[ok], sp.velocity[ok]
        rate = np.abs(np.diff(qs, axis=0)) / (v * np.diff(ts)[:, None])
        du = np.abs(np.diff(vc.effort, axis=0)) / np.diff(vc.time_ns * 1e-9)[:, None]
        print(f"{d.name}: states |q_dot|/v_lim {np.max(np.abs(js.velocity) / v):.3f}, "
              f"jump/(v_lim dt) {jump.max():.3f}, past a limit "
              f"{np.degrees(np.max(np.maximum(lo - q, q - hi))):.3f} deg; setpoints "
              f"rate/v_lim {rate.max():.3f}, |q_dot_set|/v_lim {np.max(np.abs(vs) / v):.3f}, "
              f"past a limit {np.degrees(np.max(np.maximum(lo - qs, qs - hi))):.3f} deg; "
              f"valves |du|/dt {du.max():.1f} /s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
