"""Executables with one injected bug, for test_callback_faults.py: the Nth call of one
callback raises RuntimeError once (a bug the node did not expect); everything else is the
shipped node.

    python -m test.nodes.faulty valve_controller 20 --ros-args ...   # the 20th joint_setpoint
    python -m test.nodes.faulty control_chain 20 --ros-args ...      # the 20th joint state
"""

from __future__ import annotations

import sys
from typing import Any

from sensor_msgs.msg import JointState

from hydroarm_control.nodes.common import run_node
from hydroarm_control.nodes.control_chain import ControlChainNode
from hydroarm_control.nodes.valve_controller import ValveControllerNode


class FaultyValveController(ValveControllerNode):
    fail_at = 0

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.calls = 0

    def on_setpoint(self, msg: JointState) -> None:
        self.calls += 1
        if self.calls == self.fail_at:
            raise RuntimeError("injected bug in on_setpoint")
        super().on_setpoint(msg)


class FaultyControlChain(ControlChainNode):
    fail_at = 0

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.calls = 0

    def on_joint_state(self, msg: JointState) -> None:
        self.calls += 1
        if self.calls == self.fail_at:
            raise RuntimeError("injected bug in the chain's joint-state step")
        super().on_joint_state(msg)


def main(argv: list[str]) -> int:
    kind, fail_at, rest = argv[1], int(argv[2]), [argv[0], *argv[3:]]
    cls = {"valve_controller": FaultyValveController, "control_chain": FaultyControlChain}[kind]
    cls.fail_at = fail_at
    return run_node(cls, rest)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
