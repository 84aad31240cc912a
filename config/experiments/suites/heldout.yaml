# The held-out task suite (issue 13): paths other than the paper's circle, run by
# `hydroarm-experiments --suite heldout` through the in-process lock-step runner
# (hydroarm_control.experiments.inprocess: the chain cores and the plant the node graph runs).
# Every method runs with every parameter frozen at its circle value (config/hydroarm.yaml,
# config/sim.yaml); nothing here was tuned, and no value anywhere was tuned on these tasks.
# Read by hydroarm_control.experiments.tasks. Units in the key names.
schema_version: 1
suite:
  # Without saturation: a pump no task can saturate (the rig's nominal 62 L/min, Section 4.1).
  # Its pseudo-inverse run is the task's "normal trajectory" (the reference path of position
  # and direction errors, as the 4.2 pseudo-inverse run is on the circle) and v_unsaturated.
  free_q_max_lpm: 62.0
  free_q_f_lpm: 60.0
  # Under saturation: as severe as the paper's Section 4.3 on its circle, per task: Q_max is
  # 17 / 23.5 of the peak pump flow of the task's unsaturated pseudo-inverse run (the paper's
  # Q_max over its unsaturated peak, Figure 12), and Q_f / Q_max = 15 / 17 (Section 4.3). Fixed
  # from the paper's figures before the suite was run, because a fixed 17 L/min barely
  # saturates the slower tasks.
  saturated_share_of_peak: 0.7234
  saturated_q_f_share: 0.8824
  target_start_s: 1.0              # the target starts moving here (the arm holds before)
  tasks:
    - name: circle_fast
      description: "paper plane, smaller and about twice as fast: R 0.25 m, w 2.5 rad/s"
      path: {kind: circle, center_m: [0.0, 1.4, 1.4], radius_m: 0.25, omega_rad_s: 2.5}
      start_joints_deg: [0, -30, 0, 60, 0, 0, 0]
      duration_s: 14.0
      settle_s: 4.0
    - name: circle_horizontal
      description: "horizontal plane z = 1.1 m, R 0.3 m, w 1.27 rad/s"
      path: {kind: circle, center_m: [0.0, 1.4, 1.1], radius_m: 0.3, omega_rad_s: 1.27,
             u: [0, 1, 0], v: [1, 0, 0]}
      start_joints_deg: [0, -30, 0, 60, 0, 0, 0]
      duration_s: 14.0
      settle_s: 4.0
    - name: circle_side
      description: "vertical plane y = 1.3 m across the arm (shoulder yaw works), R 0.3 m"
      path: {kind: circle, center_m: [0.0, 1.3, 1.4], radius_m: 0.3, omega_rad_s: 1.27,
             u: [1, 0, 0], v: [0, 0, 1]}
      start_joints_deg: [0, -30, 0, 60, 0, 0, 0]
      duration_s: 14.0
      settle_s: 4.0
    - name: circle_large_slow
      description: "paper plane, R 0.45 m, w 0.8 rad/s, higher and nearer, from another start pose"
      path: {kind: circle, center_m: [0.0, 1.1, 1.45], radius_m: 0.45, omega_rad_s: 0.8}
      start_joints_deg: [0, -40, 0, 80, 0, 0, 0]
      duration_s: 16.0
      settle_s: 5.0
    - name: square
      description: "a 0.5 m square in the plane x = 0.2 m at 0.3 m/s (four corners)"
      path: {kind: polygon, speed_m_s: 0.3,
             points_m: [[0.2, 1.15, 1.15], [0.2, 1.65, 1.15], [0.2, 1.65, 1.65], [0.2, 1.15, 1.65]]}
      start_joints_deg: [10, -30, 0, 60, 0, 0, 0]
      duration_s: 14.0
      settle_s: 4.0
    - name: figure_eight
      description: "a figure-eight (Lissajous 1:2), 0.7 x 0.4 m, from another start pose"
      path: {kind: lissajous, center_m: [0.0, 1.4, 1.3], a_m: 0.35, b_m: 0.2, omega_rad_s: 1.0}
      start_joints_deg: [0, -20, 0, 70, 0, 0, 0]
      duration_s: 14.0
      settle_s: 4.0
    - name: point_to_point_boundary
      description: "jumps between three points at ~90 % of the reach (1.5 m from the shoulder)"
      path: {kind: waypoints, dwell_s: 3.0,
             points_m: [[0.0, 1.5, 1.0], [0.4, 1.45, 1.2], [-0.35, 1.45, 1.45]]}
      start_joints_deg: [0, -30, 0, 60, 0, 0, 0]
      duration_s: 13.0
      settle_s: 1.0
