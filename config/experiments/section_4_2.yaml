# Section 4.2 of Cheng, Li, Ding, Xu (Actuators 2021): flow optimisation without saturation.
# Read by hydroarm_control.experiments.protocol; run by `hydroarm-experiments`.
# Units are in the key names (the paper's units); the loader converts to SI.
schema_version: 1
protocol:
  name: section_4_2
  title: "Section 4.2: flow optimisation without saturation"
  source: "Section 4.2, Figures 7-11"
  supply_pressure_mpa: 12.0        # "the system pressure was set to 12 MPa"
  q_max_lpm: 26.5                  # "the maximum supply flow of the HPS was set to 26.5 L/min"
  # Not given in Section 4.2 (no saturation, the flow cap never acts): the config's eq 20 threshold.
  q_f_lpm: 25.0
  control_period_s: 0.01           # "the experiment sampling time is 10 ms"
  start_joints_deg: [0, -30, 0, 60, 0, 0, 0]
  circle:                          # eq 36
    center_m: [0.0, 1.4, 1.4]
    radius_m: 0.4
    omega_rad_s: 1.27
  algorithm_start_s: 10.0          # "the experimental algorithm started from t = 10 s"
  algorithm_end_s: 40.0            # "... and the manipulator stopped moving after 30 s"
  sim_end_s: 40.5                  # the plant runs a little past the stop, then exits
  # Metrics are taken over this window [s] (the paper's "from 10 s to 40 s").
  analysis_window_s: [10.0, 40.0]
  # The endpoint motion of Figures 13-14 is mean filtered over this span [s] (the paper
  # mean-filters Figure 13): the average endpoint speed is the mean filtered speed, and the
  # velocity-direction error compares filtered velocities with the filtered reference path.
  # 0.3 s is about four periods of the 12-14 Hz joint 2 velocity ripple of our simulated arm,
  # which otherwise reverses the 10 ms path segments (>100 deg direction error for the reference
  # against itself) and adds up to 40 % of path length; on the 4.9 s circle the filter shortens
  # a smooth motion's speed by < 1 % and turns no direction. Path-length speeds are reported too.
  motion_filter_s: 0.3
  # Figures 11 and 14 compare paths "in the same stable period": position and direction errors
  # are taken from 15 s, once the eq 37 lag (k_v = 1/s) has settled the endpoint onto its circle
  # (the approach from the start pose crosses the circle and would be matched against the wrong
  # part of the reference path), to 39.5 s, one filter span before the algorithm stops.
  path_window_s: [15.0, 39.5]
  # The endpoint path every position/direction error is measured against ("normal trajectory").
  reference: {protocol: section_4_2, run: pseudo_inverse}
  runs:
    - {name: pseudo_inverse, method: pseudo_inverse}            # eq 14
    - {name: flow_optimization, method: flow_optimization}      # eq 34
    # Ablations (not in the paper): eq 34 with one mechanism switched off, everything else equal.
    - {name: flow_optimization_k0, method: flow_optimization, parameters: {k: 0.0},
       role: ablation, beyond_paper: true}                      # no eq 30 flow gradient
    - {name: flow_optimization_km0, method: flow_optimization, parameters: {k_m: 0.0},
       role: ablation, beyond_paper: true}                      # no eq 33 joint-limit term
    - {name: optimal, method: optimal, beyond_paper: true}      # issue 7
  # The claims and their pass margins, fixed before the runs (issue 13). A paper effect passes
  # only if the full method beats its ablation by the margin. The margins follow one rule, set
  # from the paper's figures and not from ours: half of the effect the paper reports for that
  # comparison (so a mechanism must produce at least half the rig's effect). The joint-limit
  # term and the path claim have no paper figure; their margins are stated with their reasons.
  # Checks that hold by construction are in `sanity` (checks.py), not here.
  claims:
    - claim: "the flow gradient (eq 30) lowers the theoretical joint flow (eq 18)"
      run: flow_optimization
      against: flow_optimization_k0
      metric: mean_theoretical_flow
      margin_pct: 6.06
      why: "half the paper's -12.12 % (its comparison is against the pseudo-inverse)"
      paper: "12.654 -> 11.120 L/min (-12.12 %) vs pseudo_inverse"
      source: "Section 4.2, Figure 8, eqs 25-31"
    - claim: "the flow gradient (eq 30) lowers the system (pump) flow, and so the eq 38 energy"
      run: flow_optimization
      against: flow_optimization_k0
      metric: mean_system_flow
      margin_pct: 4.75
      why: "half the paper's -9.50 % (15.687 -> 14.197 L/min); eq 38 energy is this flow times the constant 12 MPa, reported with it"
      paper: "15.687 -> 14.197 L/min (-9.50 %); energy 94.490 -> 85.182 kJ (-9.85 %)"
      source: "Section 4.2, Figure 10, eq 38"
    - claim: "flow_optimization keeps the endpoint path of the pseudo-inverse"
      kind: within
      run: flow_optimization
      metric: mean_position_error
      limit_mm: 10.0
      why: "the paper says 'almost unchanged'; 10 mm is 2.5 % of the 0.4 m radius"
      paper: "Figure 11a, 'almost unchanged'"
      source: "Section 4.2, Figure 11a"
    - claim: "the joint-limit term (eq 33) keeps the joints further from their limits"
      run: flow_optimization
      against: flow_optimization_km0
      metric: min_limit_margin
      better: higher
      margin_deg: 1.0
      why: "no paper figure; 1 deg, about 1 % of a joint's range, is more than encoder noise and ripple"
      paper: "Section 4.2: joint 5 slows near its limit"
      source: "Section 4.2, eqs 32-34"
    # Issue 7's goals for the optimal method (not paper effects; counted separately).
    - {claim: "optimal: >= 20 % lower average demand flow than pseudo_inverse", group: optimal,
       run: optimal, against: pseudo_inverse, metric: mean_demand_flow, margin_pct: 20.0,
       why: "issue 7's goal", source: "issue 7"}
    - {claim: "optimal: >= 80 % of the achievable flow cut on its own states", group: optimal,
       kind: within, run: optimal, metric: bound_share_own, better: higher, limit_pct: 80.0,
       why: "issue 7's goal, measured along the method's own run (issue 13)", source: "issue 7, 13"}
    - {claim: "optimal: the same average endpoint speed as pseudo_inverse (within 1 %)",
       group: optimal, kind: equal, run: optimal, against: pseudo_inverse,
       metric: mean_endpoint_speed, margin_pct: 1.0,
       why: "a flow cut must not come from slowing down (issue 13)", source: "issue 13"}
    - {claim: "optimal: keeps the endpoint path of the pseudo-inverse", group: optimal,
       kind: within, run: optimal, metric: mean_position_error, limit_mm: 10.0,
       why: "the same criterion as flow_optimization's", source: "issue 13"}
  # A shortened variant (`hydroarm-experiments --quick`, used by CI): the algorithm starts at 1 s
  # and runs 8 s: the endpoint settles onto its circle by about 5 s and then goes most of a lap
  # (omega 1.27 rad/s: one lap is 4.9 s), which the path errors use.
  quick:
    algorithm_start_s: 1.0
    algorithm_end_s: 9.0
    sim_end_s: 9.2
    analysis_window_s: [1.0, 9.0]
    path_window_s: [5.5, 8.5]
