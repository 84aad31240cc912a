# hydroarm: the UDP link to a real-time target (issue 8, paper Section 4.1 / Figure 6).
#
# One file, two readers: `hardware_bridge` takes it as a ROS params file
# (`--ros-args --params-file config/bridge.yaml`), and hydroarm_control.bridge.config reads the same
# keys for the ROS-free core and for `fake_target`. Units are in the key names; SI on the wire.
#
# Loopback defaults: both ends on 127.0.0.1, so nothing leaves the machine until you point the
# addresses at the dedicated network card facing the target (docs/hardware_bridge.md, "Connecting
# a real arm"). 0.0.0.0 is refused: the bridge binds to one interface address only.
#
# `/**/hardware_bridge` matches the node in any namespace (the default /hydroarm, or -r __ns:=...).
# The bridge is a lifecycle (managed) node: it starts unconfigured; `ros2 lifecycle set
# /hydroarm/hardware_bridge configure` opens the link, `activate` starts commanding
# (docs/hardware_bridge.md, "Lifecycle"). `autostart: true` does both at start-up.
/**/hardware_bridge:
  ros__parameters:
    autostart: false             # true: configure and activate at start-up (no lifecycle manager)
    peer_check_timeout_s: 2.0    # configure fails unless a valid state comes within this (0: off)
    mode: valve                  # valve: forward valve_command; setpoint: forward joint_setpoint
    local_address: 127.0.0.1     # the host's address on the link (bind address)
    local_port: 25001            # the host's UDP port (the target sends states here)
    peer_address: 127.0.0.1      # the target's address; datagrams from anywhere else are dropped
    peer_port: 25000             # the target's UDP port; datagrams from any other port are dropped
    state_timeout_s: 0.05        # no valid state for this long: stale status (diagnostics ERROR)
    command_timeout_s: 0.1       # no valid ROS command for this long: WARN, logged; and the
                                 # oldest command stamp accepted
    command_deadline_s: 0.015    # no valid ROS command this long after the previous one (1.5
                                 # control periods: one missed): null valves to the target at once
    max_state_age_s: 0.05        # a state older than this (sender timestamp) is dropped as stale
    clock: relative              # relative: learn the target's clock offset; synchronized: PTP/NTP
    clock_window_s: 2.0          # window of the minimum-delay clock-offset estimate (relative)
    resync_after_s: 1.0          # silent this long: a new session needs a fresh handshake (the
                                 # state acks a command sent since); old datagrams stay dropped
    null_period_s: 0.01          # while commands are stale or rejected, nulls are sent this often
    setpoint_position_margin_deg: 1.0  # setpoint mode: positions beyond limits +- margin rejected
    setpoint_velocity_scale: 1.5 # setpoint mode: |velocity| beyond scale * velocity limit rejected
    watchdog_period_s: 0.005     # how often the timeouts are checked
    diagnostics_period_s: 1.0    # periodic /diagnostics (transitions are published at once)

# The fake real-time target (`fake_target`): the simulated plant behind the same datagrams.
# Command-line options override these; see `fake_target --help`.
fake_target:
  ros__parameters:
    local_address: 127.0.0.1
    local_port: 25000
    peer_address: 127.0.0.1      # the bridge
    peer_port: 25001
    period_s: 0.01               # control and state period of the target (the paper's 10 ms)
    trigger: period              # period: a state every period; command: also one in reply to
                                 # every accepted command (host-triggered targets, the benchmark)
    command_timeout_s: 0.1       # the target's own watchdog: no valid command -> valves null
    max_command_age_s: 0.05
    clock: relative
    clock_window_s: 2.0
    resync_after_s: 1.0
    impairments:                 # injected on both directions (seeded, reproducible)
      direction: both            # both | state | command
      drop: 0.0                  # probability a datagram is lost
      duplicate: 0.0             # probability a datagram is sent twice
      reorder: 0.0               # probability a datagram is held back behind the next one
      corrupt: 0.0               # probability one byte of a datagram is flipped
      delay_s: 0.0               # fixed one-way delay
      jitter_s: 0.0              # extra delay, uniform in [0, jitter_s]
      seed: 0
