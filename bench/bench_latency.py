"""Latency from a joint-state message to the valve command it causes: composed chain vs three
processes, with a bare rclpy echo as the floor, all measured in the same run.

This process publishes, at 100 Hz and then 500 Hz, a target point and a joint state stamped now
(the arm at its start pose, target 0.2 m away, so eq 37, the resolution step and the PID all do
real work) and times, per stamp, the valve command that comes back (wall clock, no sim time):

- `control_chain` (issue 14): planner, flow_optimizer and valve_controller in one process, two
  DDS hops (joint_states in, valve_command out), the hand-off by direct calls;
- the baseline, the three node processes: four hops (joint_states to the three nodes,
  ee_velocity_cmd, joint_setpoint, valve_command) plus each node's work;
- a bare rclpy echo node (receive a JointState, publish it back): two hops, no work, measured
  right before each chain form at each rate, so the noise of this shared machine shows.

Per form and rate: median, p99, p99.9 and max latency, deadline misses (reply later than the
period), CPU per sample of the chain's processes and their memory (VmRSS); the composed chain's
p99 against the echo's p99 of the same rate; the node's own deadline counter (/diagnostics).
Then a long run of the composed chain at 100 Hz (HYDROARM_BENCH_LONG_S, default 120 s; 0 skips)
for the zero-deadline-miss goal, and the composed chain once more with `--realtime`.
Goals (issue 14): median < 1 ms, p99 < 2 ms, p99.9 < 5 ms, p99 <= 1.5x the echo's, no deadline
miss in 2 min at 100 Hz, CPU per step 3x lower than the three processes, < 250 MB.

    python -m bench latency
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

GOAL_MEDIAN_MS, GOAL_P99_MS, GOAL_P999_MS, GOAL_ECHO_RATIO = 1.0, 2.0, 5.0, 1.5
GOAL_CPU_RATIO, GOAL_RSS_MB = 3.0, 250.0
RATES = ((100.0, 1000), (500.0, 2500))  # (Hz, samples)
WARMUP = 100
LONG_S = float(os.environ.get("HYDROARM_BENCH_LONG_S", "120"))


def _env(domain: int) -> dict[str, str]:
    from hydroarm_control.experiments.loopback import loopback_environment

    env = loopback_environment()  # the Fast DDS loopback profile, as tests and experiments
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _quiet_domain() -> int:
    """A ROS_DOMAIN_ID in 1..100 where nobody else on this machine talks (loopback only)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from hydroarm_control.experiments.loopback import apply_loopback

    apply_loopback(os.environ)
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


def _rss_mb(pids: list[int]) -> list[float]:
    """Resident memory of each process [MB] (VmRSS)."""
    out = []
    for pid in pids:
        try:
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    out.append(int(line.split()[1]) / 1024.0)
        except OSError:
            out.append(float("nan"))
    return out


def _pct(ms: np.ndarray, q: float) -> float:
    return float(np.percentile(ms, q)) if ms.size else float("nan")


def _stats(ms: np.ndarray, period_ms: float | None = None) -> str:
    if ms.size == 0:
        return "no samples"
    text = (f"median {np.median(ms):6.3f} ms  p99 {_pct(ms, 99):6.3f} ms  "
            f"p99.9 {_pct(ms, 99.9):6.3f} ms  max {ms.max():7.3f} ms  (n={ms.size})")
    if period_ms is not None:
        text += f"  late > {period_ms:g} ms: {int(np.sum(ms > period_ms))}"
    return text


class _Client:
    """Publishes stamped inputs, times the replies by stamp (rclpy on its own thread)."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from geometry_msgs.msg import PointStamped
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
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

    def ready(self, timeout: float, chain_subscribers: int) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if (self.js_pub.get_subscription_count() >= chain_subscribers and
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


SEPARATE = ("3 processes", (["planner"], ["flow_optimizer"], ["valve_controller"]), 3)
COMPOSED = ("control_chain", (["control_chain"],), 1)
REALTIME = ("control_chain --realtime", (["control_chain", "--realtime"],), 1)


@dataclass
class FormResult:
    latency: dict[float, np.ndarray] = field(default_factory=dict)  # rate -> ms
    echo: dict[float, np.ndarray] = field(default_factory=dict)
    cpu_ms: dict[float, float] = field(default_factory=dict)  # rate -> CPU per sample
    rss_mb: list[float] = field(default_factory=list)
    node_misses: str = ""


def main() -> int:
    env = _env(_quiet_domain())
    bin_dir = Path(sys.executable).parent
    root = Path(__file__).resolve().parents[1]
    log_dir = Path(os.environ.get("BENCH_LOG_DIR", "/tmp")) / \
        f"hydroarm_bench_latency_{os.getpid()}"
    log_dir.mkdir(parents=True, exist_ok=True)
    echo = subprocess.Popen(
        [sys.executable, "-m", "bench._echo_node", "/bench/echo_in", "/bench/echo_out"],
        env=env, cwd=root, stdout=open(log_dir / "echo.log", "wb"),  # noqa: SIM115
        stderr=subprocess.STDOUT, start_new_session=True)
    client = _Client(int(env["ROS_DOMAIN_ID"]))
    print("joint_states -> valve_command; baseline: the three node processes (4 hops); floor: "
          "a bare rclpy echo (2 hops), measured before each form at each rate")
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} "
          f"on {os.cpu_count()} cores (other work inflates the tails)")
    results: dict[str, FormResult] = {}
    ok = True
    try:
        for label, commands, subscribers in (SEPARATE, COMPOSED):
            res = _form(client, label, commands, subscribers, env, bin_dir, root, log_dir,
                        echo.pid, RATES)
            if res is None:
                ok = False
                continue
            results[label] = res
        if COMPOSED[0] in results and LONG_S > 0:
            n = int(LONG_S * 100.0)
            res = _form(client, f"control_chain, {LONG_S:g} s", COMPOSED[1], 1, env, bin_dir,
                        root, log_dir, echo.pid, ((100.0, n),), echo_samples=1000)
            if res is not None:
                results["long"] = res
        res = _form(client, REALTIME[0], REALTIME[1], 1, env, bin_dir, root, log_dir,
                    echo.pid, RATES)
        if res is not None:
            results[REALTIME[0]] = res
        _summary(results)
    finally:
        client.close()
        if echo.poll() is None:
            echo.send_signal(signal.SIGINT)
        try:
            echo.wait(timeout=10)
        except subprocess.TimeoutExpired:
            echo.kill()
    return 0 if ok else 1


def _form(client: _Client, label: str, commands: tuple[list[str], ...], subscribers: int,
          env: dict[str, str], bin_dir: Path, root: Path, log_dir: Path, echo_pid: int,
          rates: tuple[tuple[float, int], ...], echo_samples: int | None = None
          ) -> FormResult | None:
    procs: list[subprocess.Popen[bytes]] = []
    res = FormResult()
    try:
        for command in commands:
            argv = [str(bin_dir / command[0]), *command[1:]]
            log = open(log_dir / f"{command[0]}.log", "ab")  # noqa: SIM115
            procs.append(subprocess.Popen(argv, env=env, cwd=root, stdout=log,
                                          stderr=subprocess.STDOUT, start_new_session=True))
        if not client.ready(60.0, subscribers):
            print(f"ERROR: {label} did not come up within 60 s (logs in {log_dir})")
            return None
        print(f"-- {label}")
        pids = [p.pid for p in procs]
        for rate, samples in rates:
            period_ms = 1e3 / rate
            e0 = _cpu_seconds([echo_pid])
            base = client.run(rate, echo_samples or samples, echo=True)
            echo_cpu = (_cpu_seconds([echo_pid]) - e0) / (WARMUP + (echo_samples or samples))
            cpu0 = _cpu_seconds(pids)
            chain = client.run(rate, samples, echo=False)
            cpu = (_cpu_seconds(pids) - cpu0) / (WARMUP + samples) * 1e3
            res.latency[rate], res.echo[rate], res.cpu_ms[rate] = chain, base, cpu
            print(f"{rate:5.0f} Hz  echo : {_stats(base, period_ms)}")
            print(f"{rate:5.0f} Hz  chain: {_stats(chain, period_ms)}")
            print(f"         CPU per sample: chain {cpu:.3f} ms ({cpu * rate / 1e3:.2f} of "
                  f"{os.cpu_count()} cores), echo {echo_cpu * 1e3:.3f} ms")
            lost = samples - chain.size
            if lost:
                print(f"         {lost} of {samples} samples got no valve command")
            if chain.size < 0.9 * samples:
                time.sleep(1.1)  # the nodes' 1 Hz health
                print(f"         counters: {client.counters()}")
        res.rss_mb = _rss_mb(pids)
        time.sleep(1.2)  # the nodes' 1 Hz health
        with client._lock:
            vc = dict(client.health.get("valve_controller", {}))
        if "deadline_misses" in vc:
            res.node_misses = (f"{vc['deadline_misses']} of {vc['steps_timed']} steps (max "
                               f"{int(vc['latency_max_us']) / 1e3:.3f} ms)")
            print(f"         the node's own deadline counter: {res.node_misses}")
        print(f"         memory: {' + '.join(f'{m:.0f}' for m in res.rss_mb)} MB "
              f"= {sum(res.rss_mb):.0f} MB")
        return res
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        with client._lock:
            client.health.clear()
        end = time.monotonic() + 10.0  # the next form must not see this one's endpoints
        while client.js_pub.get_subscription_count() and time.monotonic() < end:
            time.sleep(0.05)


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def _summary(results: dict[str, FormResult]) -> None:
    sep, comp = results.get(SEPARATE[0]), results.get(COMPOSED[0])
    if sep is None or comp is None:
        return
    print("-- goals (composed chain, baseline = three processes in this run)")
    for rate, _ in RATES:
        c, b, e = comp.latency[rate], sep.latency[rate], comp.echo[rate]
        if not c.size:
            continue
        med, p99, p999 = float(np.median(c)), _pct(c, 99), _pct(c, 99.9)
        ratio = p99 / _pct(e, 99)
        print(f"{rate:5.0f} Hz: median {med:.3f} ms (baseline {np.median(b):.3f}) "
              f"[< {GOAL_MEDIAN_MS:g}: {_verdict(med < GOAL_MEDIAN_MS)}]; p99 {p99:.3f} ms "
              f"(baseline {_pct(b, 99):.3f}) [< {GOAL_P99_MS:g}: {_verdict(p99 < GOAL_P99_MS)}]; "
              f"p99.9 {p999:.3f} ms (baseline {_pct(b, 99.9):.3f}) "
              f"[< {GOAL_P999_MS:g}: {_verdict(p999 < GOAL_P999_MS)}]")
        print(f"         p99 vs the echo's p99 {_pct(e, 99):.3f} ms: {ratio:.2f}x "
              f"[<= {GOAL_ECHO_RATIO:g}x: {_verdict(ratio <= GOAL_ECHO_RATIO)}]; CPU per step "
              f"{comp.cpu_ms[rate]:.3f} ms vs {sep.cpu_ms[rate]:.3f} ms: "
              f"{sep.cpu_ms[rate] / comp.cpu_ms[rate]:.1f}x lower "
              f"[>= {GOAL_CPU_RATIO:g}x: "
              f"{_verdict(sep.cpu_ms[rate] / comp.cpu_ms[rate] >= GOAL_CPU_RATIO)}]")
    rss = sum(comp.rss_mb)
    print(f"memory: control_chain {rss:.0f} MB vs three processes {sum(sep.rss_mb):.0f} MB "
          f"[< {GOAL_RSS_MB:g} MB: {_verdict(rss < GOAL_RSS_MB)}]")
    long = results.get("long")
    if long is not None:
        lat = long.latency[100.0]
        late = int(np.sum(lat > 10.0))
        print(f"long run at 100 Hz: {lat.size} samples, {late} later than 10 ms (node counter: "
              f"{long.node_misses or 'n/a'}) [none: {_verdict(late == 0)}]")


if __name__ == "__main__":
    raise SystemExit(main())
