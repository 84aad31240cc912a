"""`hydroarm-bag` on rosbag2 bags it did not write (issue 15 item 7).

The bags come from rosbags' rosbag2 writer with a custom message type (test/bags/foreign.py):
the reader must take the types from the bag's own schemas.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from hydroarm_control.bags import Bag
from hydroarm_control.bags.cli import main
from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.export import export_csv
from hydroarm_control.bags.schemas import is_known_type
from test.bags import foreign


@pytest.fixture()
def bag(tmp_path: Path) -> foreign.ForeignBag:
    return foreign.write_foreign_bag(tmp_path / "foreign")


def _read_csv(path: str) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    return rows[0], [dict(zip(rows[0], r, strict=True)) for r in rows[1:]]


def test_messages_of_a_type_no_typestore_knows_decode_from_the_bags_schema(bag) -> None:
    assert not is_known_type(foreign.ARRAYS_TYPE)  # so only the bag's schema can decode it
    with Bag(bag.path) as b:
        got = list(b.messages("/arrays"))
    assert [t for t, _ in got] == bag.times
    for (_, msg), sent in zip(got, bag.arrays, strict=True):
        assert msg.flag == sent.flag and msg.mode == sent.mode
        np.testing.assert_array_equal(msg.fixed, sent.fixed)
        np.testing.assert_array_equal(msg.values, sent.values)
        assert msg.names == sent.names
        assert [i.label for i in msg.inners] == [i.label for i in sent.inners]
        assert msg.pair[1].x == sent.pair[1].x


def test_export_has_the_definitions_columns_without_constants_and_with_empty_lists(
        bag, tmp_path: Path) -> None:
    files = {f.topic: f for f in export_csv(bag.path, tmp_path / "csv")}
    assert files["/arrays"].rows == len(bag.arrays)
    header, rows = _read_csv(files["/arrays"].path)
    # The columns follow the definition: no MODE_A/GREETING constants, and the lists that are
    # empty in the first message still have their column.
    assert header == ["log_time_ns", *foreign.ARRAYS_COLUMNS]
    for row, sent, t in zip(rows, bag.arrays, bag.times, strict=True):
        assert int(row["log_time_ns"]) == t
        assert [float(row[f"fixed[{k}]"]) for k in range(3)] == sent.fixed.tolist()
        assert json.loads(row["values"]) == sent.values.tolist()
        assert json.loads(row["names"]) == sent.names
        assert json.loads(row["inners"]) == [{"x": float(i.x), "label": i.label}
                                             for i in sent.inners]
        assert row["pair[1].label"] == "b" and math.isclose(float(row["pair[1].x"]),
                                                            float(sent.pair[1].x))
    header, rows = _read_csv(files["/rosout"].path)
    assert header == ["log_time_ns", "stamp.sec", "stamp.nanosec", "level", "name", "msg",
                      "file", "function", "line"]  # Log's DEBUG..FATAL are constants
    assert [r["msg"] for r in rows] == [m.msg for m in bag.logs]


def test_export_cli_on_a_foreign_bag_exits_0(bag, tmp_path: Path, capsys) -> None:
    assert main(["export", str(bag.path), "--csv", str(tmp_path / "out")]) == 0
    assert "arrays.csv" in capsys.readouterr().out


# ---- recover keeps what it can read and refuses to merge unrelated files ----------------


def _meta(bag_dir: Path) -> dict:
    return yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def _summary_start(f: Path) -> int:
    with open(f, "rb") as fh:
        return _footer(fh)


def _footer(fh) -> int:  # type: ignore[no-untyped-def]
    """summary_start of an MCAP footer (the 8 bytes after opcode and length)."""
    import struct

    fh.seek(-37, 2)  # footer record (1 + 8 + 20 bytes) + magic (8)
    opcode, _length, summary_start = struct.unpack("<BQQ", fh.read(17))
    assert opcode == 0x02
    return summary_start


def test_recover_of_a_complete_bag_changes_nothing_and_of_a_stale_one_only_the_counts(
        bag) -> None:
    from hydroarm_control.bags.recover import recover

    before = (bag.path / "metadata.yaml").read_bytes()
    report = recover(bag.path)
    assert report.was_complete and not report.metadata_changed
    assert (bag.path / "metadata.yaml").read_bytes() == before  # hashes, QoS, version kept
    # A metadata.yaml whose counts are wrong: only the counts change.
    meta = yaml.safe_load(before)
    info = meta["rosbag2_bagfile_information"]
    info["topics_with_message_count"][0]["message_count"] = 99
    info["message_count"] = 105
    (bag.path / "metadata.yaml").write_text(yaml.safe_dump(meta))
    report = recover(bag.path)
    assert report.was_complete and report.metadata_changed
    assert _meta(bag.path) == yaml.safe_load(before)["rosbag2_bagfile_information"]


def test_a_truncated_foreign_bag_needs_recover_and_keeps_hashes_and_qos(bag, capsys) -> None:
    from hydroarm_control.bags.info import bag_info
    from hydroarm_control.bags.recover import recover

    mcap = next(bag.path.glob("*.mcap"))
    before = _meta(bag.path)
    os.truncate(mcap, _summary_start(mcap) + 10)  # the summary is gone, the data complete
    info = bag_info(bag.path)
    assert info["status"] == "needs recover" and "recover" in info["problem"]
    assert info["message_count"] == 12  # what metadata.yaml claims, marked as such
    assert main(["info", str(bag.path)]) == 0
    assert "needs recover" in capsys.readouterr().out
    report = recover(bag.path)
    assert not report.was_complete and report.message_count == 12
    after = _meta(bag.path)
    for old, new in zip(before["topics_with_message_count"],
                        after["topics_with_message_count"], strict=True):
        assert new["topic_metadata"] == old["topic_metadata"]  # hash and both QoS entries
        assert new["message_count"] == old["message_count"]
    assert len(after["topics_with_message_count"][0]["topic_metadata"]
               ["offered_qos_profiles"]) == 2
    for key in ("version", "custom_data", "ros_distro", "compression_format"):
        assert after[key] == before[key], key
    with Bag(bag.path) as b:
        assert [t for t, _ in b.messages("/arrays")] == bag.times
    assert bag_info(bag.path)["status"] == "complete"


def test_recover_without_metadata_rebuilds_it_from_the_channels_and_the_rosbag2_record(
        tmp_path: Path) -> None:
    from hydroarm_control.bags.recover import recover

    fb = foreign.write_foreign_bag(tmp_path / "b", custom_data={"operator": "ada"})
    before = _meta(fb.path)
    (fb.path / "metadata.yaml").unlink()
    recover(fb.path)
    after = _meta(fb.path)
    assert after["custom_data"] == {"operator": "ada"}  # from the MCAP's rosbag2 record
    assert after["ros_distro"] == before["ros_distro"] == "rosbags"
    qos = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
           for t in after["topics_with_message_count"]}
    assert qos == {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
                   for t in before["topics_with_message_count"]}


def test_recover_refuses_to_merge_files_that_are_not_one_bag(tmp_path: Path, capsys) -> None:
    from hydroarm_control.bags.errors import BagError
    from hydroarm_control.bags.recover import recover

    a = foreign.write_foreign_bag(tmp_path / "a")
    b = foreign.write_foreign_bag(tmp_path / "b", count=3)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    shutil.copy(next(a.path.glob("*.mcap")), mixed / "a.mcap")
    shutil.copy(next(b.path.glob("*.mcap")), mixed / "b.mcap")
    with pytest.raises(BagError, match="not one bag"):
        recover(mixed)
    assert main(["recover", str(mixed)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a.mcap, b.mcap" in err
    assert not (mixed / "metadata.yaml").exists()
    # A stray file next to a bag's listed files is refused too ...
    shutil.copy(mixed / "b.mcap", a.path / "stray.mcap")
    with pytest.raises(BagError, match="stray.mcap not part of the bag"):
        recover(a.path)
    # ... while one file alone can be recovered, and split files of one name are one bag.
    assert recover(mixed / "a.mcap").message_count == 12
    split = tmp_path / "split"
    split.mkdir()
    shutil.copy(mixed / "a.mcap", split / "split_0.mcap")
    shutil.copy(mixed / "b.mcap", split / "split_1.mcap")
    report = recover(split)
    assert report.message_count == 12 + 6
    assert _meta(split)["relative_file_paths"] == ["split_0.mcap", "split_1.mcap"]


def test_a_lone_mcap_keeps_custom_data_and_ros_distro(tmp_path: Path) -> None:
    """The rosbag2 metadata record: rosbags writes it as rosbag2 does, hydroarm's writer
    too; a lone .mcap read back has custom_data and ros_distro."""
    from mcap.reader import make_reader

    from hydroarm_control.bags.writer import BagWriter
    from test.bags import synthetic as syn

    fb = foreign.write_foreign_bag(tmp_path / "f", custom_data={"k": "v"})
    lone = tmp_path / "lone"
    lone.mkdir()
    shutil.copy(next(fb.path.glob("*.mcap")), lone / "f.mcap")
    with Bag(lone / "f.mcap") as b:
        assert b.custom_data == {"k": "v"} and b.ros_distro == "rosbags"
    with BagWriter(tmp_path / "h", run_info={"method": "pseudo_inverse"},
                   custom_data={"site": "lab"}) as w:
        c = w.add_topic("/hydroarm/joint_states", "sensor_msgs/msg/JointState")
        w.write(c, 5, syn.joint_state(5, np.zeros(7), np.zeros(7)))
    mcap = tmp_path / "h" / "h_0.mcap"
    with open(mcap, "rb") as fh:
        records = [r for r in make_reader(fh).iter_metadata() if r.name == "rosbag2"]
    assert len(records) == 2  # at open (survives a crash) and at close, like rosbag2
    final = yaml.safe_load(records[-1].metadata["serialized_metadata"])
    assert final == _meta(tmp_path / "h")  # rosbag2's serialisation: metadata.yaml's content
    shutil.copy(mcap, lone / "h.mcap")
    with Bag(lone / "h.mcap") as b:
        assert b.custom_data["site"] == "lab" and b.ros_distro == "jazzy"
        assert b.run_info == {"method": "pseudo_inverse"}


def test_garbage_metadata_is_a_one_line_error(bag, capsys) -> None:
    (bag.path / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  a: [1,\n  b: }\n")
    for argv in (["info", str(bag.path)], ["export", str(bag.path), "--csv", "/nonexistent/x"]):
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert err.startswith("ERROR: ") and err.count("\n") == 1, err
        assert "metadata.yaml is not valid YAML" in err and "line 3" in err


def test_qos_profiles_round_trip_every_field_and_read_metadata_v8_integers() -> None:
    from hydroarm_control.bags.schemas import QosProfile

    for q in foreign._qos():
        entry = yaml.safe_load(yaml.safe_dump([{
            "history": "keep_last", "depth": q.depth, "reliability": q.reliability.name.lower(),
            "durability": q.durability.name.lower(),
            "deadline": {"sec": q.deadline.sec, "nsec": q.deadline.nsec},
            "lifespan": {"sec": q.lifespan.sec, "nsec": q.lifespan.nsec},
            "liveliness": "automatic", "liveliness_lease_duration": {
                "sec": q.liveliness_lease_duration.sec, "nsec": q.liveliness_lease_duration.nsec},
            "avoid_ros_namespace_conventions": False}]))[0]
        assert QosProfile.from_metadata(entry).as_metadata() == entry
    v8 = {"history": 1, "depth": 5, "reliability": 2, "durability": 1, "liveliness": 1,
          "deadline": {"sec": 0, "nsec": 0}, "lifespan": {"sec": 0, "nsec": 0},
          "liveliness_lease_duration": {"sec": 0, "nsec": 0},
          "avoid_ros_namespace_conventions": False}
    q = QosProfile.from_metadata(v8)
    assert (q.history, q.reliability, q.durability, q.liveliness) == (
        "keep_last", "best_effort", "transient_local", "automatic")


def test_replay_of_a_type_without_its_python_package_is_a_one_line_error(bag, capsys) -> None:
    assert main(["replay", str(bag.path), "--wait", "0"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "/arrays (hydroarm_test_msgs/msg/Arrays)" in err
    assert "/rosout" not in err  # rcl_interfaces/Log is importable: only the custom type


def test_service_events_empty_types_and_ros1_names_decode_as_rosbag2_writes_them(
        tmp_path: Path) -> None:
    sent = foreign.write_rosbag2_quirks_bag(tmp_path / "q")
    with Bag(tmp_path / "q") as b:
        events = [m for _, m in b.messages("/echo/_service_event")]
        assert len(list(b.messages("/nothing"))) == 4
        assert [m.a for _, m in b.messages("/plain")] == [100, 101, 102, 103]
    for got, ev in zip(events, sent["/echo/_service_event"], strict=True):
        assert got.info.event_type == ev.info.event_type
        assert got.info.sequence_number == ev.info.sequence_number
        assert [r.text for r in got.request] == [r.text for r in ev.request]
        assert [r.echoes for r in got.response] == [r.echoes for r in ev.response]
    files = {f.topic: f for f in export_csv(tmp_path / "q", tmp_path / "csv")}
    assert set(files) == {"/echo/_service_event", "/nothing", "/plain"}
    header, rows = _read_csv(files["/echo/_service_event"].path)
    assert header[-2:] == ["request", "response"] and "info.sequence_number" in header
    assert json.loads(rows[0]["request"]) == [{"text": "hi0", "times": 0}]
    assert json.loads(rows[1]["response"]) == [{"echoes": ["hi1"]}]


def test_export_skips_a_topic_it_cannot_decode_and_says_so(tmp_path: Path, capsys) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    with Writer(tmp_path / "b", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        good = w.add_connection("/plain", "hydroarm_test_msgs/msg/Plain", msgdef="int32 a\n",
                                rihs01="RIHS01_" + "3" * 64)
        bad = w.add_connection("/broken", "hydroarm_test_msgs/msg/Broken",
                               msgdef="this is ! not a message definition",
                               rihs01="RIHS01_" + "4" * 64)
        w.write(good, 1, b"\x00\x01\x00\x00\x07\x00\x00\x00")
        w.write(bad, 2, b"\x00\x01\x00\x00")
    skipped: list[str] = []
    files = export_csv(tmp_path / "b", tmp_path / "csv", on_skip=lambda t, _: skipped.append(t))
    assert skipped == ["/broken"] and [f.topic for f in files] == ["/plain"]
    _, rows = _read_csv(files[0].path)
    assert rows == [{"log_time_ns": "1", "a": "7"}]
    with pytest.raises(BagError, match="cannot decode hydroarm_test_msgs/msg/Broken: its "
                                       "schema does not parse"):
        export_csv(tmp_path / "b", tmp_path / "csv2", topics=["/broken"])
    assert main(["export", str(tmp_path / "b"), "--csv", str(tmp_path / "csv3")]) == 0
    err = capsys.readouterr().err
    assert err.startswith("WARNING: skipped /broken: ") and err.count("\n") == 1
