"""Latency from a joint-state message to the valve command it causes, through the node chain.

The real executables planner -> flow_optimizer -> valve_controller run as separate processes on
a private loopback domain (wall clock, no sim time). This process publishes, at 100 Hz and then
500 Hz, a target point and a joint state stamped now (the arm at its start pose, target 0.2 m
away, so eq 37, the resolution step and the PID all do real work) and times, per stamp, the
valve command that comes back: four DDS hops (joint_states to the three nodes, ee_velocity_cmd,
joint_setpoint, valve_command) plus each node's work. Baseline in the same run: a bare rclpy echo
node (receive a JointState, publish it back), two hops and no work.
Goal (issue 4): p99 < 2 ms at 100 Hz.

    python -m bench latency
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

GOAL_P99_MS = 2.0
RATES = ((100.0, 600), (500.0, 1500))  # (Hz, samples)
WARMUP = 100


def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["ROS_DOMAIN_ID"] = str(domain)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _quiet_domain() -> int:
    """A ROS_DOMAIN_ID in 1..100 where nobody else on this machine talks (loopback only)."""
    import rclpy  # noqa: TID251
    from rclpy.context import Context
    from rclpy.node import Node  # noqa: TID251

    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    start = os.getpid() * 11
    for k in range(20):
        domain = 1 + (start + 37 * k) % 100
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain)
        try:
            node = Node("bench_domain_probe", context=ctx)
            time.sleep(0.7)
            busy = [n for n in node.get_node_names() if n != "bench_domain_probe"]
            node.destroy_node()
        finally:
            ctx.try_shutdown()
        if not busy:
            return domain
    return 1 + start % 100


def _cpu_seconds(pids: list[int]) -> float:
    """User + system CPU time of these processes so far [s] (Linux /proc)."""
    total = 0.0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def _stats(ms: np.ndarray) -> str:
    if ms.size == 0:
        return "no samples"
    return (f"median {np.median(ms):6.3f} ms  p99 {np.percentile(ms, 99):6.3f} ms  "
            f"max {ms.max():6.3f} ms  (n={ms.size})")


class _Client:
    """Publishes stamped inputs, times the replies by stamp (rclpy on its own thread)."""

    def __init__(self, domain: int) -> None:
        import rclpy  # noqa: TID251
        from geometry_msgs.msg import PointStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node  # noqa: TID251
        from sensor_msgs.msg import JointState

        from hydroarm_control.model import ArmModel
        from hydroarm_msgs_py import qos, topics
        from hydroarm_msgs_py.convert import JointSample, TargetPoint, stamp_to_ns

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = Node("bench_latency", context=self.context)
        model = ArmModel.from_config()
        self.names = model.joint_names
        self.q0 = np.array(model.config.planner.start_joints)
        self.target = model.tool_position(self.q0) + np.array([0.0, 0.2, 0.0])
        self.JointSample, self.TargetPoint = JointSample, TargetPoint
        self._stamp_to_ns = stamp_to_ns
        p = "/hydroarm"
        self.js_pub = self.node.create_publisher(JointState, topics.JOINT_STATES.resolve(p),
                                                 qos.RELIABLE)
        self.tp_pub = self.node.create_publisher(PointStamped, topics.TARGET_POINT.resolve(p),
                                                 qos.RELIABLE)
        self.echo_pub = self.node.create_publisher(JointState, "/bench/echo_in", qos.RELIABLE)
        self.sent: dict[int, float] = {}
        self.got: dict[int, float] = {}
        self._lock = threading.Lock()
        self.node.create_subscription(JointState, topics.VALVE_COMMAND.resolve(p), self._reply,
                                      qos.RELIABLE)
        self.node.create_subscription(JointState, "/bench/echo_out", self._reply, qos.RELIABLE)
        from diagnostic_msgs.msg import DiagnosticArray

        self.health: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._health, qos.RELIABLE)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:  # noqa: BLE001  (shutdown race)
            pass

    def _reply(self, msg) -> None:  # type: ignore[no-untyped-def]
        now = time.perf_counter()
        stamp = self._stamp_to_ns(msg.header.stamp)
        with self._lock:
            self.got.setdefault(stamp, now)

    def _health(self, msg) -> None:  # type: ignore[no-untyped-def]
        with self._lock:
            for st in msg.status:
                self.health[st.name] = {kv.key: kv.value for kv in st.values}

    def counters(self) -> str:
        """The chain nodes' non-zero event counters (why samples were lost, if they were)."""
        with self._lock:
            parts = []
            for name in ("planner", "flow_optimizer", "valve_controller"):
                values = self.health.get(name, {})
                events = {k: v for k, v in values.items() if v.isdigit() and int(v) > 0
                          and k not in ("steps",) and not k.startswith(("source/", "status/"))}
                parts.append(f"{name}: {events or 'none'}")
            return "; ".join(parts)

    def ready(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if (self.js_pub.get_subscription_count() >= 3 and
                    self.tp_pub.get_subscription_count() >= 1 and
                    self.echo_pub.get_subscription_count() >= 1 and
                    self.node.count_publishers("/hydroarm/valve_command") >= 1 and
                    self.node.count_publishers("/bench/echo_out") >= 1):
                time.sleep(1.0)  # let the chain's inner links match too
                return True
            time.sleep(0.05)
        return False

    def run(self, rate: float, samples: int, echo: bool) -> np.ndarray:
        with self._lock:
            self.sent.clear()
            self.got.clear()
        period = 1.0 / rate
        start = time.perf_counter()
        for k in range(WARMUP + samples):
            due = start + k * period
            while (now := time.perf_counter()) < due:
                time.sleep(min(due - now, 0.0005))
            stamp = self.node.get_clock().now().nanoseconds
            js = self.JointSample(stamp, self.names, self.q0, np.zeros(len(self.names))).to_msg()
            with self._lock:
                self.sent[stamp] = time.perf_counter()
            if echo:
                self.echo_pub.publish(js)
            else:
                self.tp_pub.publish(self.TargetPoint(stamp, self.target).to_msg())
                with self._lock:
                    self.sent[stamp] = time.perf_counter()
                self.js_pub.publish(js)
        time.sleep(0.5)
        with self._lock:
            stamps = sorted(self.sent)[WARMUP:]
            lat = [self.got[s] - self.sent[s] for s in stamps if s in self.got]
        return np.array(lat) * 1e3

    def close(self) -> None:
        self.context.try_shutdown()
        self._thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


CHAIN_PROCESSES = (["planner"], ["flow_optimizer"], ["valve_controller"])


def main() -> int:
    return _measure("3 processes", CHAIN_PROCESSES)


def _measure(label: str, chain_commands: tuple[list[str], ...]) -> int:
    env = _env(_quiet_domain())
    bin_dir = Path(sys.executable).parent
    root = Path(__file__).resolve().parents[1]
    procs: list[subprocess.Popen[bytes]] = []
    client = None
    log_dir = Path(os.environ.get("BENCH_LOG_DIR", "/tmp")) / \
        f"hydroarm_bench_latency_{os.getpid()}"
    log_dir.mkdir(parents=True, exist_ok=True)
    try:
        for command in chain_commands:
            exe = command[0] if len(command) == 1 else command[-1]
            argv = [str(bin_dir / command[0])] if len(command) == 1 else command
            log = open(log_dir / f"{exe}.log", "wb")  # noqa: SIM115
            procs.append(subprocess.Popen(argv, env=env, cwd=root,
                                          stdout=log, stderr=subprocess.STDOUT,
                                          start_new_session=True))
        log = open(log_dir / "echo.log", "wb")  # noqa: SIM115
        procs.append(subprocess.Popen(
            [sys.executable, "-m", "bench._echo_node", "/bench/echo_in", "/bench/echo_out"],
            env=env, cwd=root, stdout=log, stderr=subprocess.STDOUT,
            start_new_session=True))
        client = _Client(int(env["ROS_DOMAIN_ID"]))
        if not client.ready(30.0):
            print("ERROR: the chain did not come up within 30 s")
            return 1
        print(f"joint_states -> valve_command through planner, flow_optimizer, valve_controller "
              f"[{label}], 4 hops; baseline: bare echo node, 2 hops")
        print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
              f"on {os.cpu_count()} cores (other work inflates the tails)")
        ok = True
        chain_pids = [p.pid for p in procs[:len(chain_commands)]]
        echo_pid = procs[len(chain_commands)].pid
        for rate, samples in RATES:
            e0 = _cpu_seconds([echo_pid])
            base = client.run(rate, samples, echo=True)
            echo_cpu = (_cpu_seconds([echo_pid]) - e0) / (WARMUP + samples) * 1e3
            cpu0 = _cpu_seconds(chain_pids)
            chain = client.run(rate, samples, echo=False)
            cpu = (_cpu_seconds(chain_pids) - cpu0) / (WARMUP + samples) * 1e3
            print(f"{rate:5.0f} Hz  echo baseline: {_stats(base)}")
            print(f"{rate:5.0f} Hz  chain        : {_stats(chain)}")
            print(f"         CPU per sample: chain {cpu:.2f} ms over the three nodes "
                  f"({cpu * rate / 1e3:.2f} of {os.cpu_count()} cores), echo {echo_cpu:.2f} ms")
            lost = samples - chain.size
            if lost:
                print(f"         {lost} of {samples} chain samples got no valve command")
            if chain.size < 0.9 * samples:
                time.sleep(1.1)  # the nodes' 1 Hz health
                print(f"         counters: {client.counters()}")
                if rate == 100.0:
                    ok = False  # the chain is broken, not just slow
                else:
                    print("         (the chain falls behind this rate on this machine)")
            if rate == 100.0 and chain.size:
                p99 = float(np.percentile(chain, 99))
                verdict = "met" if p99 < GOAL_P99_MS else "NOT met"
                print(f"         goal p99 < {GOAL_P99_MS} ms at 100 Hz: {verdict} "
                      f"({p99:.3f} ms; chain/baseline median "
                      f"{np.median(chain) / max(np.median(base), 1e-9):.1f}x)")
        return 0 if ok else 1
    finally:
        if client is not None:
            client.close()
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


if __name__ == "__main__":
    raise SystemExit(main())
