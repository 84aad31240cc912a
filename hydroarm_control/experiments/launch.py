"""Start the node graph of one run as separate processes, wait for the plant, stop cleanly.

One run = bag_recorder, target_generator, the chain (control_chain, or planner, flow_optimizer and
valve_controller) and sim_plant, each the installed executable next to the current interpreter
(`sys.executable`'s bin dir), with `--ros-args -p use_sim_time:=true -p ...`, all on a
ROS_DOMAIN_ID of the run's own and loopback only (`run_environment`: the Fast DDS profile
config/fastdds_loopback.xml, every socket on 127.0.0.1). The
recorder starts first and the plant last; the plant waits for its subscribers
(`wait_for_subscribers`) so no step is lost, runs in lock-step on sim time for `duration_s` and
exits; then every other node gets SIGINT (the recorder last, so it closes the bag after the final
messages). Any process that dies early, a non-zero plant exit or a wall-clock timeout stops the
run with `RunFailed`, which carries the stderr tail.

This module starts processes only; which parameters each node gets is `graph.py`'s job.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from hydroarm_control.experiments.loopback import loopback_environment
from hydroarm_control.model.errors import HydroarmError

ParamValue = bool | int | float | str | Sequence[float] | Sequence[int] | Sequence[str]

# Domains 1..100 are safe on Linux (DDS port arithmetic stays below the ephemeral range).
_DOMAIN_LO, _DOMAIN_HI = 1, 100


class RunFailed(HydroarmError):
    """A run could not complete; the message names the process and quotes its stderr tail."""

    def __init__(self, message: str, *, node: str = "", stderr_tail: str = "") -> None:
        self.node = node
        self.stderr_tail = stderr_tail
        text = message if not stderr_tail else f"{message}\n--- stderr of {node} (tail) ---\n" \
                                                f"{stderr_tail.rstrip()}\n---"
        super().__init__(text)


@dataclass(frozen=True)
class NodeSpec:
    """One process: an executable of the venv and its ROS parameters (`-p name:=value`)."""

    executable: str
    parameters: Mapping[str, ParamValue] = field(default_factory=dict)

    def argv(self, bin_dir: Path) -> list[str]:
        args = [str(bin_dir / self.executable), "--ros-args"]
        for key, value in self.parameters.items():
            args += ["-p", f"{key}:={format_param(value)}"]
        return args


@dataclass(frozen=True)
class LaunchPlan:
    """The processes of one run. `plant` is the executable whose exit ends the run; `recorder`
    the one stopped last. Both must be in `nodes`; nodes start in order."""

    label: str
    nodes: tuple[NodeSpec, ...]
    plant: str
    recorder: str
    log_dir: Path
    timeout: float  # wall-clock limit of the whole run [s]


@dataclass(frozen=True)
class LaunchResult:
    label: str
    wall_time: float  # [s] from the first start to the last exit
    domain_id: int
    return_codes: Mapping[str, int]
    stop_time: float = 0.0  # [s] from the plant's exit to the last process gone


def format_param(value: ParamValue) -> str:
    """A value as `ros2 run --ros-args -p` parses it (YAML): true/false, numbers, [a, b]."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)
        return text if any(c in text for c in ".eEn") else text + ".0"
    if isinstance(value, str):
        # The value is parsed as YAML: quote it when YAML would read it as anything but itself
        # (JSON objects, "true", numbers, empty strings stay strings).
        try:
            plain = yaml.safe_load(value) == value and value != ""
        except yaml.YAMLError:
            plain = False
        return value if plain else "'" + value.replace("'", "''") + "'"
    return "[" + ", ".join(format_param(v) for v in value) + "]"


def venv_bin_dir() -> Path:
    """The bin directory of the running interpreter (the venv's, where the executables are)."""
    return Path(sys.executable).parent


def check_executables(names: Sequence[str], bin_dir: Path) -> None:
    missing = [n for n in names if not os.access(bin_dir / n, os.X_OK)]
    if missing:
        raise RunFailed(f"executables not found in {bin_dir}: {', '.join(missing)} "
                        "(run `make setup` to install the package into the venv)")


class DomainAllocator:
    """Hands out ROS_DOMAIN_IDs in 1..100, a fresh one per run, avoiding the caller's own and
    those another job on this machine holds.

    A run's domain is reserved machine-wide by an exclusive flock on `lock_dir`/<id>.lock
    (default: the temp dir's hydroarm-ros-domains), held until `release` or until this process
    ends, and a domain where DDS participants already run (`domain_in_use`: a test process, a
    shell, a job without the lock) is skipped: two graphs on one domain take each other's
    stamps, and a chain that took the other run's rejects its own plant's step 0 as older
    ("stamp_past") for ever. The caller's own domain is avoided.
    """

    def __init__(self, seed: int | None = None, avoid: Sequence[int] = (),
                 lock_dir: Path | None = None) -> None:
        base = seed if seed is not None else os.getpid() * 13
        self._next = base
        self._avoid = set(avoid)
        own = os.environ.get("ROS_DOMAIN_ID", "")
        if own.isdigit():
            self._avoid.add(int(own))
        self._lock_dir = lock_dir if lock_dir is not None else \
            Path(tempfile.gettempdir()) / "hydroarm-ros-domains"
        self._held: dict[int, int] = {}  # domain -> file descriptor holding its lock

    def allocate(self) -> int:
        span = _DOMAIN_HI - _DOMAIN_LO + 1
        for _ in range(span):
            domain = _DOMAIN_LO + self._next % span
            self._next += 1
            if domain not in self._avoid:
                self._avoid.add(domain)
                if self._reserve(domain):
                    if not domain_in_use(domain):
                        return domain
                    self.release(domain)
        raise RunFailed("no free ROS_DOMAIN_ID left in 1..100 for this job")

    def release(self, domain: int) -> None:
        """Let other jobs have `domain` again (this allocator never hands it out twice)."""
        fd = self._held.pop(domain, None)
        if fd is not None:
            os.close(fd)  # closing drops the flock

    def _reserve(self, domain: int) -> bool:
        try:
            self._lock_dir.mkdir(parents=True, exist_ok=True)
            fd = os.open(self._lock_dir / f"{domain}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        except OSError:
            return True  # no lock directory (read-only temp): run unreserved, as before
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            return False  # another job's run is on it
        self._held[domain] = fd
        return True


def domain_in_use(domain: int, participants: int = 10) -> bool:
    """Whether a DDS participant of this machine is on `domain`: one of the first
    `participants` metatraffic unicast ports of the RTPS port mapping (7400 + 250 domain + 10
    + 2 participant, what Fast DDS and Cyclone DDS bind exclusively) is taken."""
    for participant in range(participants):
        port = 7410 + 250 * domain + 2 * participant
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return True
    return False


def run_environment(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """The environment of a run's processes: loopback-only DDS on its own domain
    (`loopback.loopback_environment`: config/fastdds_loopback.xml with rmw_fastrtps_cpp)."""
    env = loopback_environment(base)  # the Fast DDS loopback profile, no static peers
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def tail(path: Path, lines: int = 25) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""
    return "\n".join(text.splitlines()[-lines:])


@dataclass
class _Proc:
    spec: NodeSpec
    popen: subprocess.Popen[bytes]
    stderr_path: Path


def launch(plan: LaunchPlan, *, domain_id: int, bin_dir: Path | None = None,
           base_env: Mapping[str, str] | None = None, poll: float = 0.05,
           stop_timeout: float = 15.0,
           on_start: Callable[[str], None] | None = None) -> LaunchResult:
    """Run `plan` to completion (see the module docstring). Raises RunFailed."""
    bins = bin_dir if bin_dir is not None else venv_bin_dir()
    check_executables([n.executable for n in plan.nodes], bins)
    names = [n.executable for n in plan.nodes]
    if plan.plant not in names or plan.recorder not in names:
        raise RunFailed(f"{plan.label}: plan must contain {plan.plant} and {plan.recorder}")
    if plan.log_dir.exists():
        shutil.rmtree(plan.log_dir)
    plan.log_dir.mkdir(parents=True)
    env = run_environment(domain_id, base_env)
    procs: list[_Proc] = []
    start = time.monotonic()
    try:
        for spec in plan.nodes:
            out = plan.log_dir / f"{spec.executable}.out"
            err = plan.log_dir / f"{spec.executable}.err"
            argv = spec.argv(bins)
            (plan.log_dir / f"{spec.executable}.cmd").write_text(" ".join(argv) + "\n")
            with open(out, "wb") as fo, open(err, "wb") as fe:
                popen = subprocess.Popen(argv, stdout=fo, stderr=fe, stdin=subprocess.DEVNULL,
                                         env=env, start_new_session=True)
            procs.append(_Proc(spec, popen, err))
            if on_start is not None:
                on_start(spec.executable)
        plant = next(p for p in procs if p.spec.executable == plan.plant)
        while plant.popen.poll() is None:
            for p in procs:
                if p is not plant and p.popen.poll() is not None:
                    raise RunFailed(
                        f"{plan.label}: {p.spec.executable} exited with code "
                        f"{p.popen.returncode} before {plan.plant} finished",
                        node=p.spec.executable, stderr_tail=tail(p.stderr_path))
            if time.monotonic() - start > plan.timeout:
                raise RunFailed(
                    f"{plan.label}: {plan.plant} did not finish within {plan.timeout:.0f} s "
                    "wall time (is a node stuck or not matched? see its stderr)",
                    node=plan.plant, stderr_tail=tail(plant.stderr_path))
            time.sleep(poll)
        if plant.popen.returncode != 0:
            raise RunFailed(f"{plan.label}: {plan.plant} exited with code "
                            f"{plant.popen.returncode}", node=plan.plant,
                            stderr_tail=tail(plant.stderr_path))
        plant_done = time.monotonic()
        # Stop the chain first (all at once), the recorder last so it sees everything.
        chain = [p for p in procs if p.spec.executable != plan.recorder and p is not plant]
        recorder = next(p for p in procs if p.spec.executable == plan.recorder)
        _stop_all(chain, stop_timeout)
        _stop_all([recorder], stop_timeout)
        if recorder.popen.returncode not in (0, -signal.SIGINT, 128 + signal.SIGINT):
            raise RunFailed(f"{plan.label}: {plan.recorder} exited with code "
                            f"{recorder.popen.returncode} on SIGINT (bag may be incomplete)",
                            node=plan.recorder, stderr_tail=tail(recorder.stderr_path))
        return LaunchResult(plan.label, time.monotonic() - start, domain_id,
                            {p.spec.executable: int(p.popen.returncode) for p in procs},
                            stop_time=time.monotonic() - plant_done)
    finally:
        for p in procs:  # on any failure (or Ctrl-C) leave nothing running
            if p.popen.poll() is None:
                _stop(p, 3.0)


def _stop_all(procs: Sequence[_Proc], timeout: float) -> None:
    """SIGINT to every process at once, then SIGTERM / SIGKILL to those still running, each
    escalation after `timeout`/3 (so a stop costs the slowest process, not the sum)."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [p for p in procs if p.popen.poll() is None]
        if not alive:
            return
        for p in alive:
            try:
                p.popen.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + max(timeout / 3.0, 0.5)
        for p in alive:
            try:
                p.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass


def _stop(p: _Proc, timeout: float) -> None:
    """SIGINT, then SIGTERM, then SIGKILL, each given `timeout`/3 to work."""
    if p.popen.poll() is not None:
        return
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        try:
            p.popen.send_signal(sig)
        except ProcessLookupError:
            return
        try:
            p.popen.wait(timeout=max(timeout / 3.0, 0.5))
            return
        except subprocess.TimeoutExpired:
            continue
