"""The safety envelope before the valves (issue 12): ROS-free checks fed from config."""

from hydroarm_control.safety.envelope import (
    SETPOINT_REASONS,
    STATE_REASONS,
    EnvelopeLimits,
    EnvelopeViolation,
    SetpointCheck,
    StateCheck,
    ValveRateLimiter,
)

__all__ = ["SETPOINT_REASONS", "STATE_REASONS", "EnvelopeLimits", "EnvelopeViolation",
           "SetpointCheck", "StateCheck", "ValveRateLimiter"]
