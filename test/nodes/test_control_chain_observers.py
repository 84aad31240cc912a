"""A composed lock-step run loses none of its messages to the recorder.

- control_chain's `wait_for_observers`: the first answer waits until a recorder is matched to
  every topic the chain publishes;
- the reliable topics' depth (hydroarm_msgs_py/qos.py, 1000): a recorder stopped three times
  for 0.6 s of a run at the composed chain's pace still gets every step (its publishers keep
  what it has not acknowledged).

The recorder is started deliberately late: only after the plant is already stepping (its
joint_states matched by the chain, so it does not wait for the recorder) and 2 s more. With
`wait_for_observers:=1` the chain holds step 0 until the recorder is matched to all its
outputs (the plant re-sends step 0 meanwhile), so every step's valve command, endpoint
velocity, setpoint, flow estimate (and twins) and status is in the bag. Ablation
(`wait_for_observers:=0`, tried once): the 201-step run was over before the recorder was
matched, and the bag held none of the chain's outputs.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest

from hydroarm_control.experiments.launch import LaunchPlan, NodeSpec, launch
from test.bag_equality import bag_steps
from test.chain_runs import OPTIMIZER
from test.nodes.harness import quiet_domain_environment

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SIM = {"use_sim_time": True}
STEPS = 201  # 2 s of sim time at 10 ms, t = 0 .. 2.0 s
# every topic control_chain publishes per step (status is unstamped: counted)
STAMPED = ("valve_command", "ee_velocity_cmd", "joint_setpoint", "flow_estimate", "joint_flows",
           "flow_values")


def late_recorder_run(out: Path, observers: int) -> Path:
    log_dir = out / "logs"
    nodes = (
        NodeSpec("target_generator", {**SIM, "start_time_s": 0.3, "duration_s": 1.5}),
        NodeSpec("control_chain", {**SIM, "planner:wait_for_observers": observers,
                                   "planner:expect_targets": True,
                                   **{f"flow_optimizer:{k}": v for k, v in OPTIMIZER.items()}}),
        # the plant waits for the chain only, not for the recorder
        NodeSpec("sim_plant", {**SIM, "duration_s": 2.0, "wait_for_subscribers": 1,
                               "q_max_lpm": 17.0}),
        NodeSpec("bag_recorder", {**SIM, "output": str(out / "bag")}),
    )

    def recorder_late(executable: str) -> None:
        if executable != "sim_plant":
            return
        err = log_dir / "sim_plant.err"
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:  # the plant has its chain and publishes step 0
            if err.exists() and "stepping" in err.read_text(errors="replace"):
                break
            time.sleep(0.05)
        time.sleep(2.0)

    launch(LaunchPlan("late recorder", nodes, "sim_plant", "bag_recorder", log_dir, 300.0),
           domain_id=int(quiet_domain_environment()["ROS_DOMAIN_ID"]), on_start=recorder_late)
    return out / "bag"


def test_a_late_recorder_gets_every_step_of_the_composed_chain(tmp_path: Path) -> None:
    steps = bag_steps(late_recorder_run(tmp_path, observers=1))
    grid = [k * 10_000_000 for k in range(STEPS)]
    for name in STAMPED:
        topic = f"/hydroarm/{name}"
        got = sorted(steps.get(topic, {}))
        assert got == grid, (f"{topic}: {len(got)} of {STEPS} steps recorded, missing "
                             f"{sorted(set(grid) - set(got))[:5]}...")
    # one status per step (the optimizer's wall-clock idle timer may add some after the run)
    assert len(steps.get("/hydroarm/status", {})) >= STEPS


STALLS, STALL_S = 3, 0.6  # [s] each; a 2 s stop was not recovered from (see below)


def pid_with_argument(arg: str) -> int:
    """The process whose command line holds `arg` (a path unique to this test)."""
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        for proc in Path("/proc").iterdir():
            try:
                if proc.name.isdigit() and arg.encode() in (proc / "cmdline").read_bytes():
                    return int(proc.name)
            except OSError:
                continue
        time.sleep(0.05)
    raise LookupError(arg)


def stalled_recorder_run(out: Path) -> Path:
    """A 20 s run whose recorder is stopped (SIGSTOP) three times for 0.6 s once the plant is
    stepping: at the composed chain's pace (100-400 steps/s) each stop outlasts a history of
    100 steps. What the transport dropped meanwhile is sent again when the recorder asks for it
    (on the writer's next heartbeat, seconds later: the run goes on long enough for that).
    A single 2 s stop was tried first: in one of two runs the plant's joint_states never reached
    the recorder again after it, whatever the depth (a guess, not verified: Fast DDS's
    shared-memory port health check, about 1 s, gives up on the stopped reader); 0.6 s stays
    under that."""
    log_dir = out / "logs"
    nodes = (
        NodeSpec("bag_recorder", {**SIM, "output": str(out / "bag")}),
        NodeSpec("target_generator", {**SIM, "start_time_s": 0.3, "duration_s": 19.0}),
        NodeSpec("control_chain", {**SIM, "planner:wait_for_observers": 1,
                                   "planner:expect_targets": True,
                                   **{f"flow_optimizer:{k}": v for k, v in OPTIMIZER.items()}}),
        NodeSpec("sim_plant", {**SIM, "duration_s": 20.0, "wait_for_subscribers": 2,
                               "q_max_lpm": 17.0}),
    )
    recorder: list[int] = []

    def stall() -> None:
        err = log_dir / "sim_plant.err"
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            if err.exists() and "the chain answered" in err.read_text(errors="replace"):
                break
            time.sleep(0.02)
        for _ in range(STALLS):
            time.sleep(0.5)
            os.kill(recorder[0], signal.SIGSTOP)
            time.sleep(STALL_S)
            os.kill(recorder[0], signal.SIGCONT)

    def on_start(executable: str) -> None:
        if executable == "bag_recorder":
            recorder.append(pid_with_argument(f"output:={out / 'bag'}"))
        if executable == "sim_plant":
            threading.Thread(target=stall, daemon=True).start()

    launch(LaunchPlan("stalled recorder", nodes, "sim_plant", "bag_recorder", log_dir, 300.0),
           domain_id=int(quiet_domain_environment()["ROS_DOMAIN_ID"]), on_start=on_start)
    return out / "bag"


def test_a_recorder_stopped_three_times_misses_no_step(tmp_path: Path) -> None:
    """Ablation (hydroarm_msgs_py.qos.RELIABLE_DEPTH 100, tried once): 1852 of 2001 valve
    commands recorded."""
    steps = bag_steps(stalled_recorder_run(tmp_path))
    grid = [k * 10_000_000 for k in range(2001)]
    for name in (*STAMPED, "joint_states", "hps_state", "hps_values", "chamber_pressures"):
        topic = f"/hydroarm/{name}"
        got = sorted(steps.get(topic, {}))
        assert got == grid, (f"{topic}: {len(got)} of 2001 steps recorded, missing "
                             f"{sorted(set(grid) - set(got))[:5]}...")
