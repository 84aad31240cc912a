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
    - {name: optimal, method: optimal, beyond_paper: true}                              # issue 7
    # Not in the paper: the same protocol with an unlimited pump, for v_unsaturated of issue 7's
    # "speed won back" (v_method - v_AS) / (v_unsaturated - v_AS), and the 23.5 L/min peak.
    # 62 L/min is the rig's nominal pump flow (Section 4.1), well above any demand of the circle.
    - {name: pseudo_inverse_unlimited, method: pseudo_inverse, q_max_lpm: 62.0,
       role: unsaturated, beyond_paper: true}
  quick:
    algorithm_start_s: 1.0
    algorithm_end_s: 9.0
    sim_end_s: 9.2
    analysis_window_s: [1.0, 9.0]
    path_window_s: [5.5, 8.5]
