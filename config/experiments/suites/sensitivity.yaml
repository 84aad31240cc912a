# The assumption sensitivity study (issue 13): the Section 4 claims of config/experiments/
# section_4_2.yaml and section_4_3.yaml (same claims, same margins) on perturbed plants, run by
# `hydroarm-experiments --suite sensitivity` in process (hydroarm_control.experiments.inprocess).
# Only the simulated plant changes; the controller keeps the shipped config (it does not know
# the plant's masses, valves or friction, as on a real arm). Read by
# hydroarm_control.experiments.study. Nothing here was tuned.
schema_version: 1
study:
  # The paper's circle, shortened so ~200 runs fit the 10-minute budget of `make run`: the
  # target starts at 1 s and runs 15 s (three laps); flows and speeds over [1, 16] s, path
  # errors over [6, 15.5] s (the eq 37 lag has settled after one lap).
  algorithm_start_s: 1.0
  algorithm_end_s: 16.0
  analysis_window_s: [1.0, 16.0]
  path_window_s: [6.0, 15.5]
  # Sensor noise on in every perturbed plant (standard deviations; config/sim.yaml has it off):
  # an encoder of ~0.01 deg, a noisy velocity estimate, pressure and flow transducers.
  noise: {position_deg: 0.01, velocity_deg_s: 0.5, pressure_mpa: 0.05, flow_lpm: 0.1}
  # Each assumed value of the plant (hydroarm_control.experiments.study.FACTORS) at
  # 1 - step and 1 + step, one at a time, then `random_plants` plants with every factor drawn
  # uniformly in [1 - step, 1 + step] (seeded).
  step: 0.2
  factors: [link_masses, valve_sizes, viscous_friction, coulomb_friction, leakage,
            bulk_modulus, pump_droop, spool_bandwidth, reflected_inertia]
  random_plants: 6
  seed: 13
