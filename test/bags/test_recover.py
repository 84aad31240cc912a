"""A bag whose writer died without closing reads back after `recover`, up to the last flush."""

from __future__ import annotations

import os

import numpy as np
import pytest

from hydroarm_control.bags.errors import TruncatedBagError
from hydroarm_control.bags.reader import Bag
from hydroarm_control.bags.recover import recover
from hydroarm_control.bags.writer import BagWriter
from test.bags import synthetic as syn


def _crashed_bag(path, n: int, flush_every: int):  # type: ignore[no-untyped-def]
    """Write n messages, flushing every `flush_every`, then abandon the writer (no close)."""
    clock = [0.0]
    w = BagWriter(path, monotonic=lambda: clock[0], flush_period=1.0,
                  run_info={"method": "anti_saturation"}).open()
    c = w.add_topic("/hydroarm/joint_states", "sensor_msgs/msg/JointState")
    flushed = 0
    for i in range(n):
        w.write(c, i * 10_000_000,
                syn.joint_state(i * 10_000_000, np.full(7, float(i)), np.zeros(7)))
        if (i + 1) % flush_every == 0:
            clock[0] += 1.0
            w.tick()
            flushed = i + 1
    w._stream.flush()  # what the OS has at the kill: the flushed chunks (+ a partial tail)
    return flushed


def test_unclosed_bag_is_reported_truncated_then_recovered(tmp_path):
    flushed = _crashed_bag(tmp_path / "run", 1050, 100)
    with pytest.raises(TruncatedBagError, match="hydroarm-bag recover"):
        Bag(tmp_path / "run")
    report = recover(tmp_path / "run")
    assert not report.was_complete
    assert report.message_count == flushed == 1000
    with Bag(tmp_path / "run") as bag:
        js = bag.joint_series("/hydroarm/joint_states")
        np.testing.assert_array_equal(js.position[:, 0], np.arange(flushed))
        assert bag.run_info == {"method": "anti_saturation"}
    assert os.path.exists(report.backups[0])


def test_recover_stops_at_a_chunk_cut_in_half(tmp_path):
    flushed = _crashed_bag(tmp_path / "run", 500, 100)
    f = tmp_path / "run" / "run_0.mcap"
    os.truncate(f, f.stat().st_size // 2)  # the kill landed in the middle of the data
    report = recover(tmp_path / "run", keep_backup=False)
    n = report.message_count
    assert 0 < n < flushed and n % 100 == 0  # whole chunks only, none half-read
    assert report.dropped_bytes > 0 and report.backups == ()
    with Bag(tmp_path / "run") as bag:
        js = bag.joint_series("/hydroarm/joint_states")
        np.testing.assert_array_equal(js.position[:, 0], np.arange(n))


def test_recover_leaves_a_complete_bag_alone(tmp_path):
    with BagWriter(tmp_path / "run") as w:
        c = w.add_topic("/hydroarm/joint_states", "sensor_msgs/msg/JointState")
        for i in range(10):
            w.write(c, i, syn.joint_state(i, np.zeros(7), np.zeros(7)))
    before = (tmp_path / "run" / "run_0.mcap").read_bytes()
    report = recover(tmp_path / "run")
    assert report.was_complete and report.message_count == 10
    assert (tmp_path / "run" / "run_0.mcap").read_bytes() == before
