# hydroarm: the arm, its cylinders, its hydraulic supply and the redundancy-resolution gains.
#
# Tables 1-3 of Cheng, Li, Ding, Xu, "Real-Time Anti-Saturation Flow Optimization Algorithm of the
# Redundant Hydraulic Manipulator", Actuators 10(1):11, 2021, copied verbatim in the paper's units.
# Every unit is in the key name; hydroarm_control.model.config converts to SI once, on load.
#
# OCR note: the seed text of Table 1 gives joint 7's theta as "97". The column is theta_i and every
# other row is q_i plus a constant, and Figure 2 shows no 97 degree offset; we read it as q7
# (theta_offset_deg: 0).
schema_version: 1

arm:
  base_frame: base_link
  tool_frame: tool0
  # Table 1: standard Denavit-Hartenberg parameters, theta_i = q_i + theta_offset_deg.
  joints:
    - {name: joint1, label: shoulder yaw, theta_offset_deg: -90, d_mm: 1015, a_mm: 55, alpha_deg: -90, limits_deg: [-45, 45]}
    - {name: joint2, label: arm pitch,    theta_offset_deg: -90, d_mm: 0,    a_mm: 225, alpha_deg: 90, limits_deg: [-60, 40]}
    - {name: joint3, label: arm roll,     theta_offset_deg: 0,   d_mm: 846,  a_mm: 0,   alpha_deg: -90, limits_deg: [-45, 45]}
    - {name: joint4, label: elbow pitch,  theta_offset_deg: -90, d_mm: 0,    a_mm: 360, alpha_deg: 0,   limits_deg: [0, 120]}
    - {name: joint5, label: wrist pitch,  theta_offset_deg: 0,   d_mm: 0,    a_mm: 0,   alpha_deg: -90, limits_deg: [-40, 40]}
    - {name: joint6, label: wrist yaw,    theta_offset_deg: 90,  d_mm: 464,  a_mm: 0,   alpha_deg: 90,  limits_deg: [-40, 40]}
    - {name: joint7, label: wrist roll,   theta_offset_deg: 0,   d_mm: 277,  a_mm: 0,   alpha_deg: 0,   limits_deg: [-135, 135]}
  # Not in the paper (assumed): joint speed limits used by the optimal method and the simulator.
  velocity_limits_deg_s: [60, 60, 60, 60, 90, 90, 120]
  # Not in the paper (assumed): joint acceleration limits (ArmModel.acceleration_limits), held
  # by every resolution method (docs/resolution.md, "Joint limits"; joints also brake within them
  # before a position limit) and the ramp every restart / resume starts with (docs/nodes.md,
  # "Safety envelope"). Every joint reaches its speed limit in 0.2 s. None binds on
  # the circle task: the paper's methods use at most 83, 215 and 244 deg/s^2 on joints 2, 4, 5
  # there (flow_optimization, 30 s, both supplies; docs/resolution.md "Joint limits").
  acceleration_limits_deg_s2: [300, 300, 300, 300, 450, 450, 600]

# Table 2: driving mechanism of each joint. Linear cylinders sit on the rotating guide-bar
# mechanism of Figure 3 (eqs 4-7): b = |C_iB_i|, c = |C_iD_i|, beta_i = q_i + phi_i.
# Swing cylinders (joints 1, 3, 7) drive their joint directly (eqs 8-9) with a displacement per
# degree; A_i1 = A_i2 for them (Table 2 footnote 1).
cylinders:
  - {joint: joint1, kind: swing,  displacement_cm3_per_deg: 5.52}
  - {joint: joint2, kind: linear, b_cm: 20,   c_cm: 80.126, phi_deg: 102.83, area_rodless_cm2: 31.172, area_rod_cm2: 21.551}
  - {joint: joint3, kind: swing,  displacement_cm3_per_deg: 1.24}
  - {joint: joint4, kind: linear, b_cm: 15,   c_cm: 67.319, phi_deg: 21.95,  area_rodless_cm2: 31.172, area_rod_cm2: 21.551}
  - {joint: joint5, kind: linear, b_cm: 10,   c_cm: 41.445, phi_deg: 80.28,  area_rodless_cm2: 15.904, area_rod_cm2: 8.836}
  - {joint: joint6, kind: linear, b_cm: 10.2, c_cm: 41.775, phi_deg: 90,     area_rodless_cm2: 15.904, area_rod_cm2: 10.996}
  - {joint: joint7, kind: swing,  displacement_cm3_per_deg: 1.24}

# Table 3 gives P, I, D for joints 2, 4 and 5 only. The paper's gains act on the joint error in
# degrees and give a valve signal in percent of full opening is the most plausible reading, and
# it is the one hydroarm uses: command [-1, 1] = (P e + I int(e) + D de/dt) / 100, e in degrees.
# Joints 1, 3, 6, 7 (not in Table 3) are assumed, labelled as such. Checked in the simulator
# (docs/simulator.md): this reading is stable with < 1 % step overshoot; per_radian oscillates.
# Velocity feed-forward (assumed, not in the paper): u_ff = feedforward_gain * Q_i / ff_flow_lpm,
# Q_i the joint's eq 19 flow at the desired joint velocity and ff_flow_lpm the valve's flow at
# full command under a typical load (config/sim.yaml rated flow at 3.5 MPa per edge, times the
# root of the ~7 MPa supply-edge drop seen when moving: x1.4). integral_limit bounds the I term.
# Pose gain schedule (hydroarm_control.valve_control.schedule, docs/stability.md): joint 2's P, I
# and D are scaled by min(1, rho(q) / (schedule_floor * rho(q_start))), rho = V_B / M_22 (rod-side
# chamber volume over the joint inertia), so every pose keeps the start pose's hold margin; at the
# start pose the gains are Table 3's. Without it, joint 2 near its upper limit or with the arm
# stretched holds in a sustained 7-14 Hz limit cycle (up to 65 mm at the endpoint:
# `hydroarm-stability --no-schedule`). The floor 1.0 was chosen from the critical gains measured
# at 32 poses (scripts/hold_diagnosis.py), not from the sweep it is checked on;
# schedule_dead_volume_cm3 is the rod-side dead volume the controller assumes (config/sim.yaml
# cylinders.dead_volume_cm3). Joints 1, 3-7: off (none of their holds rings in the sweep).
pid:
  units: percent_per_degree
  feedforward_gain: 1.0
  integral_limit: 0.3
  gains:
    - {joint: joint1, p: 20, i: 1.0,  d: 0.0,  source: assumed, ff_flow_lpm: 16.8}
    - {joint: joint2, p: 42, i: 1.07, d: 0.0,  source: table3,  ff_flow_lpm: 33.6, schedule_floor: 1.0, schedule_dead_volume_cm3: 150.0}
    - {joint: joint3, p: 20, i: 1.0,  d: 0.0,  source: assumed, ff_flow_lpm: 4.2}
    - {joint: joint4, p: 22, i: 2.27, d: 0.06, source: table3,  ff_flow_lpm: 25.2}
    - {joint: joint5, p: 19, i: 0.77, d: 0.2,  source: table3,  ff_flow_lpm: 12.6}
    - {joint: joint6, p: 19, i: 0.77, d: 0.2,  source: assumed, ff_flow_lpm: 12.6}
    - {joint: joint7, p: 20, i: 1.0,  d: 0.0,  source: assumed, ff_flow_lpm: 8.4}

# Hydraulic supply (Section 4): constant-pressure pump station with a settable maximum flow.
hydraulics:
  supply_pressure_mpa: 12.0      # Section 4.2 and 4.3
  q_max_lpm: 26.5                # Section 4.2 (17 in Section 4.3, set by the experiment files)
  q_f_lpm: 25.0                  # eq 20 threshold; Section 4.3 uses 15 with Q_max 17 (assumed here)
  q_leak_lpm: 0.5                # Q_l of eq 17 (assumed; not given in the paper)

# Redundancy resolution gains (eqs 20-34). The paper gives neither k nor k_m; both were chosen
# once on the kinematic circle loop (`hydroarm-circle`, Section 4.2 settings, k_v below), the same
# values for every method (docs/resolution.md has the sweeps).
resolution:
  method: flow_optimization
  # eq 30 flow-adaptive gain [rad/m^3] (<= 0: descend the flow). K grad H = k diag(G) q_s is a
  # gradient step of length |k| on q_dot^T diag(G) q_dot, projected by N; it lands on that
  # quadratic's minimum along an eigenvector of N diag(G) N when |k| = 1 / its eigenvalue. Over
  # the circle 1 / lambda_max is 3180..5710 rad/m^3: |k| = 3000 never overshoots at any step and
  # still gives most of the reduction (average demand -20 % vs pseudo_inverse); |k| >= 8000
  # overshoots and the flow rises again (-12000: -2.5 %, and joint 5 past its limit).
  k: -3000.0
  # eq 34 joint-limit avoidance gain [rad^2/s]. k_m dM/dq is < 1 deg/s a quarter of a range from a
  # limit and ~100 deg/s 2 deg from it (clipped to the joint's velocity limit). Without it
  # (k_m = 0) the flow term drives joint 5 16 deg past its limit; 0.01 keeps every joint >= 2 deg
  # inside, at +1 % average demand compared with 0.002 (which leaves 1 deg).
  k_m: 0.01
  # Damped least squares below this manipulability sqrt(det(J J^T)) [m^3] (Nakamura 1986);
  # above it the inverse is the paper's plain J+ (eq 14). Inside the joint limits w >= 0.049
  # (numerical minimum), so damping only acts on poses outside them.
  manipulability_threshold: 0.01
  max_damping: 0.05              # lambda at zero manipulability [m]
  # Below this endpoint speed [m/s] the command is "hold": q_dot = 0, so a released teleop stick
  # does not let the null-space joint-limit term (eq 34) drift the arm.
  idle_speed: 1.0e-6
  near_limit_fraction: 0.1       # Resolution.near_limit: a joint within 10 % of its range of a limit
  # Joint limits (issue 11, docs/resolution.md): after every method, saturation in the null space
  # (Flacco, De Luca, Khatib 2015) keeps J q_dot = s xdot (0 <= s <= 1, the commanded direction)
  # while every joint stays within its speed, acceleration and braking-consistent position limits.
  # false: the paper's equations only (a joint may then pass its limit).
  limit_handling: true
  limit_margin_deg: 0.5          # position limits are kept this far inside Table 1's
  # A joint's flow (eq 19) is kept <= this x its valve's flow at full command (pid.gains[].
  # ff_flow_lpm): faster, the valve saturates, the joint lags and the endpoint leaves its line.
  # 0 turns the valve limit off. Tuned on the -z teleop segment from the start pose (simulated
  # arm, anti_saturation_flow_optimization: off-line deviation 38.0 mm at 1.0, 32.1 at 0.7, 15.6
  # at 0.5); 0.7 because the circle task uses at most 0.62 (optimal, joint 5) and must not bind.
  valve_flow_fraction: 0.7
  # Teleop (issue 11, hydroarm_control/chain/pace.py): while the arm is driven by cmd_vel /
  # cmd_twist, every joint velocity is scaled alike by eq 20's k_n = min(1, Q_f / Q_n) of the
  # method's own flows, so a method that asks the pump for more than Q_max (eq 14, eq 34) keeps
  # the commanded direction (eq 24). The target stream (the Section 4 circles) is never scaled;
  # the experiments set it false as well. false: teleop runs each method as the paper writes it.
  teleop_pump_pace: true

# Planner (eqs 36-37), Section 4.2 settings.
planner:
  control_period_s: 0.01         # "the experiment sampling time is 10 ms"
  # eq 37 gain [1/s] (not given in the paper). The endpoint settles on a circle of radius
  # R k_v / sqrt(k_v^2 + w^2), speed w R k_v / sqrt(k_v^2 + w^2): k_v = 1 gives 314 mm/s, the
  # paper's measured normal average endpoint speed (308 mm/s, Section 4.3), and a pseudo-inverse
  # peak demand of 26.6 L/min at the Section 4.2 supply of 26.5. (k_v = 3, 468 mm/s, drives the
  # pseudo-inverse arm 78 deg past joint 5's limit into near-singular poses: peak > 2000 L/min.)
  k_v: 1.0
  max_speed_m_s: 1.0             # speed limit on the eq 37 output (assumed)
  # Endpoint acceleration limit [m/s^2] of teleop (ramp up, ramp to zero, blend back to the eq 37
  # target stream; not in the paper, eq 37 itself is not limited). Assumed, not tuned on a task:
  # 2.5x the 0.40 m/s^2 the Section 4 circle needs (w^2 r, r = 0.248 m the eq 37 steady circle),
  # so the blend can join the moving target. On the simulated arm a 0.4 m/s teleop stop peaks at
  # 1.26 m/s^2 measured (12.6 m/s^2 with the old step) and travels 156 mm after the last twist
  # (78 mm with the step; 117 mm at 2 m/s^2): scripts/teleop_stop_sim.py, docs/nodes.md Teleop.
  max_acceleration_m_s2: 1.0
  circle:
    center_m: [0.0, 1.4, 1.4]    # (x0, y0, z0)
    radius_m: 0.4
    omega_rad_s: 1.27
  start_joints_deg: [0, -30, 0, 60, 0, 0, 0]

# ASSUMED mass model: the paper gives no masses or inertias. Each link is a uniform rod from its
# joint to the next joint (radius below), plus a payload at the tool. Plausible for a ~2 m reach
# hydraulic arm with 63 mm bore cylinders; used by the simulator and written into the URDF.
dynamics_assumed:
  link_masses_kg: [30.0, 20.0, 40.0, 25.0, 8.0, 12.0, 6.0]
  link_radius_m: 0.06
  payload_kg: 0.0

# The `optimal` method (issue 7, docs/optimal.md): per step the convex QP
#   min -W s + sum_i (G+_i u+_i + G-_i u-_i) / Q_ref + (rho/2) ||q_dot - q_dot_prev||^2
#   s.t. J q_dot = s xdot, 0 <= s <= 1, sum flows + Q_l <= Q_f, joint position and speed boxes.
optimal:
  scale_weight: 10000.0            # W: dominant, so s is maximised before flow is minimised
  # rho [s^2/rad^2]: keeps valve commands from jumping. TUNED on the Section 4.2/4.3 circle
  # through the node graph (metric: issue 7's goals): the value where the >= 80 % share and the
  # "velocity step <= the pseudo-inverse's" goals both just held (docs/optimal.md).
  smoothness_weight_s2_rad2: 118.0
  # rho holds up to this turning rate of the endpoint velocity and falls as (rate0/rate)^2 above
  # it (resolution.optimal.turn_scaled_smoothness): the paper circle's w, the rate rho was chosen
  # at, not tuned. Without it rho = 118 lags the optimum on faster-turning paths (kinematic
  # circle at w = 2.5 rad/s: more flow than flow_optimization, 32 % of the achievable cut).
  # The rate is the relative change |xdot - J q_dot_prev| / |xdot| per step: the turning rate
  # at constant speed, and a speed still growing after a start from rest (issue 13 item 6).
  smoothness_turn_rate_rad_s: 1.27
  flow_reference_lpm: 25.0         # Q_ref: flow that costs 1 per second in the objective
  # Flow cap: false = eq 23's budget sum_i Q_i <= Q_f (total Q_f + Q_l), the one the paper's
  # methods it is compared with get; true = issue 7's stricter sum_i Q_i + Q_l <= Q_f. Not tuned:
  # issue 13 item 6 found the stricter cap cost it 0.5 L/min against AS/ASFO under saturation
  # (4.3: 71.8 % of the lost speed won back with it, 76.8 % with eq 23's; docs/optimal.md).
  cap_includes_leakage: false
  joint_limit_margin_deg: 1.0      # joint position limits are kept this far inside Table 1's
  limit_deceleration_deg_s2: 90.0  # joints brake before a limit no harder than this
  time_budget_ms: 5.0              # solves using more CPU fall back to anti_saturation_flow_optimization (0: off)
  solver: daqp                     # QP backend, chosen by benchmark (docs/optimal.md)
  max_iterations: 200              # solver iteration cap; hitting it also falls back

# The `preview` method (issue 17, docs/preview.md): a receding-horizon QP along the known future
# of the target (knots at dt, dt + h, .., dt + (H - 1) h), the first step applied, re-solved
# every step; without a preview it is `optimal`.
preview:
  # H and h: TUNED on the Section 4.2 circle only (kinematic, one lap after 5 s, share of the
  # whole-task cut, scripts/preview_diagnosis.py sweep): a 1 s horizon kept 76 %, 2 s 94 %,
  # 3 s 98 % (20 x 0.15 s and 30 x 0.1 s alike). With the move limits below, 20 x 0.15 s and
  # 15 x 0.2 s both kept 92.7 % on 4.2 (and within 1 point of each other on the held-out tasks,
  # docs/preview.md); 15 knots is the smaller QP (real time, bench preview).
  knots: 15
  knot_spacing_s: 0.2
  smoothness_weight_s2_rad2: 118.0   # rho, optimal's value (not tuned), along the whole plan
  terminal_weight: 0.0               # extra weight of the last interval's flow (off: no gain)
  path_weight_1_m2: 1.0e+6           # mu on the path slack of the knots ahead
  trust_region_deg: 10.0             # |dq| per knot and step
  step_weight_1_rad2: 10.0           # proximal term on dq
  sqp_iterations: 1                  # real-time iteration; 3 gave the same lap (diagnosis)
  # Move limits (MPC input-rate limits; docs/preview.md "Roughness"): the plan's joint
  # accelerations |u_j - u_(j-1)| / c_j (hard) and the step now's |q_dot - q_dot_prev| / dt
  # (soft: the excess at an exact L1 penalty, so a corner or a limit stays feasible). 90 is
  # optimal's limit_deceleration_deg_s2, the acceleration optimal's own steps peak at on the 4.2
  # lap (not tuned). Off (0) the flow-saving plan accelerated joint 5 at 139 deg/s^2.
  acceleration_limit_deg_s2: 90.0
  step_acceleration_deg_s2: 90.0
  acceleration_penalty_s_rad: 100.0  # per rad/s of excess; the flow term is ~0.1-1 (not tuned)
  solver: piqp                       # sparse interior point through qpsolvers (bench preview)
  # eps_abs = eps_rel of the solver: 1e-6 halved the step time against PIQP's default with the
  # same 4.2 lap flow to 5 digits and q_dot within 1e-4 rad/s (measured, not tuned on results).
  solver_tolerance: 1.0e-6

# Safety envelope (issue 12; docs/nodes.md, "Safety envelope"): the last check before the valves,
# applied by valve_controller, by hardware_bridge and by sim_plant's command input. What fails is
# rejected, counted, logged once and never used (the step then gets null valves, never motion).
# Assumed values, checked against the five reference runs (bags/reference, measured with
# scripts/envelope_margins.py): there |q_dot| <= 0.67 x limit, a state moved <= 0.67 x limit x dt,
# setpoints moved <= 0.78 x limit x dt and reached 4.3 deg past a limit (pseudo_inverse, which has
# no joint-limit handling), valve commands changed <= 59 /s. Nothing below is hit by them.
safety:
  state_position_margin_deg: 2.0     # a joint state beyond the limits +- this is implausible
  state_velocity_scale: 2.0          # |q_dot| beyond this x velocity limit is implausible
  state_jump_margin_deg: 1.0         # |dq| between two states beyond scale x limit x dt + this
  setpoint_position_margin_deg: 10.0 # a setpoint beyond the limits +- this is rejected
  setpoint_velocity_scale: 1.5       # |q_dot_set| beyond this x velocity limit is rejected
  setpoint_rate_scale: 1.5           # |dq_set| / dt beyond this x velocity limit (+ margin)
  setpoint_rate_margin_deg: 0.5      # slack of the setpoint rate check per step
  valve_rate_per_s: 80.0             # |du| / dt of a valve command: 0 -> 1 takes >= 12.5 ms
