"""End to end on loopback: the node graph closes through hardware_bridge + fake_target.

The same executables (target_generator, planner, flow_optimizer, valve_controller) run once
against sim_plant (lock-step, sim time: the reference) and then against hardware_bridge +
fake_target (wall time, real time), each as its own process on a fresh loopback domain.

Measure: the tool's distance from the circle the chain converges to. The planner of eq 37 is a
first-order follower of the eq 36 target, so after settling an ideal arm runs on the circle of
radius r = R k_v / sqrt(k_v^2 + w^2) in the plane x = x0 (lagging the target); the deviation
d = sqrt((x - x0)^2 + (rho - r)^2), rho the distance from the centre in that plane, is what the
plant interface (bridge, network, target) adds. Bounds, over the window SETTLE..DURATION:

- nominal: rms(d) <= rms_sim + NOMINAL_RMS (50 mm) and max(d) <= max_sim + NOMINAL_MAX
  (150 mm); the out-of-plane part rms |x - x0| <= sim_plant's + PLANE_RMS (5 mm);
- 5 % loss and 20 ms jitter on both directions (fake_target, seeded): rms(d) <= rms_sim +
  LOSSY_RMS (70 mm), max(d) <= max_sim + LOSSY_MAX (200 mm), the same plane bound, and no growth
  (last third no worse than the first third by more than LOSSY_GROWTH, 50 mm): the loop stays
  stable.

Most of the margin was the radius: the flow optimizer used to integrate its position setpoint
by the nominal period T per joint state, so every joint state lost or late in real time slowed
the arm like a smaller k_v (about 1.5 mm of radius per percent of states missing); it now
advances over the missed time, and the margin is kept for the loop's delay and scheduling. Each
failure message gives the joint-state rate the run achieved: well under 100 Hz means the machine
could not run the real-time loop.

These are real-time runs (the bridge, the target and the chain on wall time, with the 50 ms
stale-input timeouts of the spec): the margins absorb the link delays and the scheduling of a
2-core machine running these seven processes; a machine overloaded by other work stalls them past
those timeouts, and the safety rules then hold the arm (docs/hardware_bridge.md has figures).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import JointState

from hydroarm_control.model import ArmModel, load_config
from hydroarm_msgs_py import topics
from test.bridge.conftest import free_udp_port
from test.nodes.harness import Chain, ros_session

# Real time over loopback UDP and DDS on a 2-core machine: one rerun absorbs a scheduling stall
# (a genuine failure fails twice); pytest-rerunfailures, pinned in requirements.txt.
pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.flaky(reruns=1)]

DURATION = 11.0  # [s] of circle after the planner's first command
SETTLE = 5.0  # [s] the eq 37 follower's transient (k_v = 1/s) is over
NOMINAL_RMS, NOMINAL_MAX = 0.050, 0.150  # [m] over sim_plant's
LOSSY_RMS, LOSSY_MAX, LOSSY_GROWTH = 0.070, 0.200, 0.050  # [m]
PLANE_RMS = 0.005  # [m] over sim_plant's: out of the circle's plane x = x0
CHAIN = ("target_generator", "planner", "flow_optimizer", "valve_controller")


@dataclass(frozen=True)
class Deviation:
    rms: float  # [m]
    max: float  # [m]
    n: int
    first_rms: float  # first third of the window [m]
    last_rms: float  # last third [m]
    max_speed_ratio: float  # max |q_dot_i| / velocity limit_i
    plane_rms: float  # rms |x - x0| [m]
    rate: float  # joint states per second in the window [Hz]


def deviation(samples: list[tuple[float, np.ndarray, np.ndarray]]) -> Deviation:
    """Deviation from the follower's steady circle over [SETTLE, DURATION] (module docstring)."""
    cfg = load_config()
    arm = ArmModel(cfg)
    c = cfg.planner.circle
    k_v = cfg.planner.k_v
    r = c.radius * k_v / math.sqrt(k_v**2 + c.omega**2)
    limits = np.array([j.velocity_limit for j in cfg.joints])
    window = [(t, q, qd) for t, q, qd in samples if SETTLE <= t <= DURATION]
    assert len(window) > 100, f"only {len(window)} joint states in the window"
    ds, xs, ts, speed = [], [], [], 0.0
    for t, q, qd in window:
        x = arm.tool_position(q)
        rho = math.hypot(x[1] - c.center[1], x[2] - c.center[2])
        ds.append(math.hypot(x[0] - c.center[0], rho - r))
        xs.append(x[0] - c.center[0])
        ts.append(t)
        speed = max(speed, float(np.max(np.abs(qd) / limits)))
    d, tt = np.array(ds), np.array(ts)
    third = (DURATION - SETTLE) / 3
    first = d[tt < SETTLE + third]
    last = d[tt > DURATION - third]

    def rms(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(np.square(a))))

    return Deviation(rms(d), float(d.max()), len(d), rms(first), rms(last), speed,
                     rms(np.array(xs)), len(d) / (DURATION - SETTLE))


def _sample(msg: JointState) -> tuple[np.ndarray, np.ndarray]:
    return np.array(msg.position), np.array(msg.velocity)


@pytest.fixture(scope="module")
def sim_reference(tmp_path_factory: pytest.TempPathFactory) -> Deviation:
    """The chain through sim_plant (lock-step): the reference the bridge is compared with."""
    logs = tmp_path_factory.mktemp("sim_chain")
    ch = Chain(logs)
    try:
        for name in CHAIN:
            ch.start(name, {"use_sim_time": True})
        with ros_session(ch.domain) as session:
            probe = session.probe()
            js = probe.subscribe(topics.JOINT_STATES, JointState)
            # 3 chain nodes + this probe subscribe joint_states before step 0
            ch.start("sim_plant", {"use_sim_time": True, "duration_s": DURATION + 0.05,
                                   "wait_for_subscribers": 4})
            assert ch.wait("sim_plant", 120.0) == 0, ch.logs()
            msgs = probe.get(js)
    finally:
        ch.stop_all()
    samples = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, *_sample(m)) for m in msgs]
    return deviation(samples)


@dataclass(frozen=True)
class BridgeRun:
    deviation: Deviation
    target: dict  # fake_target's --stats
    log: str


def run_through_bridge(tmp: Path, faults: list[str]) -> BridgeRun:
    host_port, target_port = free_udp_port(), free_udp_port()
    ch = Chain(tmp)
    stats = tmp / "fake_target.json"
    target_log = open(tmp / "fake_target.log", "wb")  # noqa: SIM115
    target = subprocess.Popen(
        [sys.executable, "-m", "hydroarm_sim.fake_target_main", "--local-port", str(target_port),
         "--peer-port", str(host_port), "--stats", str(stats), *faults],
        env=ch.env, stdout=target_log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    target_log.close()
    try:
        ch.start("hardware_bridge", {"local_port": host_port, "peer_port": target_port,
                                     "autostart": True})
        for name in CHAIN:
            ch.start(name)
        with ros_session(ch.domain) as session:
            probe = session.probe()
            js = probe.subscribe(topics.JOINT_STATES, JointState)
            cmd = probe.subscribe(topics.EE_VELOCITY_CMD, TwistStamped)
            probe.wait_until(lambda: bool(probe.timed(cmd)), 60.0,
                             f"the planner's first command\n{ch.logs()}")
            t0 = probe.timed(cmd)[0][0]
            time.sleep(max(0.0, t0 + DURATION + 0.1 - time.monotonic()))
            msgs = probe.timed(js)
        alive = {k: ch.alive(k) for k in ch.procs}
        assert all(alive.values()), f"a process died: {alive}\n{ch.logs()}"
    finally:
        ch.stop_all()
        target.terminate()
        target.wait(10.0)
    log = ch.logs() + "\n--- fake_target ---\n" + (tmp / "fake_target.log").read_text()
    samples = [(t - t0, *_sample(m)) for t, m in msgs]
    return BridgeRun(deviation(samples), json.loads(stats.read_text()), log)


def test_the_circle_closes_through_the_bridge_as_well_as_through_sim_plant(
        sim_reference: Deviation, tmp_path: Path) -> None:
    run = run_through_bridge(tmp_path, [])
    d, ref = run.deviation, sim_reference
    print(f"\nnominal: bridge {d}\n         sim_plant {ref}")
    report = f"bridge {d}\nsim_plant {ref}\n{run.log[-4000:]}"
    assert d.rms <= ref.rms + NOMINAL_RMS, report
    assert d.max <= ref.max + NOMINAL_MAX, report
    assert d.plane_rms <= ref.plane_rms + PLANE_RMS, report
    assert d.n >= 0.7 * 100 * (DURATION - SETTLE), report  # joint states at ~100 Hz
    drops = {k: v for k, v in run.target["drops"].items() if v}
    assert set(drops) <= {"stale"}, report  # a clean link: at most late commands on a busy box


def test_under_5_percent_loss_and_20_ms_jitter_the_loop_stays_stable(
        sim_reference: Deviation, tmp_path: Path) -> None:
    run = run_through_bridge(tmp_path, ["--drop", "0.05", "--jitter", "0.02", "--seed", "1"])
    d, ref = run.deviation, sim_reference
    print(f"\n5 % loss, 20 ms jitter: bridge {d}\n                       sim_plant {ref}")
    report = f"bridge {d}\nsim_plant {ref}\n{run.log[-4000:]}"
    assert d.rms <= ref.rms + LOSSY_RMS, report
    assert d.max <= ref.max + LOSSY_MAX, report
    assert d.plane_rms <= ref.plane_rms + PLANE_RMS, report
    assert d.last_rms <= d.first_rms + LOSSY_GROWTH, report  # not drifting away
    imp = run.target["impairments"]
    for direction in ("state", "command"):
        counts = imp[direction]
        rate = counts["dropped"] / max(1, counts["submitted"])
        assert 0.03 < rate < 0.07, (direction, counts)  # the faults were really injected
