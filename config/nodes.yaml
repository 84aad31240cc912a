# ROS 2 parameters of the hydroarm nodes, in the rcl params-file format:
#
#   ros2 run hydroarm planner --ros-args --params-file config/nodes.yaml -p use_sim_time:=true
#
# Every value here is the node's built-in default, written out so the knobs are easy to find and
# change; a node run without this file behaves the same. The arm, the gains (k_v, k, k_m, PID),
# the supply (Q_max, Q_f, Q_l, pressure), the circle and the start pose default to
# config/hydroarm.yaml (the one source of truth) and are not repeated here; set them here or with
# -p to override (e.g. `method`, `q_max_lpm`). Units are in the names; docs/nodes.md lists every
# parameter with its range. Floating-point parameters accept integers (10 means 10.0).
#
# The keys are `/**/<node>`: they match the node in any namespace (the default /hydroarm, or the
# one given by `--ros-args -r __ns:=/arm2` or a launch file). A bare `planner:` would match only
# a node in the root namespace. The topics are relative names in the node's namespace; the old
# `prefix` parameter is retired (docs/nodes.md, "Names and namespaces").

/**/target_generator:
  ros__parameters:
    start_time_s: 0.0                 # eq 36's t = time - start_time_s (sim time with sim_plant)
    duration_s: 0.0                   # publish targets for this long; 0: no end
    preview_s: 0.0                    # also publish target_preview this far ahead (preview method; 3.0)

/**/planner:
  ros__parameters:
    teleop_timeout_s: 0.75            # a twist that starts a command holds this long (keyboard)
    teleop_stream_timeout_s: 0.2      # a twist in a stream holds this long (key release -> stop)
    teleop_stamp_max_age_s: 1.0       # TwistStamped window (stamp 0 = now)
    teleop_stamp_max_future_s: 0.5
    cmd_vel_type: auto                # auto (follow the publishers), twist or twist_stamped
    target_wait_s: 2.5                # wall-time wait for a scheduled target (lock-step)
    target_timeout_s: 0.0             # without a schedule: target freshness (0: 3 periods)
    stamp_max_future_s: 0.5
    stamp_max_age_s: 1.0
    stamp_max_lead_s: 0.05      # use_sim_time: inputs further ahead of the clock are rejected

/**/flow_optimizer:
  ros__parameters:
    resync_threshold_deg: 10.0        # re-synchronise the setpoint to the measured joints
    limit_margin_deg: 0.5             # setpoints stay this far inside the joint limits
    optimal_time_budget_ms: 5.0       # optimal method: CPU budget per QP; 0 = off (lock-step)
    halt_manipulability: 1.0e-4       # below: HALTED_AT_SINGULARITY
    joint_state_timeout_s: 0.05
    command_timeout_s: 0.2            # STALE_COMMAND status after this
    stamp_max_future_s: 0.5
    stamp_max_age_s: 1.0
    stamp_max_lead_s: 0.05      # use_sim_time: inputs further ahead of the clock are rejected

/**/valve_controller:
  ros__parameters:
    stale_timeout_s: 0.05             # joint states older than this: valves to null
    setpoint_timeout_s: 0.1           # setpoints stopped for this long: valves to null
    max_gap_s: 0.0                    # PID reset after a larger stamp gap (0: 5 periods)
    check_rate_hz: 50.0
    stamp_max_future_s: 0.5
    stamp_max_age_s: 1.0
    stamp_max_lead_s: 0.05      # use_sim_time: inputs further ahead of the clock are rejected

/**/sim_plant:
  ros__parameters:
    duration_s: 0.0                   # exit after this sim time; 0: run forever
    lockstep: true                    # false: free-run on a wall timer at the control rate
    real_time_factor: 0.0             # lock-step pace; 0: as fast as the chain answers
    step_timeout_s: 1.0               # wall time to wait for a step's valve command
    max_resends: 2                    # re-sends of a step before the valves are nulled
    command_timeout_s: 0.05           # free-run: older valve commands are nulled
    wait_for_subscribers: 0           # hold step 0 until this many joint_states subscribers
    sim_config: ""                    # empty: the shipped config/sim.yaml
