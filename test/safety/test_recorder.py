"""The recorder's two defects of issue 12: memory that grows with every chunk, and messages that
arrive before the first /clock logged at time 0.

Memory: the `mcap` writer kept one ChunkIndex object (with a per-channel dict) per chunk until
close, about 1 KB per chunk; the recorder closes a chunk every 0.25 s, so 4.3 kB/s (measured
with scripts/recorder_memory.py). Here the Python memory held per chunk is measured over 2000
chunks (tracemalloc) and must be below 65 bytes (< 1 MB an hour at 4 chunks/s, with 10 channels),
and the summary's chunk indexes must equal those the plain writer produces.
"""

from __future__ import annotations

import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import pytest

import hydroarm_control.bags.writer as writer_module
from hydroarm_control.bags.reader import Bag
from hydroarm_control.bags.schemas import QosProfile
from hydroarm_control.bags.writer import BagWriter
from test.ros_env import fresh_domain_environment

TOPICS = [f"/hydroarm/t{i}" for i in range(10)]


def _write(path: Path, chunks: int, snapshot_at: int | None = None) -> float:
    """`chunks` flushed chunks of 10 messages on 10 channels; bytes held per chunk between
    `snapshot_at` and the end (tracemalloc), or 0."""
    clock = [0.0]
    w = BagWriter(path, flush_period=0.25, metadata_period=1e9, run_info={"run": "x"},
                  monotonic=lambda: clock[0])
    w.open()
    cids = [w.add_topic(t, "std_msgs/msg/Int8", QosProfile()) for t in TOPICS]
    data = b"\x00\x01\x00\x00\x05"
    before = 0
    t = 0
    for k in range(chunks):
        if k == snapshot_at:
            tracemalloc.start()
            before = tracemalloc.get_traced_memory()[0]
        for c in cids:
            t += 1_000_000
            w.write(c, t, data)
        clock[0] += 0.25
        w.tick()
    held = 0.0
    if snapshot_at is not None:
        held = (tracemalloc.get_traced_memory()[0] - before) / (chunks - snapshot_at)
        tracemalloc.stop()
    w.close()
    return held


def test_memory_per_chunk_is_bounded_and_the_file_is_unchanged(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    per_chunk = _write(tmp_path / "compact", 1500, snapshot_at=300)
    print(f"{per_chunk:.1f} bytes per chunk ({per_chunk * 4 * 3600 / 1e6:.2f} MB/h at 4 chunks/s)")
    assert per_chunk < 65
    with Bag(tmp_path / "compact") as bag:
        assert bag.message_count == 15000
        assert sum(1 for _ in bag.raw_messages([TOPICS[3]])) == 1500
    # the same messages through the library's own list of ChunkIndex objects
    monkeypatch.setattr(writer_module, "compact_chunk_indices", lambda *a: None)
    plain = _write(tmp_path / "plain", 1500, snapshot_at=300)
    assert plain > 500  # the growth this fixes (an ablation: it is what today's writer holds)
    # the summaries' chunk indexes (message-index offsets included) agree exactly
    from mcap.reader import make_reader

    def chunk_indexes(name: str) -> list[tuple]:
        with open(tmp_path / name / f"{name}_0.mcap", "rb") as f:
            summary = make_reader(f).get_summary()
            assert summary is not None
            return [(c.message_start_time, c.message_end_time, c.chunk_length,
                     c.message_index_length, c.compressed_size, c.uncompressed_size,
                     sorted((k, v - c.chunk_start_offset) for k, v in
                            c.message_index_offsets.items()))
                    for c in summary.chunk_indexes]

    compact, reference = chunk_indexes("compact"), chunk_indexes("plain")
    assert len(compact) >= 1500 and compact == reference


@pytest.mark.ros
def test_messages_before_the_first_clock_are_written_at_its_time_not_at_zero(
        tmp_path: Path) -> None:
    rclpy = pytest.importorskip("rclpy")
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from hydroarm_msgs_py import qos, topics
    from hydroarm_msgs_py.convert import clock_msg

    env = fresh_domain_environment()
    out = tmp_path / "bag"
    rec = subprocess.Popen([sys.executable, "-m", "hydroarm_control.nodes.bag_recorder",
                            "--ros-args", "-p", f"output:={out}", "-p", "use_sim_time:=true"],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node("pub", context=ctx)
        js = node.create_publisher(JointState, topics.JOINT_STATES.resolve(),
                                   qos.profile(topics.JOINT_STATES))
        clock = node.create_publisher(Clock, topics.CLOCK.name, qos.profile(topics.CLOCK))
        end = time.monotonic() + 30
        while js.get_subscription_count() == 0 or clock.get_subscription_count() == 0:
            assert time.monotonic() < end, "recorder never subscribed"
            time.sleep(0.05)
        time.sleep(0.5)
        for _ in range(20):  # before any /clock
            js.publish(JointState())
            time.sleep(0.01)
        time.sleep(0.3)
        for k in range(50):
            clock.publish(clock_msg(5_000_000_000 + k * 10_000_000))
            js.publish(JointState())
            time.sleep(0.01)
        time.sleep(0.5)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
        rec.send_signal(2)
        log = rec.communicate(timeout=20)[0]
    with Bag(out) as bag:
        times = [t for _topic, t, _d in bag.raw_messages([topics.JOINT_STATES.resolve()])]
    assert len(times) == 70, log  # nothing lost
    assert min(times) >= 5_000_000_000, log  # not at time 0
    assert max(times) - min(times) < 1_000_000_000  # the bag spans the run, not 5 s more
    assert "before the first /clock" in log
