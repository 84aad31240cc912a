"""Bag analysis throughput versus bare rosbags deserialisation, on a generated 100 Hz run.

Generates (in a temporary directory) a one-hour run at 100 Hz with the contract's time-series
topics: joint_states, joint_setpoint, valve_command, chamber_pressures, flow_estimate (19 keys),
hps_state, ee_velocity_cmd, target_point, status and /clock: 3.6 million messages. Then, in the
same run:

- baseline: a plain rosbags read loop (`rosbags.rosbag2.Reader.messages` +
  `typestore.deserialize_cdr`) over the six topics the analysis reads, doing nothing else;
- analysis: `load_run` (one pass, columnar CDR decoding, forward kinematics of every joint state)
  plus `analyse` with the run as its own reference (path errors over 360 000 points), without the
  issue 7 lower bound (an LP per sampled step, not bag throughput).

Both are reported in messages per second over the same messages; goal: analysis within 2x of
the baseline. A short bag (default 2 min) is timed `REPS` times for medians and p99.

    python -m bench bags            # one hour
    python -m bench.bench_bags --minutes 10
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hydroarm_control.bags import encode
from hydroarm_control.bags.analysis import RunTopics, analyse, load_run
from hydroarm_control.bags.schemas import typestore
from hydroarm_control.bags.writer import BagWriter
from hydroarm_control.model import ArmModel
from hydroarm_msgs_py import topics as contract

RATE_HZ = 100
GOAL_RATIO = 2.0
REPS = 3
SHORT_MINUTES = 2.0
LPM = 1e-3 / 60
JOINTS = tuple(f"joint{i}" for i in range(1, 8))
FLOW_KEYS = ("demand_flow_before", "demand_flow_after", "q_f", "q_max", "q_leak", "k_n",
             "scale", "compute_time", "manipulability") + tuple(f"joint_flow/{j}" for j in JOINTS)
HPS_KEYS = ("supply_pressure", "pressure_setpoint", "pump_flow", "relief_flow", "energy", "q_max")


def _stamp_block(t_ns: np.ndarray) -> np.ndarray:
    sec, nsec = np.divmod(t_ns, 1_000_000_000)
    return np.column_stack([sec.astype("<i4").view("<u4"), nsec.astype("<u4")]).view(np.uint8)


def _rows(template: bytes, patches: Sequence[tuple[int, np.ndarray]]) -> list[bytes]:
    """Messages of one fixed layout: the template with per-message byte blocks patched in."""
    n = len(patches[0][1])
    arr = np.tile(np.frombuffer(template, np.uint8), (n, 1))
    for off, block in patches:
        arr[:, off:off + block.shape[1]] = block
    return [row.tobytes() for row in arr]


def _joint_rows(t_ns: np.ndarray, names: Sequence[str], arrays: Sequence[np.ndarray | None]
                ) -> list[bytes]:
    from hydroarm_control.bags.decode import _joint_layout

    n = len(names)
    fill = [np.zeros(n) if a is not None else () for a in arrays]
    template = encode.joint_state(0, names, *fill)
    layout = _joint_layout(template)
    patches = [(4, _stamp_block(t_ns))]
    for (off, count), a in zip(layout.arrays, arrays, strict=True):
        if a is not None and count:
            patches.append((off, np.ascontiguousarray(a, "<f8").view(np.uint8)))
    return _rows(template, patches)


def _diag_rows(t_ns: np.ndarray, name: str, fixed: dict[str, str],
               numeric: dict[str, np.ndarray]) -> list[bytes]:
    """DiagnosticArray with numeric values as fixed-width '%+.9e' text (16 characters)."""
    placeholders = {k: "%+.9e" % (i + 1) for i, k in enumerate(numeric)}
    values = [(k, v) for k, v in fixed.items()] + [(k, placeholders[k]) for k in numeric]
    template = encode.diagnostic_array(0, [(0, name, "", "", values)])
    patches = [(4, _stamp_block(t_ns))]
    for k, arr in numeric.items():
        off = template.find(placeholders[k].encode())
        text = np.char.mod("%+.9e", arr).astype("S16")
        patches.append((off, np.frombuffer(text.tobytes(), np.uint8).reshape(len(arr), 16)))
    return _rows(template, patches)


def _stamped_rows(t_ns: np.ndarray, values: np.ndarray, kind: str) -> list[bytes]:
    k = values.shape[1]
    template = (encode.twist_stamped(0, [0.0] * 3, [0.0] * 3) if kind == "twist"
                else encode.point_stamped(0, [0.0] * 3))
    off = len(template) - 8 * (6 if kind == "twist" else 3)
    return _rows(template, [(4, _stamp_block(t_ns)),
                            (off, np.ascontiguousarray(values, "<f8").view(np.uint8)[:, :8 * k])])


def generate(path: Path, minutes: float) -> int:
    """Write the benchmark bag; returns the number of messages."""
    n = int(minutes * 60 * RATE_HZ)
    t = np.arange(n) / RATE_HZ
    t_ns = np.round(t * 1e9).astype(np.int64)
    w_ = 1.27
    start = np.radians([0, -30, 0, 60, 0, 0, 0])
    amp = np.radians([5, 10, 5, 15, 10, 5, 5])
    q = start + amp * np.sin(w_ * t[:, None] + np.arange(7))
    qdot = amp * w_ * np.cos(w_ * t[:, None] + np.arange(7))
    flow = (12 + 3 * np.sin(w_ * t)) * LPM
    tp = RunTopics.under()
    p = contract.DEFAULT_PREFIX
    chamber_names = [f"{j}/{s}" for j in JOINTS for s in ("a", "b")]
    per_topic: dict[str, tuple[str, list[bytes]]] = {
        tp.joint_states: ("sensor_msgs/msg/JointState",
                          _joint_rows(t_ns, JOINTS, [q, qdot, qdot])),
        tp.joint_setpoint: ("sensor_msgs/msg/JointState",
                            _joint_rows(t_ns, JOINTS, [q, qdot, None])),
        contract.VALVE_COMMAND.resolve(p): ("sensor_msgs/msg/JointState",
                                            _joint_rows(t_ns, JOINTS, [None, None, qdot / 2])),
        contract.CHAMBER_PRESSURES.resolve(p): ("sensor_msgs/msg/JointState", _joint_rows(
            t_ns, chamber_names, [None, None, np.tile(flow[:, None] * 1e9, (1, 14))])),
        tp.flow_estimate: ("diagnostic_msgs/msg/DiagnosticArray", _diag_rows(
            t_ns, "flow_optimizer", {"method": "flow_optimization", "saturated": "false",
                                     "fallback": "false"},
            {k: (flow if "demand" in k else np.full(n, 1e-3)) for k in FLOW_KEYS})),
        tp.hps_state: ("diagnostic_msgs/msg/DiagnosticArray", _diag_rows(
            t_ns, "hps", {}, {"supply_pressure": np.full(n, 12e6),
                              "pressure_setpoint": np.full(n, 12e6), "pump_flow": flow,
                              "relief_flow": np.zeros(n), "energy": np.cumsum(flow) * 12e6 / 100,
                              "q_max": np.full(n, 26.5 * LPM)})),
        tp.ee_velocity_cmd: ("geometry_msgs/msg/TwistStamped",
                             _stamped_rows(t_ns, np.column_stack([qdot[:, :3], qdot[:, 3:6]]),
                                           "twist")),
        tp.target_point: ("geometry_msgs/msg/PointStamped",
                          _stamped_rows(t_ns, q[:, :3], "point")),
        contract.STATUS.resolve(p): ("std_msgs/msg/Int8", [encode.int8(0)] * n),
        contract.CLOCK.name: ("rosgraph_msgs/msg/Clock", [encode.clock(int(x)) for x in t_ns]),
    }
    with BagWriter(path, run_info={"method": "flow_optimization", "generated": "bench_bags"}) as w:
        chans = [(w.add_topic(name, msgtype), rows) for name, (msgtype, rows) in per_topic.items()]
        write = w.write
        for i in range(n):
            ti = int(t_ns[i])
            for cid, rows in chans:
                write(cid, ti, rows[i])
    return n * len(per_topic)


def analysed_topics() -> list[str]:
    return list(vars(RunTopics.under()).values())


def baseline(path: Path) -> int:
    """Bare rosbags: read and deserialise the analysed topics, nothing else."""
    from rosbags.rosbag2 import Reader

    store = typestore()
    wanted = set(analysed_topics())
    n = 0
    with Reader(path) as reader:
        conns = [c for c in reader.connections if c.topic in wanted]
        for conn, _, raw in reader.messages(conns):
            store.deserialize_cdr(raw, conn.msgtype)
            n += 1
    return n


def analysis(path: Path, model: ArmModel) -> int:
    data = load_run(path, model)
    result = analyse(data, reference=data, model=model, lower_bound=False)
    assert result["avg_system_flow_lpm"] is not None
    return sum(data.counts.values())


def _time(fn, *args):  # type: ignore[no-untyped-def]
    t0 = time.perf_counter()
    n = fn(*args)
    return time.perf_counter() - t0, n


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="length of the big bag")
    parser.add_argument("--reps", type=int, default=REPS, help="repetitions on the short bag")
    args = parser.parse_args(argv if argv is not None else [])
    model = ArmModel.from_config()
    with tempfile.TemporaryDirectory(prefix="bench_bags_") as tmp:
        short = Path(tmp) / "short"
        generate(short, SHORT_MINUTES)
        base_t, ana_t = [], []
        for _ in range(args.reps):
            base_t.append(_time(baseline, short)[0])
            ana_t.append(_time(analysis, short, model)[0])
        n_short = baseline(short)

        def stats(xs: list[float]) -> str:
            med = statistics.median(xs)
            p99 = float(np.percentile(xs, 99))
            return (f"median {med * 1e3:8.1f} ms ({n_short / med:9.0f} msg/s), "
                    f"p99 {p99 * 1e3:8.1f} ms")

        print(f"short bag: {SHORT_MINUTES:g} min at {RATE_HZ} Hz, {n_short} analysed messages, "
              f"{args.reps} repetitions")
        print(f"  rosbags read + deserialise : {stats(base_t)}")
        print(f"  hydroarm load_run + analyse: {stats(ana_t)}")

        big = Path(tmp) / "big"
        t_gen, total = _time(generate, big, args.minutes)
        size = sum(f.stat().st_size for f in big.glob("*.mcap")) / 1e6
        print(f"big bag: {args.minutes:g} min at {RATE_HZ} Hz, {total} messages on 10 topics, "
              f"{size:.0f} MB, generated in {t_gen:.1f} s")
        t_base, n_base = _time(baseline, big)
        t_ana, n_ana = _time(analysis, big, model)
        assert n_base == n_ana, (n_base, n_ana)
        ratio = t_ana / t_base
        print(f"  rosbags read + deserialise : {t_base:6.1f} s  {n_base / t_base:9.0f} msg/s")
        print(f"  hydroarm load_run + analyse: {t_ana:6.1f} s  {n_ana / t_ana:9.0f} msg/s")
        verdict = "PASS" if ratio <= GOAL_RATIO else "FAIL"
        print(f"  analysis / bare deserialisation time: {ratio:.2f}x (goal <= {GOAL_RATIO:g}x) "
              f"{verdict}")
    return 0 if ratio <= GOAL_RATIO else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
