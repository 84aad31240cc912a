"""BagWriter writes rosbag2/MCAP that rosbags, the mcap library and our reader all read back
exactly; failures (existing or unwritable path, disk full) are clear errors."""

from __future__ import annotations

import errno
import io
from pathlib import Path

import numpy as np
import pytest
import yaml

from hydroarm_control.bags.errors import (
    BagError,
    BagNotFoundError,
    BagWriteError,
    MissingTopicError,
)
from hydroarm_control.bags.metadata import RUN_INFO_KEY
from hydroarm_control.bags.reader import Bag
from hydroarm_control.bags.recording import (
    Recording,
    TopicFilter,
    build_run_info,
    subscription_qos,
)
from hydroarm_control.bags.schemas import LATCHED, QosProfile
from hydroarm_control.bags.writer import BagWriter
from test.bags import synthetic as syn


def _write_sample(path: Path, n: int = 300) -> dict[str, list[bytes]]:
    sent: dict[str, list[bytes]] = {"/hydroarm/joint_states": [], "/hydroarm/hps_state": []}
    with BagWriter(path, run_info={"method": "flow_optimization", "k": -1000}) as w:
        a = w.add_topic("/hydroarm/joint_states", "sensor_msgs/msg/JointState")
        b = w.add_topic("/hydroarm/hps_state", "diagnostic_msgs/msg/DiagnosticArray", LATCHED)
        for i in range(n):
            t = i * 10_000_000
            ra = syn.joint_state(t, np.full(7, i * 0.01), np.ones(7))
            rb = syn.diagnostic(t, "hps", {"pump_flow": i * 1e-6})
            w.write(a, t, ra)
            w.write(b, t, rb)
            sent["/hydroarm/joint_states"].append(ra)
            sent["/hydroarm/hps_state"].append(rb)
    return sent


def test_bag_reads_back_every_message_byte_for_byte(tmp_path):
    sent = _write_sample(tmp_path / "run")
    with Bag(tmp_path / "run") as bag:
        assert {t: s.count for t, s in bag.topics.items()} == {k: 300 for k in sent}
        got: dict[str, list[bytes]] = {k: [] for k in sent}
        for topic, _, data in bag.raw_messages():
            got[topic].append(bytes(data))
        assert got == sent
        assert bag.run_info == {"method": "flow_optimization", "k": -1000}
        assert bag.duration == pytest.approx(2.99)


def test_rosbags_and_mcap_readers_open_the_bag(tmp_path):
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader

    sent = _write_sample(tmp_path / "run", 50)
    with Reader(tmp_path / "run") as r:
        assert r.message_count == 100
        by_topic = {c.topic: c for c in r.connections}
        assert by_topic["/hydroarm/hps_state"].ext.offered_qos_profiles[0].durability.name \
            == "TRANSIENT_LOCAL"
        data = [bytes(d) for c, _, d in r.messages([by_topic["/hydroarm/joint_states"]])]
        assert data == sent["/hydroarm/joint_states"]
    meta = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())
    assert RUN_INFO_KEY in meta["rosbag2_bagfile_information"]["custom_data"]
    with open(tmp_path / "run" / "run_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 100
        schemas = {s.name: s for s in summary.schemas.values()}
        assert schemas["sensor_msgs/msg/JointState"].encoding == "ros2msg"
        assert b"float64[] position" in schemas["sensor_msgs/msg/JointState"].data
        assert reader.get_header().profile == "ros2"


def test_metadata_yaml_exists_while_recording_and_is_refreshed(tmp_path):
    clock = [0.0]
    w = BagWriter(tmp_path / "run", monotonic=lambda: clock[0], metadata_period=1.0).open()
    meta = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())
    assert meta["rosbag2_bagfile_information"]["message_count"] == 0
    c = w.add_topic("/hydroarm/joint_states", "sensor_msgs/msg/JointState")
    for i in range(10):
        clock[0] = i * 0.3
        w.write(c, i, syn.joint_state(i, np.zeros(7), np.zeros(7)))
    info = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())
    counted = info["rosbag2_bagfile_information"]["message_count"]
    assert 7 <= counted < 10  # refreshed at t = 1.2 s and 2.4 s, not after every message
    w.close()
    info = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())
    assert info["rosbag2_bagfile_information"]["message_count"] == 10


def test_writer_refuses_an_existing_bag_and_an_unwritable_path(tmp_path):
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagWriteError, match="exists already"):
        BagWriter(tmp_path / "exists").open()
    (tmp_path / "afile").write_text("x")
    with pytest.raises(BagWriteError, match="cannot create bag directory"):
        BagWriter(tmp_path / "afile" / "bag").open()
    with pytest.raises(BagWriteError, match="MB free"):
        BagWriter(tmp_path / "big", min_free_bytes=10**18).open()


class _FullDisk(io.RawIOBase):
    """A file that accepts `room` bytes, then fails every write with ENOSPC."""

    def __init__(self, room: int) -> None:
        self.room = room
        self.pos = 0

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = 0) -> int:
        assert (offset, whence) == (0, 1), "only tell() is used"
        return self.pos

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:  # type: ignore[no-untyped-def]
        if len(b) > self.room:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.room -= len(b)
        self.pos += len(b)
        return len(b)


def test_disk_full_is_a_clear_error_and_the_recording_stops_loudly(tmp_path):
    clock = [0.0]
    w = BagWriter(tmp_path / "run", opener=lambda p: io.BufferedWriter(_FullDisk(4000)),
                  monotonic=lambda: clock[0], flush_period=0.1)
    rec = Recording(tmp_path / "run", writer=w).open()
    rec.declare("/hydroarm/joint_states", "sensor_msgs/msg/JointState", QosProfile())
    with pytest.raises(BagWriteError, match="disk full"):
        for i in range(10_000):
            clock[0] = i * 0.05
            rec.record("/hydroarm/joint_states", syn.joint_state(i, np.zeros(7), np.zeros(7)), i)
    assert rec.failed is not None and "disk full" in str(rec.failed)
    written = rec.stats.written
    rec.record("/hydroarm/joint_states", b"\x00\x01\x00\x00", 1)  # inert after the failure
    assert rec.stats.written == written
    with pytest.raises(BagWriteError, match="disk full"):
        rec.close()


def test_reader_errors_name_the_problem(tmp_path):
    with pytest.raises(BagNotFoundError, match="no such bag"):
        Bag(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagNotFoundError, match="not a bag"):
        Bag(tmp_path / "empty")
    _write_sample(tmp_path / "run", 5)
    with Bag(tmp_path / "run") as bag, pytest.raises(MissingTopicError, match="/hydroarm/status"):
        bag.require("/hydroarm/status")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "metadata.yaml").write_text("rosbag2_bagfile_information: [1, 2")
    with pytest.raises(BagError, match="not valid YAML"):
        Bag(tmp_path / "bad")


def test_lone_mcap_file_opens_with_its_run_info(tmp_path):
    _write_sample(tmp_path / "run", 5)
    (tmp_path / "run" / "metadata.yaml").unlink()
    with Bag(tmp_path / "run" / "run_0.mcap") as bag:
        assert bag.message_count == 10
        assert bag.run_info["method"] == "flow_optimization"


def test_topic_filter_and_qos_matching():
    f = TopicFilter(prefix="/hydroarm", extra=("/clock",), exclude=("/hydroarm/cmd_vel",))
    assert f.wants("/hydroarm/joint_states") and f.wants("/clock")
    assert not f.wants("/hydroarmx/joint_states") and not f.wants("/hydroarm/cmd_vel")
    assert not f.wants("/rosout") and not f.wants("/diagnostics")
    assert "/hydroarm/joint_states" in [n for n, _, _ in f.contract_topics()]
    only = TopicFilter(explicit=("/a",))
    assert only.wants("/a") and not only.wants("/hydroarm/joint_states")
    with pytest.raises(BagError, match="absolute"):
        TopicFilter(extra=("clock",))
    be = QosProfile("best_effort")
    assert subscription_qos([QosProfile(), be], QosProfile(), 50).reliability == "best_effort"
    assert subscription_qos([QosProfile(), QosProfile()], QosProfile(), 50) == QosProfile(depth=50)
    assert subscription_qos([LATCHED], QosProfile(), 5).durability == "transient_local"
    assert subscription_qos([], LATCHED, 7) == QosProfile("reliable", "transient_local", 7)


def test_run_info_merges_json_and_named_fields():
    assert build_run_info('{"q_max_lpm": 17}', method="anti_saturation", run="") == {
        "q_max_lpm": 17, "method": "anti_saturation"}
    assert build_run_info('{"method": "x"}', method="y") == {"method": "x"}
    with pytest.raises(BagError, match="not valid JSON"):
        build_run_info("{nope")
    with pytest.raises(BagError, match="JSON object"):
        build_run_info("[1, 2]")
