"""control_chain --realtime: option parsing, and a clear message where the OS refuses."""

from __future__ import annotations

import os

import pytest

from hydroarm_control.nodes import control_chain as cc


def test_realtime_options_are_taken_before_ros_args_only() -> None:
    opts, rest = cc._realtime_options(["control_chain", "--realtime", "--cpu", "0",
                                       "--ros-args", "-p", "a:=1", "--cpu", "3"])
    assert opts == {"cpu": 0}
    assert rest == ["control_chain", "--ros-args", "-p", "a:=1", "--cpu", "3"]
    assert cc._realtime_options(["control_chain", "--ros-args"]) == (None, ["control_chain",
                                                                             "--ros-args"])
    assert cc._realtime_options(["x", "--rt-priority", "10"])[0] == {"priority": 10}
    with pytest.raises(SystemExit, match="--cpu needs a non-negative integer"):
        cc._realtime_options(["x", "--cpu", "one"])


def test_refused_scheduling_is_said_plainly(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[int, int]] = []

    def refuse(pid: int, policy: int, param: object) -> None:
        calls.append((pid, policy))
        raise PermissionError(1, "Operation not permitted")

    def no_affinity(pid: int, cpus: object) -> None:
        raise OSError(22, "Invalid argument")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_setaffinity", no_affinity)
    lines = cc.apply_realtime(priority=50, cpu=0)
    assert calls == [(0, os.SCHED_FIFO)]
    assert any("SCHED_FIFO priority 50 not permitted" in line and "CAP_SYS_NICE" in line
               for line in lines)
    assert any(line.startswith("CPU affinity 0 not set") for line in lines)
