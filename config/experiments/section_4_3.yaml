# Section 4.3 of Cheng, Li, Ding, Xu (Actuators 2021): anti-saturation flow optimisation under
# flow saturation. Read by hydroarm_control.experiments.protocol; run by `hydroarm-experiments`.
schema_version: 1
protocol:
  name: section_4_3
  title: "Section 4.3: anti-saturation flow optimisation under saturation"
  source: "Section 4.3, Figures 11b-d, 12-14"
  supply_pressure_mpa: 12.0        # "other experimental conditions were the same" as Section 4.2
  q_max_lpm: 17.0                  # "the maximum supply flow of the HPS was set to 17 L/min"
  q_f_lpm: 15.0                    # "the flow threshold in the experiment was set to 15 L/min"
  control_period_s: 0.01
  start_joints_deg: [0, -30, 0, 60, 0, 0, 0]
  circle:
    center_m: [0.0, 1.4, 1.4]
    radius_m: 0.4
    omega_rad_s: 1.27
  algorithm_start_s: 10.0
  algorithm_end_s: 40.0
  sim_end_s: 40.5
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
  # Figure 11 and Figure 14 compare against the Section 4.2 pseudo-inverse run, the "normal
  # trajectory" (issue 6).
  reference: {protocol: section_4_2, run: pseudo_inverse}
  runs:
    - {name: pseudo_inverse, method: pseudo_inverse}                                    # eq 14
    - {name: anti_saturation, method: anti_saturation}                                  # eq 21
    - {name: anti_saturation_flow_optimization, method: anti_saturation_flow_optimization}  # eq 34 + 21
    # Ablation (not in the paper): eq 34 + 21 without the eq 30 flow gradient.
    - {name: anti_saturation_flow_optimization_k0, method: anti_saturation_flow_optimization,
       parameters: {k: 0.0}, role: ablation, beyond_paper: true}
    - {name: optimal, method: optimal, beyond_paper: true}                              # issue 7
    # Not in the paper: the same protocol with an unlimited pump, for v_unsaturated of issue 7's
    # "speed won back" (v_method - v_AS) / (v_unsaturated - v_AS), and the 23.5 L/min peak.
    # 62 L/min is the rig's nominal pump flow (Section 4.1), well above any demand of the circle.
    - {name: pseudo_inverse_unlimited, method: pseudo_inverse, q_max_lpm: 62.0,
       role: unsaturated, beyond_paper: true}
  # The claims and their pass margins, fixed before the runs (issue 13): half of the effect the
  # paper reports for that comparison, against both the paper's baseline and the ablation that
  # switches the mechanism off (k = 0). Checks that hold by construction are in `sanity`.
  claims:
    - claim: "anti_saturation_flow_optimization is faster than anti_saturation"
      run: anti_saturation_flow_optimization
      against: anti_saturation
      metric: mean_endpoint_speed
      better: higher
      margin_pct: 3.76
      why: "half the paper's +7.52 %"
      paper: "267.48 -> 287.60 mm/s (+7.52 %)"
      source: "Section 4.3, Figure 13"
    - claim: "the flow gradient (eq 30) is what makes it faster (vs k = 0)"
      run: anti_saturation_flow_optimization
      against: anti_saturation_flow_optimization_k0
      metric: mean_endpoint_speed
      better: higher
      margin_pct: 3.76
      why: "half the paper's +7.52 %"
      paper: "+7.52 % vs anti_saturation"
      source: "Section 4.3, Figure 13, eq 30"
    - claim: "anti_saturation_flow_optimization has a smaller average position error than anti_saturation"
      run: anti_saturation_flow_optimization
      against: anti_saturation
      metric: mean_position_error
      margin_pct: 21.3
      why: "half the paper's -42.59 %"
      paper: "42.83 -> 24.59 mm (-42.59 %)"
      source: "Section 4.3, Figure 14"
    - claim: "... and than with k = 0"
      run: anti_saturation_flow_optimization
      against: anti_saturation_flow_optimization_k0
      metric: mean_position_error
      margin_pct: 21.3
      why: "half the paper's -42.59 %"
      paper: "-42.59 % vs anti_saturation"
      source: "Section 4.3, Figure 14, eq 30"
    - claim: "anti_saturation_flow_optimization has a smaller maximum position error than anti_saturation"
      run: anti_saturation_flow_optimization
      against: anti_saturation
      metric: max_position_error
      margin_pct: 10.29
      why: "half the paper's -20.58 %"
      paper: "90.51 -> 71.88 mm (-20.58 %)"
      source: "Section 4.3, Figure 14"
    - claim: "anti-saturation (eqs 20-21) keeps the direction: a smaller max direction error than the pseudo-inverse"
      run: anti_saturation_flow_optimization
      against: pseudo_inverse
      metric: max_direction_error
      margin_pct: 35.87
      why: "half the paper's -71.73 %"
      paper: "28.97 -> 8.19 deg (-71.73 %)"
      source: "Section 4.3, Figure 14"
    - claim: "anti_saturation_flow_optimization uses less system flow (eq 38 energy) than anti_saturation"
      run: anti_saturation_flow_optimization
      against: anti_saturation
      metric: mean_system_flow
      margin_pct: 2.19
      why: "half the paper's -4.37 % (energy = this flow x 12 MPa, reported with it)"
      paper: "80.128 -> 76.643 kJ (-4.37 %)"
      source: "Section 4.3, eq 38"
    # Issue 7's goals for the optimal method (not paper effects; counted separately).
    - {claim: "optimal: >= 75 % of the speed lost to saturation won back", group: optimal,
       kind: within, run: optimal, metric: speed_won_back, better: higher, limit_pct: 75.0,
       why: "issue 7's goal", source: "issue 7"}
    - {claim: "optimal: lower average position error than anti_saturation_flow_optimization",
       group: optimal, run: optimal, against: anti_saturation_flow_optimization,
       metric: mean_position_error, margin_pct: 0.0, why: "issue 7's goal", source: "issue 7"}
  quick:
    algorithm_start_s: 1.0
    algorithm_end_s: 9.0
    sim_end_s: 9.2
    analysis_window_s: [1.0, 9.0]
    path_window_s: [5.5, 8.5]
