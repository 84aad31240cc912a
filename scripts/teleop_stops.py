"""How far the planner's command carries the endpoint after the last teleop twist, for keyboard
and stream patterns, with the shipped defaults and with the old behaviour (one 200 ms timeout,
steps). Kinematic: the planner core's output integrated, no plant (docs/nodes.md, Teleop).

    .venv/bin/python scripts/teleop_stops.py
"""

from __future__ import annotations

import math

import numpy as np

from hydroarm_control.chain.planner_core import PlannerCore, PlannerSettings
from hydroarm_control.chain.stamps import StampPolicy
from hydroarm_control.chain.teleop import TeleopWindow
from hydroarm_control.model import ArmModel
from hydroarm_control.nodes.planner import parameter_specs
from hydroarm_msgs_py.convert import EndpointVelocity, JointSample, seconds_to_ns

MS = 1_000_000
T = 10 * MS
V = 0.5  # [m/s] teleop_twist_keyboard's default speed


def _core(arm: ArmModel, hold: float, stream: float, a_max: float) -> PlannerCore:
    return PlannerCore(arm, PlannerSettings(
        k_v=1.0, max_speed=arm.config.planner.max_speed, teleop_timeout_ns=seconds_to_ns(hold),
        target_timeout_ns=30 * MS, stamps=StampPolicy(500 * MS, 1000 * MS),
        teleop_stream_timeout_ns=seconds_to_ns(stream),
        teleop_window=TeleopWindow(1000 * MS, 500 * MS), max_acceleration=a_max))


def _run(arm: ArmModel, core: PlannerCore, twists: list[int], end: int) -> dict[str, float]:
    q = np.array(arm.config.planner.start_joints)
    keys, last = set(twists), max(twists)
    after, dropouts, moving, stopped_at = 0.0, 0, False, 0
    for t in range(0, end, T):
        if t in keys:
            core.on_teleop(EndpointVelocity(0, [V, 0.0, 0.0]), t, stamped=True)
        out = core.on_joint_state(JointSample(t + 1, arm.joint_names, q, np.zeros(7)), t + 1)
        v = float(out.command.linear[0])
        if moving and v == 0.0:
            stopped_at = t
            dropouts += t < last  # stopped while the key was still held
        moving = v != 0.0
        if t > last:
            after += v * T * 1e-9
    return {"after_last_twist_mm": 1000 * after, "stops_at_s": (stopped_at - last) * 1e-9,
            "dropouts_while_held": dropouts}


def main() -> int:
    arm = ArmModel.from_config()
    defaults = {s.name: s.default for s in parameter_specs()}
    hold, stream = defaults["teleop_timeout_s"], defaults["teleop_stream_timeout_s"]
    a_max = arm.config.planner.max_acceleration
    patterns = {
        "tap (one twist)": [0],
        "held key 2 s, 660 ms delay, 25 Hz": [0, *range(660 * MS, 2000 * MS + 1, 40 * MS)],
        "held key 2 s, 250 ms delay, 33 Hz": [0, *range(250 * MS, 2000 * MS + 1, 30 * MS)],
        "50 Hz stream 2 s": list(range(0, 2000 * MS + 1, 20 * MS)),
    }
    print(f"teleop at {V} m/s; defaults: hold {hold} s, stream hold {stream} s, "
          f"a_max {a_max} m/s^2; old: one 0.2 s timeout, steps")
    for name, twists in patterns.items():
        for label, core in (("now", _core(arm, hold, stream, a_max)),
                            ("old", _core(arm, 0.2, 0.2, math.inf))):
            r = _run(arm, core, twists, max(twists) + 3000 * MS)
            print(f"  {name:36s} {label}: {r['after_last_twist_mm']:6.1f} mm after the last "
                  f"twist, zero {r['stops_at_s']:.2f} s after it, "
                  f"{r['dropouts_while_held']} drop-outs while held")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
