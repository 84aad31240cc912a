"""Real-time hygiene of control_chain, each item measured against its absence in the same run.

The composed chain's node (`hydroarm_control.nodes.control_chain.ControlChainNode`) is built in
this process on a private loopback domain and driven by calling its callbacks directly, as the
executor would (a target point, then the joint state, paced at 100 Hz; the arm follows its
setpoints along the eq 36 circle so every core does real work). Per step the time from the
joint-state callback's start to the valve command's publish is measured (`latency`), and the
whole callback (`callback`).

1. Garbage collector out of the step (`GcOutsideStep`) vs Python's automatic collection: GC
   runs that fall inside a step, their time, and the step latency tails.
2. Preallocated hot-path messages (valve command, ee_velocity_cmd) vs building them with
   `to_msg()` each step: the time of making the two messages.
3. Logging on the hot path: how many log calls the steps make (rclpy logger calls counted).
4. `--realtime` (SCHED_FIFO, pinned to one CPU, where permitted) vs the normal scheduler.
5. The optimal method inside the node: its compute time per step (the flow estimate's
   `compute_time`, the optimizer's own perf-counter timing), median and p99 (goal <= 1 ms).

    python -m bench chain
"""

from __future__ import annotations

import gc
import os
import time

import numpy as np

STEPS = 2000
WARMUP = 200
PERIOD = 0.01  # steps paced at 100 Hz, as the arm's joint states come


def _pcts(values: list[float]) -> str:
    a = np.array(values) * 1e3
    return (f"median {np.median(a):6.3f} ms  p99 {np.percentile(a, 99):6.3f} ms  "
            f"p99.9 {np.percentile(a, 99.9):6.3f} ms  max {a.max():6.3f} ms")


class _Driver:
    def __init__(self, gc_outside_step: bool, method: str = "flow_optimization") -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.parameter import Parameter

        from hydroarm_control.nodes.control_chain import ControlChainNode
        from hydroarm_control.planning.planner import CircleTarget
        from hydroarm_msgs_py.convert import JointSample, TargetPoint

        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
        params = [Parameter("method", value=method),
                  Parameter("optimal_time_budget_ms", value=0.0)]
        self.node = ControlChainNode(gc_outside_step=gc_outside_step, context=self.context,
                                     parameter_overrides=params)
        cfg = self.node.core.model.config
        self.circle = CircleTarget.from_config(cfg.planner)
        self.q = np.array(cfg.planner.start_joints)
        self.names = self.node.names
        self.JointSample, self.TargetPoint = JointSample, TargetPoint
        self.latency: list[float] = []
        self.callback: list[float] = []
        self.compute: list[float] = []
        pub = self.node.controller_node.pub
        inner = pub.publish

        def timed_publish(msg: object) -> None:  # the valve command leaves here
            self.latency.append(time.perf_counter() - self._t0)
            inner(msg)

        pub.publish = timed_publish  # type: ignore[method-assign]
        self._t0 = 0.0

    def run(self, steps: int) -> None:
        node = self.node
        period = PERIOD
        start = time.perf_counter()
        for k in range(steps):
            due = start + k * period
            while (left := due - time.perf_counter()) > 0:
                time.sleep(left)
            t = node.get_clock().now().nanoseconds  # stamped now, as a live joint state
            tp = self.TargetPoint(t, self.circle.point(k * period)).to_msg()
            js = self.JointSample(t, self.names, self.q, np.zeros(7)).to_msg()
            node.on_target(tp)
            self._t0 = time.perf_counter()
            node.on_joint_state(js)
            self.callback.append(time.perf_counter() - self._t0)
            last = node.optimizer_node.core._last  # noqa: SLF001
            if last is not None:
                self.compute.append(last.estimate.compute_time)
                if last.setpoint.position is not None:
                    self.q = np.array(last.setpoint.position)

    def close(self) -> None:
        self.node.close()
        for n in self.node.companions:
            n.destroy_node()
        self.node.destroy_node()
        self.context.try_shutdown()


def _steps(gc_outside: bool, method: str = "flow_optimization") -> _Driver:
    d = _Driver(gc_outside, method)
    gc.collect()
    gc.freeze()  # as run_node does before spinning
    d.run(WARMUP)
    d.latency.clear()
    d.callback.clear()
    d.compute.clear()
    counters = d.node.controller_node.core.counters
    before = counters["gc_in_step"], counters["gc_in_step_us"]
    d.run(STEPS)
    d.gc_runs = counters["gc_in_step"] - before[0]  # type: ignore[attr-defined]
    d.gc_us = counters["gc_in_step_us"] - before[1]  # type: ignore[attr-defined]
    return d


def main() -> int:
    from test.nodes.harness import quiet_domain_environment

    os.environ.update(quiet_domain_environment())
    from rclpy.impl.rcutils_logger import RcutilsLogger

    logged = [0]
    lines: list[str] = []
    originals = {name: getattr(RcutilsLogger, name)
                 for name in ("debug", "info", "warning", "error", "fatal")}

    def counting(name: str):  # type: ignore[no-untyped-def]
        original = originals[name]

        def wrapper(self, message, **kwargs):  # type: ignore[no-untyped-def]
            logged[0] += 1
            lines.append(str(message).splitlines()[0][:100])
            return original(self, message, **kwargs)
        return wrapper

    counted = {name: counting(name) for name in originals}

    print(f"control_chain driven in-process, {STEPS} steps per variant at 100 Hz after "
          f"{WARMUP} warm-up; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    from hydroarm_control.nodes.control_chain import apply_realtime

    affinity = os.sched_getaffinity(0)
    variants = (("GC outside the step (shipped)", True, False, "flow_optimization"),
                ("automatic GC (baseline)", False, False, "flow_optimization"),
                ("shipped + --realtime", True, True, "flow_optimization"),
                ("optimal method, shipped", True, False, "optimal"),
                ("optimal method, shipped + --realtime", True, True, "optimal"))
    for label, outside, realtime, method in variants:
        for name, fn in counted.items():
            setattr(RcutilsLogger, name, fn)
        logged[0] = 0
        lines.clear()
        rt = ""
        try:
            if realtime:
                rt = "; ".join(apply_realtime())
            d = _steps(outside, method)
        finally:
            for name, fn in originals.items():
                setattr(RcutilsLogger, name, fn)
            if realtime:
                try:
                    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
                except OSError:
                    pass
                os.sched_setaffinity(0, affinity)
        gc.unfreeze()
        gc.enable()
        print(f"-- {label}" + (f" ({rt})" if rt else ""))
        print(f"   joint state -> valve publish: {_pcts(d.latency)}")
        print(f"   whole callback               : {_pcts(d.callback)}")
        print(f"   GC runs inside a step: {d.gc_runs} ({d.gc_us / 1e3:.2f} ms in all); "  # type: ignore[attr-defined]
              f"log calls during {WARMUP} + {STEPS} steps: {logged[0]}")
        for line in dict.fromkeys(lines):
            print(f"     logged: {line}")
        c = np.array(d.compute) * 1e3
        print(f"   {method} compute time per step (flow_estimate compute_time): median "
              f"{np.median(c):.3f} ms  p99 {np.percentile(c, 99):.3f} ms  max {c.max():.3f} ms"
              + (f"  [goal p99 <= 1 ms: {'met' if np.percentile(c, 99) <= 1.0 else 'NOT met'}]"
                 if method == "optimal" else ""))
        d.close()

    # 2. preallocated messages vs to_msg
    from hydroarm_control.nodes.control_chain import _Messages
    from hydroarm_msgs_py.convert import EndpointVelocity, ValveCommand

    names = tuple(f"joint{i}" for i in range(1, 8))
    msgs = _Messages(names, "base_link")
    valve = ValveCommand(123_456_789, names, np.linspace(-0.5, 0.5, 7))
    ee = EndpointVelocity(123_456_789, np.array([0.01, 0.02, 0.03]), "base_link")
    n = 20000
    for label, make in (("preallocated (shipped)", lambda: (msgs.valve_command(valve),
                                                             msgs.ee_velocity(ee))),
                        ("to_msg() each step (baseline)", lambda: (valve.to_msg(),
                                                                    ee.to_msg()))):
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            make()
            times.append(time.perf_counter() - t0)
        a = np.array(times) * 1e6
        print(f"-- valve command + ee_velocity_cmd messages, {label}: median "
              f"{np.median(a):.1f} us  p99 {np.percentile(a, 99):.1f} us")

    return 0


if __name__ == "__main__":
    raise SystemExit(main())
