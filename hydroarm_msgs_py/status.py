"""Status codes of the flow optimizer (`status` topic, std_msgs/Int8), MoveIt Servo style.

A client acts on the code; `flow_estimate` carries the numbers (k_n, flows) behind it.
When several hold at once the most severe (largest code) is published.
"""

from __future__ import annotations

from enum import IntEnum


class Status(IntEnum):
    OK = 0
    FLOW_SATURATED = 1  # demand exceeded the flow threshold; velocities scaled by k_n (eq 20)
    JOINT_NEAR_LIMIT = 2  # a joint is inside the joint-limit term's active zone (eq 32)
    APPROACHING_SINGULARITY = 3  # manipulability below threshold: damped least squares in use
    HALTED_AT_SINGULARITY = 4  # too close to a singularity to move: zero velocity commanded
    STALE_COMMAND = 5  # no endpoint velocity command within the timeout: zero velocity
    STALE_JOINT_STATE = 6  # no fresh joint state: zero velocity
    INPUT_REJECTED = 7  # the last input was malformed (NaN, wrong length, unknown joints, stamp)
    PAUSED = 8  # paused through the pause service: holding still
