"""Test harness for the node graph: an in-process executor, a probe node, subprocess chains.

- `RosSession`: rclpy on its own Context with the nodes' executor spinning in a background
  thread; `add(node)` spins a node under test, `probe()` gives a `Probe` that records messages.
- `Probe`: subscribe to topics (records (receipt time, msg)), publish, `wait_until(pred)`.
- `Chain`: the installed executables as subprocesses on a fresh loopback domain
  (`test.ros_env.fresh_domain_environment()`), each with its own parameters; logs kept for
  failure messages; SIGINT on exit.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from hydroarm_control.nodes.common import make_executor
from hydroarm_msgs_py import qos, topics
from test.ros_env import fresh_domain_environment

BIN = Path(sys.executable).parent


class Probe:
    """A node that records every message of the topics it subscribes to."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self._lock = threading.Lock()
        self.messages: dict[str, list[tuple[float, Any]]] = {}
        self._pubs: dict[str, Any] = {}

    def subscribe(self, topic: topics.Topic | str, msg_type: type, prefix: str = "/hydroarm",
                  qos_class: str | None = None) -> str:
        name = topic.resolve(prefix) if isinstance(topic, topics.Topic) else topic
        profile = qos.profile(topic) if isinstance(topic, topics.Topic) else \
            qos.profile(qos_class or "reliable")
        self.messages.setdefault(name, [])

        def record(msg: Any, name: str = name) -> None:
            with self._lock:
                self.messages[name].append((time.monotonic(), msg))

        self.node.create_subscription(msg_type, name, record, profile)
        return name

    def publisher(self, topic: topics.Topic | str, msg_type: type, prefix: str = "/hydroarm"
                  ) -> Any:
        name = topic.resolve(prefix) if isinstance(topic, topics.Topic) else topic
        if name not in self._pubs:
            profile = qos.profile(topic) if isinstance(topic, topics.Topic) else \
                qos.profile("reliable")
            self._pubs[name] = self.node.create_publisher(msg_type, name, profile)
        return self._pubs[name]

    def get(self, name: str) -> list[Any]:
        with self._lock:
            return [m for _, m in self.messages.get(name, [])]

    def timed(self, name: str) -> list[tuple[float, Any]]:
        with self._lock:
            return list(self.messages.get(name, []))

    def clear(self, name: str | None = None) -> None:
        with self._lock:
            for key in ([name] if name else list(self.messages)):
                self.messages[key] = []

    def wait_until(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            time.sleep(0.01)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def wait_for_subscribers(self, name: str, n: int = 1, timeout: float = 10.0) -> None:
        pub = self._pubs[name]
        self.wait_until(lambda: pub.get_subscription_count() >= n, timeout,
                        f"{n} subscriber(s) on {name}")

    def wait_for_publishers(self, name: str, n: int = 1, timeout: float = 10.0) -> None:
        self.wait_until(lambda: self.node.count_publishers(name) >= n, timeout,
                        f"{n} publisher(s) on {name}")


class RosSession:
    """rclpy on a private Context, spun by an executor in a background thread."""

    def __init__(self, domain_id: int | None = None) -> None:
        if domain_id is None:  # a domain of its own, so nothing else on the machine interferes
            domain_id = int(quiet_domain_environment()["ROS_DOMAIN_ID"])
        self.domain_id = domain_id
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        # The nodes' own executor (rclpy's C++ EventsExecutor): a Python executor falls behind
        # a 100 Hz loop with a probe on five topics.
        self.executor = make_executor(self.context)
        self.nodes: list[Node] = []
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:  # noqa: BLE001  (shutdown races end the thread)
            pass

    def kwargs(self, **params: Any) -> dict[str, Any]:
        """Node constructor kwargs: this session's context and parameter overrides."""
        return {"context": self.context,
                "parameter_overrides": [Parameter(k, value=v) for k, v in params.items()]}

    def add(self, node: Node) -> Node:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def probe(self, name: str = "probe") -> Probe:
        node = Node(name, context=self.context)
        self.add(node)
        return Probe(node)

    def close(self) -> None:
        self.context.try_shutdown()
        self._thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        for node in self.nodes:
            node.destroy_node()


@contextmanager
def ros_session(domain_id: int | None = None) -> Iterator[RosSession]:
    session = RosSession(domain_id)
    try:
        yield session
    finally:
        session.close()


# ------------------------------------------------------------------------------------------
# Subprocesses


def param_arg(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(param_arg(v) for v in value) + "]"
    return str(value)


def quiet_domain_environment(tries: int = 10, listen: float = 0.7) -> dict[str, str]:
    """`fresh_domain_environment()`, skipping domains where other participants already talk
    (other test processes on this machine pick domains from the same 1..100)."""
    env = fresh_domain_environment()
    for _ in range(tries):
        ctx = Context()
        rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
        try:
            node = Node("domain_probe", context=ctx)
            time.sleep(listen)
            others = [n for n in node.get_node_names() if n != "domain_probe"]
            node.destroy_node()
        finally:
            ctx.try_shutdown()
        if not others:
            return env
        env = fresh_domain_environment()
    return env


class Chain:
    """Executables as subprocesses on one fresh, quiet loopback domain."""

    def __init__(self, log_dir: Path, env: Mapping[str, str] | None = None) -> None:
        self.env = dict(env) if env is not None else quiet_domain_environment()
        self.env["PYTHONUNBUFFERED"] = "1"
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}

    @property
    def domain(self) -> int:
        return int(self.env["ROS_DOMAIN_ID"])

    def start(self, executable: str, params: Mapping[str, Any] | None = None,
              name: str | None = None, ros_args: Sequence[str] = ()) -> subprocess.Popen[bytes]:
        """Start `executable`; `ros_args` go after the -p options (e.g. -r __ns:=/arm2)."""
        argv = [str(BIN / executable), "--ros-args"]
        for k, v in (params or {}).items():
            argv += ["-p", f"{k}:={param_arg(v)}"]
        argv += list(ros_args)
        key = name or executable
        log = open(self.log_dir / f"{key}.log", "wb")  # noqa: SIM115  (closed with the process)
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=self.env,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        log.close()
        self.procs[key] = proc
        return proc

    def log(self, key: str) -> str:
        path = self.log_dir / f"{key}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def logs(self) -> str:
        return "\n".join(f"--- {k} ---\n{self.log(k)[-3000:]}" for k in self.procs)

    def alive(self, key: str) -> bool:
        return self.procs[key].poll() is None

    def wait(self, key: str, timeout: float) -> int:
        try:
            return self.procs[key].wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{key} did not exit within {timeout} s\n{self.logs()}") \
                from None

    def stop(self, key: str, timeout: float = 10.0) -> int | None:
        proc = self.procs[key]
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
                return None
        return proc.returncode

    def stop_all(self) -> dict[str, int | None]:
        return {k: self.stop(k) for k in list(self.procs)}


@contextmanager
def chain(log_dir: Path) -> Iterator[Chain]:
    c = Chain(log_dir)
    try:
        yield c
    finally:
        c.stop_all()
