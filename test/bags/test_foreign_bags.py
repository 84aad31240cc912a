"""`hydroarm-bag` on rosbag2 bags it did not write (issue 15 item 7).

The bags come from rosbags' rosbag2 writer with a custom message type (test/bags/foreign.py):
the reader must take the types from the bag's own schemas.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from hydroarm_control.bags import Bag
from hydroarm_control.bags.cli import main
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
