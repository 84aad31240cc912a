"""Shared pieces of the hydroarm node shells: parameters, clocks, health, logging, main().

- `ParamSpec` + `declare_parameters(node, specs)`: declared with descriptions and ranges (so
  `ros2 param describe` is useful), defaults from config/hydroarm.yaml (the callers pass them),
  validated at start-up; a bad value raises `ParameterError` naming the parameter, the value and
  what was expected, and `run_node` turns it into `ERROR: ...` and exit code 1. Integers given
  for floating-point parameters (`-p start_time_s:=10`) are accepted as floats.
- `lock_parameters(node)` (declare_parameters calls it): at run time `use_sim_time` and every
  read-only parameter are refused with the reason; only parameters declared `read_only=False`
  (flow_optimizer's `method`) may change.
- `ros_now_ns(node)`: the node clock (sim time with use_sim_time) in ns, None before the first
  /clock message.
- `steady_timer(node, period, callback)`: a wall-clock timer, whatever use_sim_time says
  (lock-step timeouts and the 1 Hz health are wall-time matters).
- `Health`: publishes the node's counters on /diagnostics at about 1 Hz.
- `run_node(factory, args)`: the Jazzy main(): init, spin until the node says it is done, clean
  shutdown on SIGINT/SIGTERM, exit codes.
"""

from __future__ import annotations

import gc
import math
import os
import re
import signal
import sys
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer

from hydroarm_control.chain.stamps import StampPolicy
from hydroarm_control.model.errors import ConfigError, HydroarmError
from hydroarm_control.safety import EnvelopeLimits, EnvelopeViolation, StateCheck
from hydroarm_msgs_py import qos, topics
from hydroarm_msgs_py.convert import ConversionError, JointSample, health_msg, seconds_to_ns

# A stamp this far [s] from the node clock means the clocks disagree (use_sim_time mismatch).
CLOCK_MISMATCH_S = 1000.0


class ParameterError(ConfigError):
    """A node parameter holds a bad value: names the parameter, the value and the expectation."""

    def __init__(self, node: str, name: str, value: object, expected: str) -> None:
        super().__init__(name, value, expected, source=f"node {node} parameter")


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter. `lo`/`hi` give a range (FloatingPointRange / IntegerRange for
    scalars, checked per element for arrays); `length` fixes an array's length; `choices` a
    string's allowed values (`choices_fn` when they are only known at run time)."""

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    length: int | None = None
    choices: Sequence[str] | None = None
    read_only: bool = True
    dynamic: bool = False  # several types allowed (validated by `validate`)
    validate: Callable[[Any], Any] | None = None  # extra check/convert; raise ValueError(expected)

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(description=self.description, read_only=self.read_only,
                                dynamic_typing=self.dynamic)
        extra = []
        if self.choices is not None:
            extra.append(f"one of: {', '.join(self.choices)}")
        if self.length is not None:
            extra.append(f"{self.length} values")
        if extra:
            d.additional_constraints = "; ".join(extra)
        if isinstance(self.default, bool) or self.lo is None or self.hi is None:
            return d
        if isinstance(self.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(self.lo),
                                                         to_value=float(self.hi), step=0.0)]
        elif isinstance(self.default, int):
            d.integer_range = [IntegerRange(from_value=int(self.lo), to_value=int(self.hi),
                                            step=1)]
        elif self.length is None and isinstance(self.default, (list, tuple)):
            d.additional_constraints = (d.additional_constraints + "; " if
                                        d.additional_constraints else "") + \
                f"each in [{self.lo}, {self.hi}]"
        return d

    def expected(self) -> str:
        if self.choices is not None:
            return f"one of {', '.join(self.choices)}"
        kind = _kind(self.default)
        if self.lo is not None or self.hi is not None:
            lo = "-inf" if self.lo is None else f"{self.lo:g}"
            hi = "inf" if self.hi is None else f"{self.hi:g}"
            kind += f" in [{lo}, {hi}]"
        if self.length is not None:
            kind = f"{self.length} values, each {kind}"
        return kind

    def check(self, value: Any) -> Any:
        """The validated value (floats for float parameters); ValueError(expected) if bad."""
        if self.validate is not None:
            return self.validate(value)
        if isinstance(self.default, bool):
            if not isinstance(value, bool):
                raise ValueError("true or false")
            return value
        if isinstance(self.default, str):
            if not isinstance(value, str) or not value:
                raise ValueError("a non-empty string")
            if self.choices is not None and value not in self.choices:
                raise ValueError(self.expected())
            return value
        if isinstance(self.default, (list, tuple)):
            if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
                raise ValueError(self.expected())
            items = [self._number(v) for v in value]
            if self.length is not None and len(items) != self.length:
                raise ValueError(self.expected())
            return items
        return self._number(value)

    def _number(self, value: Any) -> float | int:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(self.expected())
        integer = isinstance(self.default, int) and not isinstance(self.default, bool)
        if integer and isinstance(value, float):
            raise ValueError(self.expected())
        x: float | int = value if integer else float(value)
        if not math.isfinite(float(x)):
            raise ValueError(self.expected())
        if (self.lo is not None and x < self.lo) or (self.hi is not None and x > self.hi):
            raise ValueError(self.expected())
        return x


def _kind(default: Any) -> str:
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, int):
        return "an integer"
    if isinstance(default, float):
        return "a number"
    if isinstance(default, str):
        return "a string"
    if isinstance(default, (list, tuple)):
        return "a number"
    return type(default).__name__


def _coerce_overrides(node: Node, specs: Sequence[ParamSpec]) -> None:
    """Integers given for float parameters become floats (rclpy would refuse the type)."""
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        return
    for spec in specs:
        p = overrides.get(spec.name)
        if p is None:
            continue
        v = p.value
        if isinstance(spec.default, float) and isinstance(v, int) and not isinstance(v, bool):
            overrides[spec.name] = Parameter(spec.name, value=float(v))
        elif isinstance(spec.default, (list, tuple)) and spec.default and \
                isinstance(spec.default[0], float) and isinstance(v, (list, tuple)) and \
                all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            overrides[spec.name] = Parameter(spec.name, value=[float(x) for x in v])


def declare_parameters(node: Node, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """Declare and validate `specs`; returns name -> validated value (ParameterError if bad)."""
    from rclpy.exceptions import (
        InvalidParameterTypeException,
        InvalidParameterValueException,
    )

    _coerce_overrides(node, specs)
    values: dict[str, Any] = {}
    for spec in specs:
        default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
        try:
            param = node.declare_parameter(spec.name, default, spec.descriptor())
        except (InvalidParameterValueException, InvalidParameterTypeException) as err:
            raise ParameterError(node.get_name(), spec.name, _override(node, spec.name),
                                 spec.expected() + f" ({_short(err)})") from None
        value = param.value
        if isinstance(value, tuple):
            value = list(value)
        elif hasattr(value, "tolist"):
            value = value.tolist()
        try:
            values[spec.name] = spec.check(value)
        except ValueError as err:
            raise ParameterError(node.get_name(), spec.name, value, str(err)) from None
        if spec is PREFIX_SPEC:
            _check_prefix(node, values[spec.name])
    lock_parameters(node, [s.name for s in specs if not s.read_only])
    return values


# Why a run-time change of these is refused (issue 12): the reason goes back to the caller.
_UNSAFE_AT_RUN_TIME = {
    "use_sim_time": "use_sim_time cannot change at run time: the node's clock, every stamp it "
                    "writes and every age and timeout it checks depend on it (restart the node "
                    "with the other value)",
}


def lock_parameters(node: Node, writable: Sequence[str] = ()) -> None:
    """Refuse run-time changes of `use_sim_time` and of every parameter not in `writable`,
    with a reason (rclpy's own read-only check gives none for use_sim_time, which it declares
    writable). Call once the node has declared its parameters."""
    from rcl_interfaces.msg import SetParametersResult

    allowed = frozenset(writable)
    if getattr(node, "_hydroarm_locked", None) is not None:
        node._hydroarm_locked |= allowed  # type: ignore[attr-defined]
        return
    node._hydroarm_locked = set(allowed)  # type: ignore[attr-defined]

    def refuse(params: list[Parameter]) -> SetParametersResult:
        locked = node._hydroarm_locked  # type: ignore[attr-defined]
        for p in params:
            if p.name in locked or not node.has_parameter(p.name):
                continue  # writable, or being declared (rclpy runs this callback then too)
            why = _UNSAFE_AT_RUN_TIME.get(
                p.name, f"{p.name} is read at start-up only: a change at run time would not "
                        "take effect consistently (restart the node with the new value)")
            node.get_logger().warning(f"refused a run-time change of {p.name}: {why}")
            return SetParametersResult(successful=False, reason=why)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(refuse)


def _override(node: Node, name: str) -> object:
    p = getattr(node, "_parameter_overrides", {}).get(name)
    return p.value if p is not None else "<default>"


def _short(err: Exception) -> str:
    text = str(err).strip().splitlines()
    return text[-1] if text else type(err).__name__


def in_default_namespace(kwargs: dict[str, Any]) -> dict[str, Any]:
    """Node keyword arguments with the shipped namespace `/hydroarm` unless one is given.

    The topics are relative names, so they follow the node's namespace; a `__ns` remap
    (`ros2 run hydroarm planner --ros-args -r __ns:=/arm2`, a launch file's `namespace`)
    overrides this default, as rcl applies remaps after the namespace the code asks for."""
    kwargs.setdefault("namespace", topics.DEFAULT_NAMESPACE)
    return kwargs


def validate_prefix(value: Any) -> str:
    if not isinstance(value, str) or (value and (not value.startswith("/") or " " in value)):
        raise ValueError("empty, or the node's namespace (the parameter is retired)")
    return value.rstrip("/") or ("/" if value else "")


PREFIX_SPEC = ParamSpec("prefix", "",
                        "Retired: the topics follow the node's namespace (use -r __ns:=/arm2). "
                        "Accepted only empty or equal to the namespace, so old params files "
                        "still load.", validate=validate_prefix)


def _check_prefix(node: Node, value: str) -> None:
    """`prefix` once named the topics' namespace; a different value now would be ignored
    silently, so it is refused with the ROS way to say it."""
    ns = node.get_namespace()
    if value and value != ns:
        raise ParameterError(node.get_name(), "prefix", value,
                             f"empty or the node's namespace {ns}: `prefix` is retired, the "
                             f"topics follow the namespace; use --ros-args -r __ns:={value}")


# The input stamp check every chain node applies (hydroarm_control.chain.stamps).
STAMP_SPECS = (
    ParamSpec("stamp_max_future_s", 0.5,
              "Inputs stamped further than this [s] ahead of the node clock are rejected.",
              lo=0.0, hi=3600.0),
    ParamSpec("stamp_max_age_s", 1.0,
              "Inputs stamped older than this [s] by the node clock are rejected (0: off).",
              lo=0.0, hi=3600.0),
    ParamSpec("stamp_max_lead_s", 0.05,
              "Under use_sim_time inputs stamped further than this [s] ahead of the node clock "
              "are rejected (docs/lockstep.md, recovery rule).",
              lo=0.0, hi=3600.0),
)


def stamp_policy(p: Mapping[str, Any], sim_time: bool = False) -> StampPolicy:
    """The StampPolicy of a node's declared STAMP_SPECS parameters (`sim_time`: the node runs
    on the plant's step clock, so inputs beyond the lead are rejected)."""
    return StampPolicy(seconds_to_ns(p["stamp_max_future_s"]), seconds_to_ns(p["stamp_max_age_s"]),
                       max_lead_ns=seconds_to_ns(p["stamp_max_lead_s"]), reject_ahead=sim_time)


# ------------------------------------------------------------------------------------------
# Time


def sim_time_of(node: Node) -> bool:
    """The node's use_sim_time (it runs on the plant's /clock)."""
    return bool(node.get_parameter("use_sim_time").value)


def ros_now_ns(node: Node) -> int | None:
    """The node clock in ns (sim time under use_sim_time); None before any time is known."""
    ns = node.get_clock().now().nanoseconds
    return ns if ns > 0 else None


_STEADY = Clock(clock_type=ClockType.STEADY_TIME)


def steady_timer(node: Node, period: float, callback: Callable[[], None]) -> Timer:
    """A timer on the steady wall clock (not paused by sim time)."""
    return node.create_timer(period, callback, clock=_STEADY)


def steady_now() -> float:
    return _STEADY.now().nanoseconds * 1e-9


# ------------------------------------------------------------------------------------------
# Health on /diagnostics


class Health:
    """Publishes `values()` as the node's DiagnosticStatus on /diagnostics at `rate` Hz."""

    def __init__(self, node: Node, values: Callable[[], Mapping[str, Any]],
                 level: Callable[[], tuple[str, str]] | None = None, rate: float = 1.0) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self._node = node
        self._values = values
        self._level = level
        self._name = node.get_fully_qualified_name().lstrip("/") or node.get_name()
        self._pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name,  # global
                                          qos.profile(topics.DIAGNOSTICS))
        self._timer = steady_timer(node, 1.0 / rate, self.publish)

    def publish(self) -> None:
        level, message = self._level() if self._level is not None else ("ok", "running")
        stamp = self._node.get_clock().now().nanoseconds
        self._pub.publish(health_msg(max(stamp, 0), self._name, level,  # type: ignore[arg-type]
                                     message, self._values()))


def log_events(node: Node, events: list[str], *, warn: bool = False) -> None:
    """Print and clear a core's one-time event lines."""
    log = node.get_logger()
    for line in events:
        # rclpy's logger binds a severity to each call site: one call per severity.
        if warn:
            log.warning(line)
        else:
            log.info(line)
    events.clear()


class ClockMismatchWarner:
    """Warns once when input stamps are wildly off the node clock (use_sim_time mismatch)."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._warned = False

    def check(self, topic: str, stamp_ns: int, now_ns: int | None) -> None:
        if self._warned or now_ns is None:
            return
        if abs(stamp_ns - now_ns) > CLOCK_MISMATCH_S * 1e9:
            self._warned = True
            sim = self._node.get_parameter("use_sim_time").value
            self._node.get_logger().warning(
                f"{topic} stamps are {abs(stamp_ns - now_ns) * 1e-9:.0f} s from this node's "
                f"clock (use_sim_time={'true' if sim else 'false'}): every message is rejected. "
                "Run every node with the same use_sim_time (true with sim_plant).")


Reject = Callable[[str, ConversionError], None]  # (topic, why): count (and log) a rejection
T = TypeVar("T")


def receive(reject: Reject, topic: str, convert: Callable[..., T], *args: Any) -> T | None:
    """The receipt of one message: `convert(*args)` (a converter of hydroarm_msgs_py.convert,
    perhaps with checks), or None once a ConversionError has gone to `reject(topic, err)`
    (a core's `reject`: counted as rejected/<topic>/<reason>). Every subscription callback of
    the nodes starts with it, so a bad message never goes further than its receipt."""
    try:
        return convert(*args)
    except ConversionError as err:
        reject(topic, err)
        return None


class JointStateReceipt:
    """joint_states for a chain core: converted (`JointSample.from_msg`), a rejection given to
    `reject` (the core's), and the stamp compared with the node clock (`ClockMismatchWarner`).

    With `plausible` (planner, flow_optimizer) every joint state also passes the safety
    envelope's plausibility check (hydroarm_control.safety.StateCheck) before the core sees it:
    an implausible one is counted on the core as rejected/joint_states/<reason>, logged once per
    reason and never reaches the core, so it cannot take the stamp of the real one."""

    def __init__(self, node: Node, reject: Reject, plausible: bool = False) -> None:
        self._node = node
        self._reject = reject
        self.clock = ClockMismatchWarner(node)
        self._state_check: StateCheck | None = None
        self._logged: set[str] = set()
        if plausible:
            from hydroarm_control.model.config import load_config

            cfg = load_config()
            period = cfg.planner.control_period
            self._state_check = StateCheck(EnvelopeLimits.from_config(cfg),
                                           seconds_to_ns(5.0 * period), period)

    def receive(self, msg: Any, names: Sequence[str], now_ns: int | None
                ) -> JointSample | None:
        """The JointSample of `msg`, or None once rejected."""
        sample = receive(self._rejected, "joint_states", self._convert, msg, names)
        if sample is None:
            return None
        if self._state_check is not None:
            self._state_check.commit(sample.stamp_ns, sample.position)
        self.clock.check("joint_states", sample.stamp_ns, now_ns)
        return sample

    def _convert(self, msg: Any, names: Sequence[str]) -> JointSample:
        sample = JointSample.from_msg(msg, names)
        if self._state_check is not None:
            self._state_check.check(sample.stamp_ns, sample.position, sample.velocity)
        return sample

    def _rejected(self, topic: str, err: ConversionError) -> None:
        self._reject(topic, err)
        if isinstance(err, EnvelopeViolation) and err.reason not in self._logged:
            self._logged.add(err.reason)
            self._node.get_logger().warning(
                f"{topic} rejected by the safety envelope ({err.reason}): {err.detail}; "
                "not used (logged once per reason, counted)")


# ------------------------------------------------------------------------------------------
# main()


def make_executor(context: Any = None) -> Any:
    """rclpy's C++ EventsExecutor (a fraction of the Python executor's per-callback cost, which
    is most of a lock-step's wall time); HYDROARM_EXECUTOR=single selects the classic one."""
    if os.environ.get("HYDROARM_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor(context=context)
        except (ImportError, AttributeError):
            pass
    return SingleThreadedExecutor(context=context)


class ShutdownSignals:
    """SIGINT/SIGTERM for `run_node`: the spin ends *between* callbacks, never inside one.

    rclpy's own handler shuts the context down at once, from another thread, so a callback
    that is publishing at that moment failed with "publisher's context is invalid" and a
    traceback. Here the first signal only sets `received`; the loop stops after the current
    callback, `close()` runs with ROS still up (the valve controller can still send null
    valves), then the node and the context go. A signal while the node is still being built,
    a SIGTERM after an earlier signal, or a third signal interrupts at once (KeyboardInterrupt,
    caught by `run_node`). SIGUSR1 prints every thread's stack (faulthandler), for a node that
    does not stop.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: int | None = None
        self.count = 0
        self.building = True
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> ShutdownSignals:
        import faulthandler

        for sig in self.SIGNALS:
            self._previous[sig] = signal.signal(sig, self._handle)
        faulthandler.register(signal.SIGUSR1, all_threads=True)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, frame: object) -> None:
        self.count += 1
        earlier = self.received is not None
        self.received = signum
        # ros2 launch on Ctrl-C: the terminal's SIGINT and launch's own reach the node together,
        # so a second SIGINT is not yet an order to hurry; a SIGTERM after a first signal
        # (a launcher's escalation after its timeout) or a third signal is
        if self.building or self.count >= 3 or (earlier and signum == signal.SIGTERM):
            raise KeyboardInterrupt


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Create the node, spin it until SIGINT/SIGTERM or until it finishes; 0 on a clean exit.

    A node ends the spin by setting `finished = True` (and `exit_code`); `close()`, if it has
    one, runs before `destroy_node()`, with ROS still up after a signal (`ShutdownSignals`).
    Nodes in its `companions` (control_chain: the optimizer and controller next to the planner)
    are spun by the same executor, closed first and destroyed with it. A HydroarmError while
    building the node (a bad parameter) prints `ERROR: ...` and returns 1. SIGINT and SIGTERM
    end the node with 0 and no traceback.
    """
    from rclpy.signals import SignalHandlerOptions

    argv, params_file = node_targeted_params(list(sys.argv if args is None else args))
    with ShutdownSignals() as signals:
        try:
            rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        finally:
            if params_file is not None:
                os.unlink(params_file)  # rcl has read it
        return _spin(factory, signals)


_NODE_PARAM = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*):([A-Za-z_][A-Za-z0-9_.]*):=(.*)$")


def node_targeted_params(argv: list[str]) -> tuple[list[str], str | None]:
    """`-p NODE:NAME:=VALUE` for a node in a namespace, which rcl matches only in the root
    namespace: rewritten into a params file section `/**/NODE` (any namespace), so
    `control_chain --ros-args -p flow_optimizer:method:=optimal -r __ns:=/arm2` still reaches
    /arm2/flow_optimizer. Returns the new argv and the file to delete after rclpy.init."""
    import tempfile

    import yaml

    out: list[str] = []
    sections: dict[str, dict[str, Any]] = {}
    it = iter(argv)
    for arg in it:
        if arg in ("-p", "--param"):
            value = next(it, None)
            m = _NODE_PARAM.match(value or "")
            if m is not None:
                node, name, raw = m.groups()
                sections.setdefault(f"/**/{node}", {})[name] = yaml.safe_load(raw or "''")
                continue
            out.append(arg)
            if value is not None:
                out.append(value)
        else:
            out.append(arg)
    if not sections:
        return argv, None
    fd, path = tempfile.mkstemp(prefix="hydroarm_params_", suffix=".yaml")
    with os.fdopen(fd, "w") as f:
        yaml.safe_dump({k: {"ros__parameters": v} for k, v in sections.items()}, f)
    if "--ros-args" not in out:
        out.append("--ros-args")
    out += ["--params-file", path]
    return out, path


def _spin(factory: Callable[[], Node], signals: ShutdownSignals) -> int:
    node: Node | None = None
    executor = make_executor()
    code = 0
    try:
        try:
            node = factory()
        except HydroarmError as err:
            print(f"ERROR: {err}", file=sys.stderr)
            return 1
        signals.building = False
        companions = tuple(getattr(node, "companions", ()))  # more nodes of one process
        executor.add_node(node)
        for other in companions:
            executor.add_node(other)
        # Everything built so far (modules, the model, Pinocchio, message types) lives for the
        # node's lifetime: freezing it keeps the garbage collector's full collections, which
        # otherwise walk all of it, short on the control path.
        gc.collect()
        gc.freeze()
        errors = 0
        while (signals.received is None and rclpy.ok()
               and not getattr(node, "finished", False)):
            try:
                executor.spin_once(timeout_sec=0.1)
            except (KeyboardInterrupt, ExternalShutdownException):
                raise
            except Exception:  # noqa: BLE001  a bug in one callback must not kill the node
                errors += 1
                if errors <= 5 or errors % 1000 == 0:
                    node.get_logger().error(
                        f"callback failed ({errors} so far); the node keeps running:\n"
                        f"{traceback.format_exc()}")
        code = 0 if signals.received is not None else int(getattr(node, "exit_code", 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except HydroarmError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        code = 1
    finally:
        try:
            executor.shutdown(timeout_sec=1.0)
            if node is not None:
                others = tuple(getattr(node, "companions", ()))
                for each in (*others, node):  # the valve controller's null goes out first
                    closer = getattr(each, "close", None)
                    if callable(closer):
                        try:
                            closer()
                        except Exception as err:  # noqa: BLE001  shutting down: report it
                            print(f"warning: {each.get_name()}: close() failed: {err}",
                                  file=sys.stderr)
                for other in others:
                    other.destroy_node()
                node.destroy_node()
        except KeyboardInterrupt:  # told again to hurry: leave the rest of the clean-up
            pass
        finally:
            rclpy.try_shutdown()
    return code
