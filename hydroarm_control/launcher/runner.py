"""Start the processes of a `LaunchPlan` and stop them cleanly (ROS-free).

Like `ros2 launch`: every node's output is printed line by line behind `[label]`; on SIGINT or
SIGTERM every process gets SIGINT, then SIGTERM after `sigterm_timeout`, then SIGKILL after
`sigkill_timeout` more (launch's defaults, 5 s each). A process that ends by itself is reported;
one marked `on_exit="shutdown"` stops the rest. The launcher ends when every process has, with
0 when each ended with 0 (or by our SIGINT/SIGTERM), else 1.

Children run in their own session, so a terminal's Ctrl-C reaches them once, from here.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from hydroarm_control.launcher.description import LaunchError, LaunchPlan, NodeProcess

SIGTERM_TIMEOUT_S = 5.0  # launch's sigterm_timeout
SIGKILL_TIMEOUT_S = 5.0  # launch's sigkill_timeout


def find_executable(node: NodeProcess) -> str:
    """The executable `ros2 run PKG EXEC` would run: lib/PKG of an ament prefix, else the bin
    directory of this Python (a venv's console scripts), else PATH."""
    candidates = [Path(p) / "lib" / node.package / node.executable
                  for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    candidates.append(Path(sys.executable).parent / node.executable)
    for path in candidates:
        if path.is_file() and os.access(path, os.X_OK):
            return str(path)
    found = shutil.which(node.executable)
    if found:
        return found
    raise LaunchError(f"{node.source}: executable {node.package}/{node.executable} not found "
                      "(is the package installed? `make setup`)")


@dataclass
class _Running:
    node: NodeProcess
    proc: subprocess.Popen[bytes]
    label: str
    reader: threading.Thread
    code: int | None = None


class Launcher:
    """Runs one plan; `run()` blocks until every process has ended."""

    def __init__(self, plan: LaunchPlan, out: IO[str] | None = None,
                 sigterm_timeout: float = SIGTERM_TIMEOUT_S,
                 sigkill_timeout: float = SIGKILL_TIMEOUT_S) -> None:
        self.plan = plan
        self.out = out if out is not None else sys.stdout
        self.sigterm_timeout = sigterm_timeout
        self.sigkill_timeout = sigkill_timeout
        self._lock = threading.Lock()
        self._running: list[_Running] = []
        self._stop_requested: float | None = None  # monotonic time of the first stop
        self._stopped_by_us = False

    def say(self, line: str) -> None:
        with self._lock:
            print(line, file=self.out, flush=True)

    def _pump(self, label: str, stream: IO[bytes]) -> None:
        for raw in iter(stream.readline, b""):
            self.say(f"[{label}] {raw.decode(errors='replace').rstrip()}")
        stream.close()

    def start(self) -> None:
        paths = [find_executable(n) for n in self.plan.nodes]  # all found, or none started
        labels: dict[str, int] = {}
        for node, path in zip(self.plan.nodes, paths, strict=True):
            base = node.label
            labels[base] = labels.get(base, 0) + 1
            cmd = node.command(path)
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True,
                                    env={**os.environ, "PYTHONUNBUFFERED": "1"})
            label = f"{base}-{proc.pid}" if labels[base] > 1 else base
            reader = threading.Thread(target=self._pump, args=(label, proc.stdout),
                                      daemon=True)
            reader.start()
            self._running.append(_Running(node, proc, label, reader))
            self.say(f"[hydroarm-launch] started {label} (pid {proc.pid}): {' '.join(cmd)}")

    def request_stop(self, why: str) -> None:
        if self._stop_requested is not None:
            return
        self._stop_requested = time.monotonic()
        self._stopped_by_us = True
        self.say(f"[hydroarm-launch] {why}: SIGINT to every process")
        self._signal_all(signal.SIGINT)

    def _signal_all(self, sig: signal.Signals) -> None:
        for r in self._running:
            if r.proc.poll() is None:
                try:
                    r.proc.send_signal(sig)
                except ProcessLookupError:
                    pass

    def run(self, should_stop: Callable[[], str | None] = lambda: None) -> int:
        """Supervise until every process has ended; `should_stop()` returning a reason starts
        the shutdown (the CLI's signal handler sets it)."""
        if not self._running:
            self.start()
        escalated: set[signal.Signals] = set()
        while True:
            why = should_stop()
            if why:
                self.request_stop(why)
            for r in self._running:
                if r.code is None and r.proc.poll() is not None:
                    r.code = r.proc.returncode
                    self.say(f"[hydroarm-launch] {r.label} exited with code {r.code}")
                    if r.node.shutdown_on_exit:
                        self.request_stop(f"{r.label} ended (on_exit=shutdown)")
            if all(r.code is not None for r in self._running):
                break
            if self._stop_requested is not None:
                waited = time.monotonic() - self._stop_requested
                if waited > self.sigterm_timeout and signal.SIGTERM not in escalated:
                    escalated.add(signal.SIGTERM)
                    self.say("[hydroarm-launch] still running after "
                             f"{self.sigterm_timeout:g} s: SIGTERM")
                    self._signal_all(signal.SIGTERM)
                if waited > self.sigterm_timeout + self.sigkill_timeout and \
                        signal.SIGKILL not in escalated:
                    escalated.add(signal.SIGKILL)
                    self.say("[hydroarm-launch] still running: SIGKILL")
                    self._signal_all(signal.SIGKILL)
            time.sleep(0.02)
        for r in self._running:
            r.reader.join(2.0)
        asked = (0, -signal.SIGINT, -signal.SIGTERM) if self._stopped_by_us else (0,)
        bad = [f"{r.label} ({r.code})" for r in self._running if r.code not in asked]
        if bad:
            self.say(f"[hydroarm-launch] ended with errors: {', '.join(bad)}")
            return 1
        return 0
