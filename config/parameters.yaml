# The node parameters' schema: for every node, each parameter's type (from its default),
# default, range, description and whether it may change at run time. The nodes declare their
# parameters from it (hydroarm_control/nodes/parameters.py: ParameterDescriptor with the
# description, the range and read_only; the same checks at start-up and on a run-time set), and
# docs/nodes.md's parameter tables are generated from it (`make params-doc`; a test fails when
# they differ), as generate_parameter_library does for C++ nodes. Values are what a node uses
# when nothing overrides them (config/nodes.yaml writes the same values out as a params file).
#
# Per parameter:
#   default      a value, or {cfg: <key of config/hydroarm.yaml>} for the value that config
#                gives (the unit is the key's: q_f_lpm in L/min), optionally `inverse: true`
#   range        [lo, hi], inclusive (per element for arrays)
#   length       number of array elements (an integer, or `joints`: one per joint)
#   choices      allowed strings, or {registry: resolution_methods} (the registered names)
#   validate     a named check instead of the type's own (prefix, path, subscribers)
#   dynamic      several types allowed (the named check decides)
#   read_only    false: may change at run time (validated before, applied after the set)
#   description  the descriptor's text (`ros2 param describe`) and the table's meaning
#   doc          more text for the docs table only
#   range_doc    the docs table's range column, where the generated one says too little
# `shared` holds parameters several nodes declare; a node lists them as {shared: <name>} (and
# wait_for_observers, which control_chain declares beside its planner node's own). The
# docs show a shared parameter's text at its first node and "See <that node>." after it.

shared:
  prefix:
    default: ""
    validate: prefix
    description: "Retired: the topics follow the node's namespace (use -r __ns:=/arm2).
      Accepted only empty or equal to the namespace, so old params files still load."
    doc: "Anything else is refused."
  stamp_max_future_s:
    default: 0.5
    range: [0.0, 3600.0]
    description: "Inputs stamped further than this [s] ahead of the node clock are rejected."
  stamp_max_age_s:
    default: 1.0
    range: [0.0, 3600.0]
    description: "Inputs stamped older than this [s] by the node clock are rejected (0: off)."
  stamp_max_lead_s:
    default: 0.05
    range: [0.0, 3600.0]
    description: "Under use_sim_time inputs stamped further than this [s] ahead of the node
      clock are rejected (docs/lockstep.md, recovery rule)."
  wait_for_observers:
    default: 0
    range: [0, 1000]
    description: "control_chain (on its planner node): hold the first answer until every
      topic the chain publishes is matched to this many subscriptions (valve_command to one
      more: its consumer); 0: off. The experiments set 1 (the recorder)."

nodes:
  target_generator:
    prefix: {shared: prefix}
    center_m:
      default: {cfg: planner.circle.center_m}
      range: [-10.0, 10.0]
      length: 3
      description: "Eq 36 circle centre (x0, y0, z0) [m], base frame."
    radius_m:
      default: {cfg: planner.circle.radius_m}
      range: [0.0, 10.0]
      description: "Eq 36 radius R [m]."
    omega_rad_s:
      default: {cfg: planner.circle.omega_rad_s}
      range: [-100.0, 100.0]
      description: "Eq 36 angular velocity omega [rad/s]."
    start_time_s:
      default: 0.0
      range: [0.0, 1.0e+9]
      description: "First target at this time [s] (sim time; from node start without sim
        time); eq 36's t = time - start_time_s."
      doc: "Before it nothing is published (the planner commands zero velocity)."
    duration_s:
      default: 0.0
      range: [0.0, 1.0e+9]
      description: "Publish targets for this long [s] (0: no end)."
      doc: "The experiments use 10 and 30."
    rate_hz:
      default: {cfg: planner.control_period_s, inverse: true}
      range: [0.1, 10000.0]
      description: "Publish rate without sim time [Hz] (with sim time: one per /clock tick)."
    frame_id:
      default: {cfg: arm.base_frame}
      description: "frame_id of the target points."
    preview_s:
      default: 0.0
      range: [0.0, 60.0]
      description: "With each target point also publish the points of the next preview_s
        [s] on target_preview (nav_msgs/Path) for flow_optimizer's preview method (0: off)."
      doc: "The preview method needs its horizon (config/hydroarm.yaml preview:, 2.86 s) and a
        few steps more: 3.0 (docs/preview.md)."
    wait_for_subscribers:
      default: 0
      range: [0, 1000]
      description: "Sim time: hold the target_schedule (so a planner that waits for it holds
        the run) until this many subscriptions match target_point (and target_preview when
        on), so the planner and a recorder get every point (the experiments set 2); 0: only
        until the first /clock tick."

  planner:
    prefix: {shared: prefix}
    control_period_s:
      default: {cfg: planner.control_period_s}
      range: [1.0e-4, 1.0]
      description: "Nominal control period [s] (the paper's 10 ms); the planner runs on
        joint-state events, this sets the default target freshness."
    k_v:
      default: {cfg: planner.k_v}
      range: [1.0e-6, 1000.0]
      description: "Eq 37 gain k_v [1/s]."
    max_speed_m_s:
      default: {cfg: planner.max_speed_m_s}
      range: [1.0e-6, 10.0]
      description: "Endpoint speed limit [m/s] on eq 37 and teleop."
    teleop_timeout_s:
      default: 0.75
      range: [0.001, 10.0]
      description: "A teleop twist that starts a command holds this long [s] (node clock):
        longer than a keyboard's auto-repeat delay (250-660 ms), so a held key does not
        stutter; then ramp to zero / back to the target (said once)."
      doc: "See Teleop."
    teleop_stream_timeout_s:
      default: 0.2
      range: [0.001, 10.0]
      description: "Once twists come as a stream (the previous one less than this ago), each
        holds only this long [s]: releasing a held key stops after this. At most
        teleop_timeout_s."
    teleop_stamp_max_age_s:
      default: 1.0
      range: [0.0, 3600.0]
      description: "TwistStamped stamped older than this [s] by the node clock is rejected (0:
        off). A zero stamp is taken as now."
    teleop_stamp_max_future_s:
      default: 0.5
      range: [0.0, 3600.0]
      description: "TwistStamped stamped further than this [s] ahead of the node clock is
        rejected."
    cmd_vel_type:
      default: auto
      choices: [auto, twist, twist_stamped]
      description: "Message type of cmd_vel: auto (follow its publishers: Twist or
        TwistStamped), twist or twist_stamped."
    target_wait_s:
      default: 2.5
      range: [0.001, 60.0]
      description: "Wall time [s] a step inside the target schedule waits for its target point
        (lock-step); then zero velocity, counted. Longer than sim_plant's step_timeout_s (1 s),
        so a point lost to discovery comes again with the plant's re-sent step first."
    expect_targets:
      default: false
      description: "Lock-step: a target_generator belongs to this run. Until its latched
        target_schedule has arrived every step waits for it, even before the generator's
        publisher is discovered (the experiments set it; without it a slow discovery on a busy
        machine lets the first steps go by as idle)."
    schedule_wait_s:
      default: 10.0
      range: [0.001, 600.0]
      description: "With expect_targets: wall time [s] a step waits for the target_schedule
        before the targets are used as a stream (counted)."
    target_timeout_s:
      default: 0.0
      range: [0.0, 10.0]
      description: "Without a schedule: a target older than this [s] is ignored (0: 3 control
        periods)."
    stamp_max_future_s: {shared: stamp_max_future_s}
    stamp_max_age_s: {shared: stamp_max_age_s}
    stamp_max_lead_s: {shared: stamp_max_lead_s}
    frame_id:
      default: {cfg: arm.base_frame}
      description: "Base frame of target points and twists."
      doc: "\"\" is taken as it."

  flow_optimizer:
    prefix: {shared: prefix}
    method:
      default: {cfg: resolution.method}
      choices: {registry: resolution_methods}
      read_only: false
      description: "Redundancy resolution method (the hydroarm_control.resolution registry)."
      doc: "Changeable at run time."
    limit_handling:
      default: {cfg: resolution.limit_handling}
      range_doc: "true, false"
      description: "Hold the joint speed, valve, acceleration and position limits by saturation
        in the null space (issue 11, docs/resolution.md); false: the paper's equations only
        (pure eq 14 / eq 34), a joint may then pass its limit."
    pump_pace:
      default: {cfg: resolution.teleop_pump_pace}
      range_doc: "true, false"
      description: "Teleop pump pace (issue 11, docs/nodes.md Teleop): while the planner says
        teleop_active, every joint velocity is scaled alike by eq 20's k_n of the method's own
        flows, so a method that asks for more than the pump (eq 14, eq 34) keeps the commanded
        direction; the target stream is never scaled. false: teleop with the paper's equations."
      doc: "The experiments set false."
    q_f_lpm:
      default: {cfg: hydraulics.q_f_lpm}
      range: [0.01, 1000.0]
      description: "Eq 20 flow threshold Q_f [L/min]."
      doc: "q_f + q_leak <= q_max."
    q_max_lpm:
      default: {cfg: hydraulics.q_max_lpm}
      range: [0.01, 1000.0]
      description: "Maximum pump flow Q_max [L/min] (saturated flag)."
    q_leak_lpm:
      default: {cfg: hydraulics.q_leak_lpm}
      range: [0.0, 100.0]
      description: "Leakage Q_l of eq 17 [L/min]."
    k:
      default: {cfg: resolution.k}
      range: [-1.0e+9, 0.0]
      description: "Eq 30 flow-adaptive gain k [rad/m^3] (<= 0 descends the flow)."
    k_m:
      default: {cfg: resolution.k_m}
      range: [0.0, 1.0e+6]
      description: "Eq 34 joint-limit avoidance gain k_m [rad^2/s]."
    optimal_time_budget_ms:
      default: {cfg: optimal.time_budget_ms}
      range: [0.0, 1000.0]
      description: "CPU budget of one optimal-method QP solve [ms]; slower solves fall back to
        anti_saturation_flow_optimization. 0: no budget (iteration cap only), for lock-step
        simulation where a load-dependent fallback breaks reproducibility."
      doc: "The experiments set 0."
    control_period_s:
      default: {cfg: planner.control_period_s}
      range: [1.0e-4, 1.0]
      description: "Control period T [s]: setpoints are integrated over one T."
    resync_threshold_deg:
      default: 10.0
      range: [0.01, 360.0]
      description: "Re-synchronise the setpoint to the measured position when they differ by
        more than this on a joint [deg]."
    limit_margin_deg:
      default: 0.5
      range: [0.0, 30.0]
      description: "Setpoints stay this far inside the joint limits [deg]."
    halt_manipulability:
      default: 1.0e-4
      range: [0.0, 10.0]
      description: "Below this sqrt(det(J J^T)) [m^3] the arm is halted (status 4)."
      doc: "HALTED_AT_SINGULARITY, zero velocity."
    joint_state_timeout_s:
      default: 0.05
      range: [0.001, 10.0]
      description: "A joint state older than this [s] by the node clock is stale: zero
        velocity."
    command_timeout_s:
      default: 0.2
      range: [0.001, 60.0]
      description: "No ee_velocity_cmd for this long [s]: status STALE_COMMAND."
    stamp_max_future_s: {shared: stamp_max_future_s}
    stamp_max_age_s: {shared: stamp_max_age_s}
    stamp_max_lead_s: {shared: stamp_max_lead_s}

  valve_controller:
    prefix: {shared: prefix}
    control_period_s:
      default: {cfg: planner.control_period_s}
      range: [1.0e-4, 1.0]
      description: "Nominal control period [s]: the PID's dt on the first step and after a
        gap."
    max_gap_s:
      default: 0.0
      range: [0.0, 60.0]
      description: "A stamp gap above this [s] resets the PID (0: 5 control periods)."
    stale_timeout_s:
      default: 0.05
      range: [0.001, 10.0]
      description: "Joint states older than this [s] (node clock): valves to null."
    setpoint_timeout_s:
      default: 0.1
      range: [0.001, 60.0]
      description: "No joint setpoint for this long [s] after the first one: valves to null."
    check_rate_hz:
      default: 50.0
      range: [1.0, 1000.0]
      description: "Rate of the staleness check [Hz] (node clock)."
    stamp_max_future_s: {shared: stamp_max_future_s}
    stamp_max_age_s: {shared: stamp_max_age_s}
    stamp_max_lead_s: {shared: stamp_max_lead_s}

  sim_plant:
    prefix: {shared: prefix}
    control_period_s:
      default: {cfg: planner.control_period_s}
      range: [1.0e-4, 1.0]
      description: "Plant step = control period T [s] (sim time per lock-step)."
    start_joints_deg:
      default: {cfg: planner.start_joints_deg}
      range: [-360.0, 360.0]
      length: joints
      description: "Start joint positions [deg] (inside the joint limits)."
      range_doc: "one per joint, inside the joint limits"
    q_max_lpm:
      default: {cfg: hydraulics.q_max_lpm}
      range: [0.01, 1000.0]
      description: "Pump maximum flow Q_max [L/min]."
    supply_pressure_mpa:
      default: {cfg: hydraulics.supply_pressure_mpa}
      range: [0.1, 35.0]
      description: "Supply pressure setpoint [MPa]."
    duration_s:
      default: 0.0
      range: [0.0, 1.0e+9]
      description: "Exit cleanly after this sim time [s] (0: run forever)."
    lockstep:
      default: true
      description: "Lock-step with the chain (deterministic); false: free-run on a wall timer
        at the control rate."
    real_time_factor:
      default: 0.0
      range: [0.0, 1000.0]
      description: "Lock-step pace as a multiple of real time (0: as fast as the chain
        answers)."
      doc: "The schedule starts at the chain's first answer and re-anchors when the loop is
        more than 0.1 s behind it (`hydroarm_sim/pacing.py`): a stall costs wall time, sim
        time never races to catch up."
    step_timeout_s:
      default: 1.0
      range: [0.001, 600.0]
      description: "Wall time [s] to wait for a step's valve command before re-sending it /
        the timeout rule (docs/lockstep.md)."
    max_resends:
      default: 2
      range: [0, 1000]
      description: "Re-sends of a step before the timeout rule nulls the valves."
    command_timeout_s:
      default: 0.05
      range: [0.001, 10.0]
      description: "Free-run: a valve command older than this [s] is replaced by null."
    wait_for_subscribers:
      default: 0
      dynamic: true
      validate: subscribers
      description: "Hold step 0 until this many subscriptions match joint_states (true: 4)."
      range_doc: "integer in [0, 1000], or true (= 4)"
    sim_config:
      default: ""
      validate: path
      description: "Simulator config file (empty: the shipped config/sim.yaml)."

  # Defaults {bridge: key}: config/bridge.yaml's hardware_bridge section (the file the node and
  # fake_target share; docs/hardware_bridge.md).
  hardware_bridge:
    prefix: {shared: prefix}
    autostart:
      default: {bridge: autostart}
      range_doc: "true, false"
      description: "true: configure and activate at start-up; false: a managed node that waits
        for `ros2 lifecycle set ... configure` / `activate`"
    peer_check_timeout_s:
      default: {bridge: peer_check_timeout_s}
      range: [0.0, 60.0]
      description: "configure fails unless a valid target state arrives within this [s] (0: do
        not wait)"
    mode:
      default: {bridge: mode}
      choices: [valve, setpoint]
      description: "valve: forward valve_command; setpoint: forward joint_setpoint"
    local_address:
      default: {bridge: local_address}
      description: "this host's IPv4 address on the link (bind address, never 0.0.0.0)"
    local_port:
      default: {bridge: local_port}
      range: [0, 65535]
      description: "this host's UDP port (0: any free port)"
    peer_address:
      default: {bridge: peer_address}
      description: "the target's IPv4 address; datagrams from elsewhere are dropped"
    peer_port:
      default: {bridge: peer_port}
      range: [1, 65535]
      description: "the target's UDP port; datagrams from other ports are dropped"
    state_timeout_s:
      default: {bridge: state_timeout_s}
      range: [1.0e-3, 10.0]
      description: "no valid state for this long: stale status [s]"
    command_timeout_s:
      default: {bridge: command_timeout_s}
      range: [1.0e-3, 10.0]
      description: "no valid ROS command for this long: WARN; oldest command stamp accepted [s]"
    command_deadline_s:
      default: {bridge: command_deadline_s}
      range: [1.0e-3, 10.0]
      description: "no valid ROS command this long after the previous one (a missed command):
        null valves at once [s]"
    max_state_age_s:
      default: {bridge: max_state_age_s}
      range: [1.0e-3, 10.0]
      description: "states older than this (sender stamp) are stale [s]"
    clock:
      default: {bridge: clock}
      choices: [relative, synchronized]
      description: "relative: learn the target clock offset; synchronized: PTP/NTP clocks"
    clock_window_s:
      default: {bridge: clock_window_s}
      range: [1.0e-3, 3600.0]
      description: "window of the clock-offset estimate [s]"
    resync_after_s:
      default: {bridge: resync_after_s}
      range: [1.0e-3, 3600.0]
      description: "silence after which a new session needs a fresh handshake [s]"
    null_period_s:
      default: {bridge: null_period_s}
      range: [1.0e-4, 1.0]
      description: "period of null valve commands while holding [s]"
    setpoint_position_margin_deg:
      default: {bridge: setpoint_position_margin_deg}
      range: [0.0, 30.0]
      description: "setpoints beyond the joint limits +- this are rejected [deg]"
    setpoint_velocity_scale:
      default: {bridge: setpoint_velocity_scale}
      range: [1.0e-3, 10.0]
      description: "setpoint |velocity| beyond scale * limit is rejected"
    watchdog_period_s:
      default: {bridge: watchdog_period_s}
      range: [1.0e-4, 0.1]
      description: "how often the timeouts are checked [s]"
    diagnostics_period_s:
      default: {bridge: diagnostics_period_s}
      range: [0.01, 60.0]
      description: "period of /diagnostics [s]"
    arm_config:
      default: ""
      validate: path
      description: "path of hydroarm.yaml (empty: the shipped config)"
  bag_recorder:
    output:
      default: ""
      validate: text
      description: "Bag directory to create (must not exist; empty: bags/run_<date>_<time>)."
    prefix:
      default: ""
      validate: text
      description: "Record every topic under this namespace (empty: the recorder's own,
        /hydroarm unless -r __ns:=/arm2)."
    topics:
      default: []
      validate: strings
      description: "Explicit topic list instead of the prefix rule (empty: discover)."
    extra_topics:
      default: [/clock, /diagnostics]
      validate: strings
      description: "Global topics recorded too."
    exclude_topics:
      default: []
      validate: strings
      description: "Never record these topics."
    run_info:
      default: ""
      validate: text
      description: "JSON object describing the run (method, parameters, window, ...); stored in
        metadata.yaml and as an MCAP metadata record."
    method:
      default: ""
      validate: text
      description: "Merged into run_info when set."
    protocol:
      default: ""
      validate: text
      description: "Merged into run_info when set."
    run:
      default: ""
      validate: text
      description: "Merged into run_info when set."
    compression:
      default: zstd
      choices: [zstd, lz4, none]
      description: "MCAP chunk compression."
    flush_period_s:
      default: 0.25
      range: [0.001, 1.0]
      description: "A chunk is closed and handed to the OS at least this often [s] (what a
        kill -9 can lose at most)."
    discovery_period_s:
      default: 0.5
      range: [0.01, 60.0]
      description: "How often the graph is searched for new topics [s]."
    qos_depth:
      default: 1000
      range: [1, 1000000]
      description: "Subscription history depth."
    min_free_mb:
      default: 50.0
      range: [0.0, 1000000.0]
      description: "Refuse to start with less free disk [MB]."
