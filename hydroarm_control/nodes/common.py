"""Shared pieces of the hydroarm node shells: parameters, clocks, health, logging, main().

- `declare_parameters(node, specs)`: the ParamSpecs of the node's schema entries
  (config/parameters.yaml through `hydroarm_control.nodes.parameters`) declared with their
  descriptions and ranges (so `ros2 param describe` is useful), by public rclpy API only; a bad
  value raises `ParameterError` naming the parameter, the value and what was expected, and
  `run_node` turns it into `ERROR: ...` and exit code 1. Integers given for floating-point
  parameters (`-p start_time_s:=10`) are accepted as floats.
- `lock_parameters(node)` (declare_parameters calls it): at run time `use_sim_time` and every
  read-only parameter are refused with the reason; a writable one (flow_optimizer's `method`)
  is checked against its spec in the on-set callback, and the node applies it in a post-set
  callback.
- `receive(reject, topic, convert, *args)`: the receipt of every subscribed message (convert,
  or count the rejection and return None); `JointStateReceipt` adds the safety envelope's
  plausibility check and the clock-mismatch warning for joint_states.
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
import os
import re
import signal
import sys
import traceback
from collections.abc import Callable, Mapping, Sequence
from typing import Any, NoReturn, TypeVar

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer

from hydroarm_base.errors import HydroarmError, InputRejected
from hydroarm_control.chain.stamps import StampPolicy
from hydroarm_control.model.config import HydroarmConfig
from hydroarm_control.nodes.parameters import (
    InvalidParameterValue,
    ParameterError,
    ParamSpec,
)
from hydroarm_control.safety import EnvelopeLimits, EnvelopeViolation, StateCheck
from hydroarm_msgs_py import qos, topics
from hydroarm_msgs_py.convert import JointSample, health_msg, seconds_to_ns

# A stamp this far [s] from the node clock means the clocks disagree (use_sim_time mismatch).
CLOCK_MISMATCH_S = 1000.0


def declare_parameters(node: Node, specs: Sequence[ParamSpec]) -> dict[str, Any]:
    """Declare and validate `specs`; returns name -> validated value (ParameterError if bad).

    Public rclpy API only: `declare_parameter` with the spec's descriptor (the override, if
    any, wins). An override of another number type (an integer for a floating-point
    parameter) fails that declaration; it is then read through a dynamically typed one and the
    parameter gets its type and descriptor back by `set_descriptor` with the converted value.
    Afterwards the writable ones are checked on every set (`lock_parameters`)."""
    values: dict[str, Any] = {}
    for spec in specs:
        values[spec.name] = _declare(node, spec)
        if spec.name == PREFIX_NAME:
            _check_prefix(node, values[spec.name])
    lock_parameters(node, {s.name: s for s in specs if not s.read_only})
    return values


def _declare(node: Node, spec: ParamSpec) -> Any:
    from rclpy.exceptions import (
        InvalidParameterTypeException,
        InvalidParameterValueException,
    )

    default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
    # rclpy takes the type of an empty list for a byte array, and then refuses a list of
    # strings given for it: an empty default is declared by its type (unset unless given).
    typed_empty = default == [] and spec.validate is not None and \
        spec.descriptor().type == Parameter.Type.STRING_ARRAY.value
    try:
        if typed_empty:
            given = node.declare_parameter(spec.name, Parameter.Type.STRING_ARRAY,
                                           spec.descriptor()).value
            value = [] if given is None else _plain(given)
        else:
            value = _plain(node.declare_parameter(spec.name, default, spec.descriptor()).value)
    except (InvalidParameterTypeException, InvalidParameterValueException):
        # Read what was given (another type, or outside the descriptor's range) through a
        # declaration that takes any value, so the error can name it.
        loose = spec.descriptor()
        loose.dynamic_typing, loose.read_only = True, False
        loose.floating_point_range, loose.integer_range = [], []
        given = _plain(node.declare_parameter(spec.name, default, loose).value)
        coerced = spec.coerce(given)
        if coerced is None:
            _raise(node, spec, given, spec.expected())
        value = _checked(node, spec, coerced)
        typed = spec.descriptor()
        typed.type = Parameter.Type.from_parameter_value(coerced).value
        node.set_descriptor(spec.name, typed,
                            Parameter(spec.name, value=coerced).get_parameter_value())
        return value
    return _checked(node, spec, value)


def _checked(node: Node, spec: ParamSpec, value: Any) -> Any:
    try:
        return spec.check(value)
    except InvalidParameterValue as err:
        _raise(node, spec, value, err.expected)


def _raise(node: Node, spec: ParamSpec, value: Any, expected: str) -> NoReturn:
    raise ParameterError(node.get_name(), spec.name, value, expected) from None


def _plain(value: Any) -> Any:
    """A parameter value as plain Python (rclpy gives arrays as array.array / numpy)."""
    if isinstance(value, tuple):
        return list(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


# Why a run-time change of these is refused (issue 12): the reason goes back to the caller.
_UNSAFE_AT_RUN_TIME = {
    "use_sim_time": "use_sim_time cannot change at run time: the node's clock, every stamp it "
                    "writes and every age and timeout it checks depend on it (restart the node "
                    "with the other value)",
}


def lock_parameters(node: Node, writable: Mapping[str, ParamSpec] | Sequence[str] = ()) -> None:
    """Refuse run-time changes of `use_sim_time` and of every parameter not in `writable`,
    with a reason (rclpy's own read-only check gives none for use_sim_time, which it declares
    writable), and check a writable one's new value against its ParamSpec (given a mapping):
    validation here, in the on-set callback; the node applies an accepted value in a post-set
    callback (`add_post_set_parameters_callback`). Call once the node has declared its
    parameters."""
    from rcl_interfaces.msg import SetParametersResult

    specs = dict(writable) if isinstance(writable, Mapping) else {}
    allowed = frozenset(writable)
    if getattr(node, "_hydroarm_locked", None) is not None:
        node._hydroarm_locked |= allowed  # type: ignore[attr-defined]
        node._hydroarm_specs.update(specs)  # type: ignore[attr-defined]
        return
    node._hydroarm_locked = set(allowed)  # type: ignore[attr-defined]
    node._hydroarm_specs = specs  # type: ignore[attr-defined]

    def refuse(params: list[Parameter]) -> SetParametersResult:
        locked = node._hydroarm_locked  # type: ignore[attr-defined]
        checks = node._hydroarm_specs  # type: ignore[attr-defined]
        for p in params:
            if not node.has_parameter(p.name):
                continue  # being declared (rclpy runs this callback then too)
            if p.name in locked:
                spec = checks.get(p.name)
                if spec is None:
                    continue
                try:
                    spec.check(_plain(p.value))
                except InvalidParameterValue as err:
                    return SetParametersResult(
                        successful=False, reason=f"{p.name} = {p.value!r}: expected "
                                                 f"{err.expected}")
                continue
            why = _UNSAFE_AT_RUN_TIME.get(
                p.name, f"{p.name} is read at start-up only: a change at run time would not "
                        "take effect consistently (restart the node with the new value)")
            node.get_logger().warning(f"refused a run-time change of {p.name}: {why}")
            return SetParametersResult(successful=False, reason=why)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(refuse)


def in_default_namespace(kwargs: dict[str, Any]) -> dict[str, Any]:
    """Node keyword arguments with the shipped namespace `/hydroarm` unless one is given.

    The topics are relative names, so they follow the node's namespace; a `__ns` remap
    (`ros2 run hydroarm planner --ros-args -r __ns:=/arm2`, a launch file's `namespace`)
    overrides this default, as rcl applies remaps after the namespace the code asks for."""
    kwargs.setdefault("namespace", topics.DEFAULT_NAMESPACE)
    return kwargs


PREFIX_NAME = "prefix"


def _check_prefix(node: Node, value: str) -> None:
    """`prefix` once named the topics' namespace; a different value now would be ignored
    silently, so it is refused with the ROS way to say it."""
    ns = node.get_namespace()
    if value and value != ns:
        raise ParameterError(node.get_name(), "prefix", value,
                             f"empty or the node's namespace {ns}: `prefix` is retired, the "
                             f"topics follow the namespace; use --ros-args -r __ns:={value}")


def stamp_policy(p: Mapping[str, Any], sim_time: bool = False) -> StampPolicy:
    """The StampPolicy of a node's declared stamp_max_* parameters (`sim_time`: the node runs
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
    """Publishes `values()` as the node's DiagnosticStatus on /diagnostics at `rate` Hz.

    After `fault()` (run_node: a callback of the process raised) the level is ERROR for good,
    with the count as `callback_errors` and the first failure in the message."""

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
        self.faults = 0  # unexpected callback exceptions in this process
        self._fault_text = ""
        node._hydroarm_health = self  # type: ignore[attr-defined]  # run_node finds it here

    def fault(self, text: str) -> None:
        """A callback of this process raised: ERROR from now on, said at once."""
        self.faults += 1
        self._fault_text = self._fault_text or text
        self.publish()

    def publish(self) -> None:
        level, message = self._level() if self._level is not None else ("ok", "running")
        values = self._values()
        if self.faults:
            level = "error"
            message = (f"{self.faults} callback failure(s) in this process, the first: "
                       f"{self._fault_text} ({message})")
            values = {**values, "callback_errors": self.faults}
        stamp = self._node.get_clock().now().nanoseconds
        self._pub.publish(health_msg(max(stamp, 0), self._name, level,  # type: ignore[arg-type]
                                     message, values))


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


Reject = Callable[[str, InputRejected], None]  # (topic, why): count (and log) a rejection
T = TypeVar("T")


def receive(reject: Reject, topic: str, convert: Callable[..., T], *args: Any) -> T | None:
    """The receipt of one message: `convert(*args)` (a converter of hydroarm_msgs_py.convert,
    perhaps with checks), or None once an InputRejected (a ConversionError, a StampError, an
    EnvelopeViolation) has gone to `reject(topic, err)`
    (a core's `reject`: counted as rejected/<topic>/<reason>). Every subscription callback of
    the nodes starts with it, so a bad message never goes further than its receipt."""
    try:
        return convert(*args)
    except InputRejected as err:
        reject(topic, err)
        return None


class JointStateReceipt:
    """joint_states for a chain core: converted (`JointSample.from_msg`), a rejection given to
    `reject` (the core's), and the stamp compared with the node clock (`ClockMismatchWarner`).

    Given `plausible`, the node's loaded config (planner, flow_optimizer), every joint state also
    passes that config's safety envelope plausibility check (hydroarm_control.safety.StateCheck)
    before the core sees it:
    an implausible one is counted on the core as rejected/joint_states/<reason>, logged once per
    reason and never reaches the core, so it cannot take the stamp of the real one."""

    def __init__(self, node: Node, reject: Reject,
                 plausible: HydroarmConfig | None = None) -> None:
        self._node = node
        self._reject = reject
        self.clock = ClockMismatchWarner(node)
        self._state_check: StateCheck | None = None
        self._logged: set[str] = set()
        if plausible is not None:
            period = plausible.planner.control_period
            self._state_check = StateCheck(EnvelopeLimits.from_config(plausible),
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

    def _rejected(self, topic: str, err: InputRejected) -> None:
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


def callback_failed(node: Node, err: BaseException) -> None:
    """The policy after an unexpected callback exception (docs/nodes.md, "Bad input and
    health"): every node of the process (`node` and its `companions`) reports ERROR on
    /diagnostics from now on, with the count (`Health.fault`), and a node that commands valves
    acts through its `on_callback_error(text)`: the valve controller puts the valves to null at
    once and keeps them there (latched until the node restarts). The process keeps spinning so
    that the null commands and the diagnostics keep flowing."""
    text = f"{type(err).__name__}: {err}"
    for each in (node, *getattr(node, "companions", ())):
        try:
            health = getattr(each, "_hydroarm_health", None)
            if isinstance(health, Health):
                health.fault(text)
            handler = getattr(each, "on_callback_error", None)
            if callable(handler):
                handler(text)
        except Exception as again:  # noqa: BLE001  the policy itself must not stop the loop
            print(f"warning: {each.get_name()}: the callback-failure policy failed: {again}",
                  file=sys.stderr)


DDS_PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"  # read by Fast DDS 2.x (Jazzy)


def use_dds_profile() -> str | None:
    """Before rclpy.init: with Fast DDS, the shipped profile config/fastdds.xml (reliable
    writers' heartbeat 50 ms: a restarted node's first samples are recovered in a few control
    periods, not in Fast DDS's 3 s; docs/lockstep.md) unless FASTRTPS_DEFAULT_PROFILES_FILE
    names a file already. Returns the profile in use (None: another RMW)."""
    rmw = os.environ.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp"
    if not rmw.startswith("rmw_fastrtps"):
        return None
    if not os.environ.get(DDS_PROFILE_ENV):
        from hydroarm_control.model.config import config_dir

        os.environ[DDS_PROFILE_ENV] = str(config_dir() / "fastdds.xml")
    return os.environ[DDS_PROFILE_ENV]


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
    use_dds_profile()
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
            except Exception as err:  # noqa: BLE001  a bug: the fault policy, not a crash
                errors += 1
                if errors <= 5 or errors % 1000 == 0:
                    node.get_logger().error(
                        f"callback failed ({errors} so far): valves to null where this process "
                        f"commands them, ERROR on /diagnostics:\n{traceback.format_exc()}")
                callback_failed(node, err)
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
