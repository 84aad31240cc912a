"""The safety envelope before the valves (issue 12): ROS-free checks fed from config."""

from hydroarm_control.safety.envelope import (
    SETPOINT_REASONS,
    STATE_REASONS,
    EnvelopeLimits,
    SetpointCheck,
    StateCheck,
    ValveRateLimiter,
)
from hydroarm_control.safety.errors import EnvelopeSettingsError, EnvelopeViolation, SafetyError

__all__ = ["SETPOINT_REASONS", "STATE_REASONS", "EnvelopeLimits", "EnvelopeSettingsError",
           "EnvelopeViolation", "SafetyError", "SetpointCheck", "StateCheck", "ValveRateLimiter"]
