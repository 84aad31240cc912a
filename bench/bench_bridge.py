"""Round trip command -> state through BridgeCore and fake_target on loopback, at 100 Hz.

In the same run, child processes on 127.0.0.1 answer a 100 Hz stream of datagrams:

- baseline: a raw UDP echo (recvfrom -> sendto of the same bytes, nothing decoded), sent a
  datagram of the STATE size (296 bytes) - the floor set by Python sockets and the kernel;
- link alone: `BridgeCore` against a target that only filters and decodes each command and
  answers a fixed STATE acking it (the protocol's cost without the plant);
- bridge: `FakeTarget` with `trigger: command` (it answers every accepted command with a state)
  around the simulated plant; the host side is `BridgeCore`: `submit_valves` (checks, encode,
  CRC) -> target (filter, decode, plant integration up to now, encode) -> `poll` (filter,
  decode) until the state whose ack_sequence is that command's.

Round trip = host clock from before `submit_valves` to the accepted acking state. Medians and
p99 of both are printed; goal: bridge p99 < 1 ms at 100 Hz.

Then (issue 14) a UDP STATE in -> UDP VALVE_COMMAND out through the bridge and the control
chain, this process playing the target: `control_chain --bridge` (bridge and chain in one
process, no DDS in the path; goal p99 < 1 ms), also with `--realtime`, against
`hardware_bridge` + `control_chain` as two processes (joint_states and valve_command over DDS)
and the raw echo, in the same run.

Also timed (not a goal, the figures docs/hardware_bridge.md quotes): how late after its timeout
the core's receive loop declares the state stale when the target goes silent, and sends null
valves when commands stop (`TRIALS` trials each, against a raw loopback peer).

    python -m bench bridge
    python -m bench.bench_bridge --seconds 10
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import socket
import sys
import time
from collections.abc import Sequence

import numpy as np

RATE_HZ = 100
GOAL_P99_MS = 1.0
LOOPBACK = "127.0.0.1"
DEFAULT_SECONDS = 5.0


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def _echo(port: int, ready: mp.synchronize.Event, stop: mp.synchronize.Event) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, port))
    sock.settimeout(0.1)
    ready.set()
    while not stop.is_set():
        try:
            data, addr = sock.recvfrom(4096)
        except TimeoutError:
            continue
        sock.sendto(data, addr)
    sock.close()


def _target(port: int, peer_port: int, ready: mp.synchronize.Event,
            stop: mp.synchronize.Event) -> None:
    import dataclasses
    import threading

    from hydroarm_control.bridge import load_fake_target_config
    from hydroarm_sim.fake_target import FakeTarget
    from hydroarm_sim.plant import HydraulicArmPlant

    cfg = load_fake_target_config()
    cfg = dataclasses.replace(cfg, trigger="command", link=dataclasses.replace(
        cfg.link, local_address=LOOPBACK, local_port=port, peer_address=LOOPBACK,
        peer_port=peer_port))
    target = FakeTarget(cfg, HydraulicArmPlant.from_config())
    halt = threading.Event()
    threading.Thread(target=lambda: (stop.wait(), halt.set()), daemon=True).start()
    ready.set()
    try:
        target.run(halt)
    finally:
        target.finish()


def _codec_echo(port: int, peer_port: int, ready: mp.synchronize.Event,
                stop: mp.synchronize.Event) -> None:
    """A target without a plant: filter + decode each command, answer a fixed state acking it."""
    import dataclasses

    from hydroarm_control.bridge import InboundFilter, load_fake_target_config
    from hydroarm_msgs_py import udp_codec as c

    cfg = load_fake_target_config()
    link = dataclasses.replace(cfg.link, local_address=LOOPBACK, local_port=port,
                               peer_address=LOOPBACK, peer_port=peer_port)
    filt = InboundFilter(link, frozenset({c.MessageType.VALVE_COMMAND}))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, port))
    sock.settimeout(0.1)
    seq = c.initial_sequence(time.time_ns())
    ready.set()
    while not stop.is_set():
        try:
            data, addr = sock.recvfrom(4096)
        except TimeoutError:
            continue
        got = filt.filter(data, addr, time.monotonic_ns())
        if hasattr(got, "message"):
            seq += 1
            sock.sendto(c.encode(c.TargetState(
                seq, time.monotonic_ns(), (0.0,) * 7, (0.0,) * 7, 1.2e7, 1e-4, 0.0, 1.2e7,
                4.4e-4, ((6e6, 6e6),) * 7, c.TargetStatus.ENABLED, got.message.sequence)),
                (LOOPBACK, peer_port))
    sock.close()


def _pace(k: int, start: float) -> None:
    delay = start + k / RATE_HZ - time.perf_counter()
    if delay > 0:
        time.sleep(delay)


def measure_echo(n: int) -> np.ndarray:
    port = _free_port()
    ready, stop = mp.Event(), mp.Event()
    proc = mp.Process(target=_echo, args=(port, ready, stop), daemon=True)
    proc.start()
    ready.wait(10.0)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, 0))
    sock.settimeout(0.5)
    payload = bytes(296)
    out = []
    start = time.perf_counter()
    try:
        for k in range(n + 20):
            _pace(k, start)
            t0 = time.perf_counter_ns()
            sock.sendto(payload, (LOOPBACK, port))
            sock.recvfrom(4096)
            if k >= 20:  # warm-up
                out.append(time.perf_counter_ns() - t0)
    finally:
        stop.set()
        proc.join(5.0)
        sock.close()
    return np.array(out) * 1e-6


def measure_bridge(n: int, target: object = None) -> tuple[np.ndarray, dict[str, int]]:
    import dataclasses

    from hydroarm_control.bridge import BridgeCore, CommandLimits, load_bridge_config
    from hydroarm_control.model import load_config
    from hydroarm_msgs_py.udp_codec import TargetState

    host_port, target_port = _free_port(), _free_port()
    cfg = load_bridge_config()
    cfg = dataclasses.replace(cfg, link=dataclasses.replace(
        cfg.link, local_address=LOOPBACK, local_port=host_port, peer_address=LOOPBACK,
        peer_port=target_port))
    core = BridgeCore(cfg, CommandLimits.from_config(load_config()),
                      clock_ns=time.perf_counter_ns)
    ready, stop = mp.Event(), mp.Event()
    proc = mp.Process(target=target or _target, args=(target_port, host_port, ready, stop),
                      daemon=True)
    proc.start()
    ready.wait(30.0)
    out = []
    missed = 0
    try:
        deadline = time.monotonic() + 10.0  # first state: the link is up
        while not core.state_fresh and time.monotonic() < deadline:
            core.poll(0.05)
        start = time.perf_counter()
        for k in range(n + 20):
            _pace(k, start)
            core.poll(0.0)  # periodic keep-alive states, if any
            t0 = time.perf_counter_ns()
            sent = core.submit_valves((0.0,) * 7)
            if sent.sent is None or not sent.forwarded:
                missed += 1
                continue
            got = None
            wait_end = t0 + 50_000_000
            while got is None and time.perf_counter_ns() < wait_end:
                for acc in core.poll(0.05):
                    msg = acc.message
                    if isinstance(msg, TargetState) and msg.ack_sequence == sent.sent.sequence:
                        got = acc.received_ns
            if got is None:
                missed += 1
            elif k >= 20:
                out.append(got - t0)
        status = core.status()
    finally:
        stop.set()
        proc.join(5.0)
        core.close()
    drops = {k: v for k, v in status.drops.items() if v}
    return np.array(out) * 1e-6, {"missed": missed, **drops}


_START: list[tuple[float, ...]] = []  # the start pose, loaded once (not per datagram)


def _state_datagram(seq: int, ack: int) -> bytes:
    from hydroarm_msgs_py import udp_codec as c

    if not _START:
        from hydroarm_control.model import load_config

        _START.append(tuple(load_config().planner.start_joints))
    q0 = _START[0]
    return c.encode(c.TargetState(
        seq % c.SEQUENCE_MODULO, time.monotonic_ns(), q0, (0.0,) * 7, 1.2e7, 1e-4, 0.0, 1.2e7,
        4.4e-4, ((6e6, 6e6),) * 7, c.TargetStatus.ENABLED, ack % c.SEQUENCE_MODULO))


def measure_state_to_valve(n: int, composed: bool, realtime: bool = False
                           ) -> tuple[np.ndarray, dict[str, int]]:
    """UDP STATE in -> UDP VALVE_COMMAND out through the bridge and the chain, timed by this
    process acting as the target: composed (`control_chain --bridge`, one process, no DDS) or,
    as the baseline, `hardware_bridge` + `control_chain` as two processes (joint_states and
    valve_command over DDS). Each state is answered by the chain's valve command; the time from
    sending the state to receiving the next VALVE_COMMAND datagram is the sample."""
    import subprocess
    from pathlib import Path

    from hydroarm_msgs_py import udp_codec as c
    from test.nodes.harness import quiet_domain_environment

    env = quiet_domain_environment()
    env["PYTHONUNBUFFERED"] = "1"
    bin_dir = Path(sys.executable).parent
    root = Path(__file__).resolve().parents[1]
    host_port, target_port = _free_port(), _free_port()
    link = ["-p", f"hardware_bridge:local_port:={host_port}",
            "-p", f"hardware_bridge:peer_port:={target_port}",
            "-p", "hardware_bridge:autostart:=true"]  # a managed node: configure + activate
    params = ["--ros-args", "--params-file", str(root / "config" / "bridge.yaml"), *link]
    if composed:
        rt = ["--realtime"] if realtime else []
        argvs = [[str(bin_dir / "control_chain"), "--bridge", *rt, *params]]
    else:
        argvs = [[str(bin_dir / "hardware_bridge"), *params],
                 [str(bin_dir / "control_chain")]]
    log_dir = Path(os.environ.get("BENCH_LOG_DIR", "/tmp")) / \
        f"hydroarm_bench_bridge_{os.getpid()}"
    log_dir.mkdir(parents=True, exist_ok=True)
    procs = []
    for i, argv in enumerate(argvs):
        log = open(log_dir / f"{'composed' if composed else 'separate'}_{i}.log", "wb")  # noqa: SIM115
        procs.append(subprocess.Popen(argv, env=env, cwd=root, stdout=log,
                                      stderr=subprocess.STDOUT, start_new_session=True))
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, target_port))
    sock.setblocking(False)
    seq = c.initial_sequence(time.time_ns())
    ack = 0
    out: list[int] = []
    missed = 0

    def drain() -> int:
        nonlocal ack
        got = 0
        while True:
            try:
                data, _ = sock.recvfrom(4096)
            except BlockingIOError:
                return got
            try:
                msg = c.decode(data)
            except c.DecodeError:
                continue
            if isinstance(msg, c.ValveCommand):
                ack = msg.sequence
                got += 1

    try:
        # Up: keep sending states until valve commands answer them (start-up, discovery).
        deadline = time.monotonic() + 60.0
        answered = 0
        while answered < 50 and time.monotonic() < deadline:
            seq += 1
            sock.sendto(_state_datagram(seq, ack), (LOOPBACK, host_port))
            time.sleep(1.0 / RATE_HZ)
            answered += 1 if drain() else 0
        if answered < 50:
            return np.array([]), {"not_up": 1}
        start = time.perf_counter()
        for k in range(n):
            _pace(k, start)
            drain()
            seq += 1
            t0 = time.perf_counter_ns()
            sock.sendto(_state_datagram(seq, ack), (LOOPBACK, host_port))
            # the answer must come within the period (or it is a deadline miss); waiting no
            # longer keeps the states at 100 Hz, as a real target sends them
            end = t0 + int(0.95e9 / RATE_HZ)
            got = None
            while got is None and time.perf_counter_ns() < end:
                try:
                    data, _ = sock.recvfrom(4096)
                except BlockingIOError:
                    time.sleep(0.00005)
                    continue
                t1 = time.perf_counter_ns()
                try:
                    msg = c.decode(data)
                except c.DecodeError:
                    continue
                if isinstance(msg, c.ValveCommand):
                    ack = msg.sequence
                    got = t1
            if got is None:
                missed += 1
                out.append(-1)
            else:
                out.append(got - t0)
    finally:
        sock.close()
        for p in procs:
            if p.poll() is None:
                p.send_signal(2)  # SIGINT
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
    ms = np.array(out, dtype=float) * 1e-6
    ms[ms < 0] = np.inf  # no answer within the period: counted as later than any bound
    return ms, ({"later than the period": missed} if missed else {})


TRIALS = 20


def measure_timeouts(trials: int = TRIALS) -> tuple[np.ndarray, np.ndarray]:
    """Lateness [ms] past the timeout of the stale status and of the first null valve."""
    import dataclasses
    import threading

    from hydroarm_control.bridge import BridgeCore, CommandLimits, load_bridge_config
    from hydroarm_control.model import load_config
    from hydroarm_msgs_py import udp_codec as c

    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.bind((LOOPBACK, 0))
    peer.settimeout(1.0)
    cfg = load_bridge_config()
    cfg = dataclasses.replace(cfg, link=dataclasses.replace(
        cfg.link, local_address=LOOPBACK, local_port=0, peer_address=LOOPBACK,
        peer_port=int(peer.getsockname()[1])))
    core = BridgeCore(cfg, CommandLimits.from_config(load_config()))
    stale_late: list[float] = []
    null_late: list[float] = []
    went_stale = threading.Event()
    stop = threading.Event()
    seq = [c.initial_sequence(time.time_ns())]

    def send_state() -> None:
        seq[0] += 1
        peer.sendto(c.encode(c.TargetState(
            seq[0], time.monotonic_ns(), (0.0,) * 7, (0.0,) * 7, 1.2e7, 1e-4, 0.0, 1.2e7,
            4.4e-4, ((6e6, 6e6),) * 7, c.TargetStatus.ENABLED, 0)), core.local)

    stale_at: list[int] = []

    def on_events(ev: object) -> None:
        if getattr(ev, "state_went_stale", False):
            stale_at.append(time.monotonic_ns())
            went_stale.set()

    loop = threading.Thread(target=core.run, args=(stop, lambda a: None, on_events), daemon=True)
    loop.start()
    try:
        for _ in range(trials):  # the target goes silent
            went_stale.clear()
            for _ in range(5):
                send_state()
                time.sleep(0.01)
            time.sleep(0.002)
            last = core._last_state_ns  # noqa: SLF001  (the core's own receive time)
            if went_stale.wait(1.0) and last is not None:
                stale_late.append((stale_at[-1] - last) * 1e-6 - cfg.state_timeout * 1e3)
        stream = threading.Event()

        def keep_fresh() -> None:
            while not stream.is_set():
                send_state()
                time.sleep(0.01)

        feeder = threading.Thread(target=keep_fresh, daemon=True)
        feeder.start()
        time.sleep(0.05)
        for _ in range(trials):  # ROS commands stop
            for _ in range(5):
                core.submit_valves((0.1,) * 7)
                time.sleep(0.01)
            last_cmd = core.last_command_ns
            while True:
                data, _ = peer.recvfrom(4096)
                msg = c.decode(data)
                if isinstance(msg, c.ValveCommand) and msg.valves == (0.0,) * 7 and \
                        msg.stamp_ns > (last_cmd or 0):  # stamped with the core's send time
                    null_late.append((msg.stamp_ns - (last_cmd or 0)) * 1e-6
                                     - cfg.command_timeout * 1e3)
                    break
        stream.set()
        feeder.join(1.0)
    finally:
        stop.set()
        loop.join(2.0)
        core.close()
        peer.close()
    return np.array(stale_late), np.array(null_late)


def _describe(ms: np.ndarray) -> str:
    if ms.size == 0:
        return "no samples"
    # "higher": no interpolation, so unanswered samples (inf) count without making NaNs
    return (f"median {np.percentile(ms, 50, method='higher'):7.3f} ms  p99 "
            f"{np.percentile(ms, 99, method='higher'):7.3f} ms  max {ms.max():7.3f} ms  "
            f"(n={ms.size})")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench_bridge", description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=DEFAULT_SECONDS,
                        help=f"length of each measurement at {RATE_HZ} Hz")
    args = parser.parse_args([] if argv is None else argv)  # the runner calls main()
    n = max(10, int(args.seconds * RATE_HZ))
    echo = measure_echo(n)
    link_only, _ = measure_bridge(n, _codec_echo)
    bridge, extra = measure_bridge(n)
    print(f"  baseline raw UDP echo  : {_describe(echo)}")
    print(f"  bridge + codec echo    : {_describe(link_only)}  (the link alone: no plant)")
    print(f"  bridge + fake_target   : {_describe(bridge)}")
    if extra:
        print(f"  bridge misses / drops  : {extra}")
    ok = _report_link(bridge, echo)
    # issue 14: the chain composed with the bridge, state datagram -> valve datagram
    echo2 = measure_echo(n)
    composed, c_extra = measure_state_to_valve(n, composed=True)
    separate, s_extra = measure_state_to_valve(n, composed=False)
    realtime, r_extra = measure_state_to_valve(n, composed=True, realtime=True)
    print("  UDP state -> UDP valve command through the bridge and the chain (load average "
          f"{os.getloadavg()[0]:.1f}):")
    print(f"  baseline raw UDP echo            : {_describe(echo2)}")
    print(f"  control_chain --bridge (1 process): {_describe(composed)} {c_extra or ''}")
    print(f"  hardware_bridge + control_chain   : {_describe(separate)} {s_extra or ''}"
          "  (DDS in the path)")
    print(f"  control_chain --bridge --realtime : {_describe(realtime)} {r_extra or ''}")
    if composed.size:
        p99c = float(np.percentile(composed, 99, method="higher"))
        print(f"  goal p99 < {GOAL_P99_MS} ms composed: "
              f"{'met' if p99c < GOAL_P99_MS else 'NOT met'} (p99 {p99c:.3f} ms)")
    return 0 if ok and composed.size else 1


def _report_link(bridge: np.ndarray, echo: np.ndarray) -> bool:
    """The link figures of issue 8 (timeouts, overhead, its goal); False without a sample."""
    if bridge.size == 0:
        print("  ERROR: no round trip completed")
        return False
    from hydroarm_control.bridge import load_bridge_config

    cfg = load_bridge_config()
    stale, null = measure_timeouts()
    print(f"  stale status, past its {cfg.state_timeout * 1e3:g} ms timeout  : "
          f"{_describe(stale)}")
    print(f"  null valves, past its {cfg.command_timeout * 1e3:g} ms timeout : "
          f"{_describe(null)}")
    p99 = float(np.percentile(bridge, 99))
    over = np.median(bridge) - np.median(echo)
    print(f"  bridge overhead over the raw echo (medians): {over:.3f} ms")
    verdict = "met" if p99 < GOAL_P99_MS else "NOT met"
    print(f"  goal p99 < {GOAL_P99_MS} ms at {RATE_HZ} Hz: {verdict} (p99 {p99:.3f} ms)")
    return True


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
