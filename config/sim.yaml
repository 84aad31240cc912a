# hydroarm_sim: the simulated hydraulic power station, servo valves, cylinders and arm.
#
# The arm (Table 1), the cylinders (Table 2), the supply setting (12 MPa, Q_max) and the ASSUMED
# link masses come from config/hydroarm.yaml, so the simulator and the controller share one model.
# This file holds only what the paper does not give. Every unit is in the key name; every value
# below is ASSUMED (the paper gives none of them) with a one-line reason. Per-joint lists are in
# joint order joint1..joint7. hydroarm_sim.config converts to SI once, on load.
schema_version: 1

fluid:
  # Effective bulk modulus of oil + hoses + entrained air (mineral oil 1.4-1.8 GPa; hoses and
  # air bring a real circuit to 0.7-1.2 GPa).
  bulk_modulus_mpa: 1000.0
  tank_pressure_mpa: 0.0          # gauge; return line to an open tank
  vapour_pressure_mpa: -0.09      # gauge; chambers never go below (cavitation, eq in docs)

supply:
  # Pressure-compensated, flow-limited pump: full Q_max below (p_set - droop), none above p_set.
  pump_droop_mpa: 0.2             # compensator droop of a typical electro-hydraulic pump
  supply_line_volume_l: 1.5       # pump outlet, filter block and manifold hoses (~3 m of 3/4")
  # Safety relief valve: cracks above the setpoint (set with the setpoint, as the rig's
  # proportional relief valve is) and passes its full flow over a further overpressure.
  relief_cracking_offset_mpa: 1.5
  relief_full_flow_lpm: 62.0      # the rig's nominal pump flow (Section 4.1) must pass
  relief_full_open_overpressure_mpa: 1.0

valves:
  # Critical-centre four-way servo valves, one per joint, command in [-1, 1].
  spool_model: second_order       # first_order | second_order
  spool_bandwidth_hz: 40.0        # -90 deg frequency of a mid-size servo/proportional valve
  spool_damping_ratio: 0.7
  # Flow at full opening for a 3.5 MPa drop per metering edge (7 MPa valve drop, the usual
  # rating), sized to the paper's circle: the largest joint velocities of the Section 4.2 task
  # (about 31, 43, 45 deg/s on joints 2, 4, 5) need at most ~0.9 of full command at a typical
  # load, which leaves the PID some authority. Valves twice this size (sized to the assumed
  # velocity limits) make the Table 3 gains at the 10 ms control period excite joint 2's
  # hydraulic resonance: a 12.6 Hz limit cycle of 15 deg/s rms (docs/simulator.md, "Valve
  # sizing"). The feed-forward's ff_flow_lpm in config/hydroarm.yaml
  # follows these values (x1.4).
  rated_flow_lpm: [12.0, 24.0, 3.0, 18.0, 9.0, 9.0, 6.0]
  rated_edge_drop_mpa: 3.5
  # Below this drop the orifice root is regularised (smooth, sign-safe, finite slope at 0).
  root_regularisation_mpa: 0.05
  # Null leakage P->T of each valve at 12 MPa (laminar, proportional to the supply pressure).
  # 7 x 0.0714 = 0.5 L/min = hydraulics.q_leak_lpm of config/hydroarm.yaml (Q_l of eq 17).
  null_leakage_lpm: 0.0714
  null_leakage_reference_mpa: 12.0

cylinders:
  # Dead volume per chamber: cylinder end clearance plus the hose from valve to port.
  dead_volume_cm3: [120.0, 150.0, 40.0, 140.0, 80.0, 80.0, 30.0]
  # Piston/rotor, rod and oil mass reflected to the joint, added to the Pinocchio mass matrix.
  reflected_inertia_kgm2: [0.5, 0.5, 0.1, 0.3, 0.05, 0.05, 0.02]
  # Laminar cross-piston leakage A <-> B (worn-seal level; makes the holding drift).
  internal_leakage_lpm_per_mpa: [0.004, 0.004, 0.002, 0.004, 0.002, 0.002, 0.002]
  # Laminar rod-seal leakage of each chamber to the drain (tight seals).
  external_leakage_lpm_per_mpa: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

friction:
  # Joint-side friction of the seals and bearings: viscous plus smooth Coulomb (tanh).
  viscous_nms_per_rad: [200.0, 300.0, 30.0, 150.0, 20.0, 20.0, 5.0]
  coulomb_nm: [60.0, 80.0, 10.0, 40.0, 8.0, 8.0, 2.0]
  coulomb_velocity_deg_s: 1.0     # tanh width of the Coulomb term

numerics:
  # Linearly implicit (semi-implicit) Euler on velocities and pressures; see docs/simulator.md.
  substep_s: 0.00025
  dynamics_update_s: 0.01         # mass matrix, gravity and Coriolis refresh period (Pinocchio)

sensors:
  seed: 0
  # Gaussian noise standard deviations (0 = off) and quantisation steps (0 = off).
  noise:
    position_deg: 0.0
    velocity_deg_s: 0.0
    pressure_mpa: 0.0
    flow_lpm: 0.0
  quantisation:
    position_deg: 0.0             # an 18-bit absolute encoder would be 0.00137
    pressure_mpa: 0.0
    flow_lpm: 0.0

# Faults scheduled by time [s]. Kinds: pump_q_max {q_max_lpm}; stuck_valve {joint, position?};
# dead_sensor {sensor: position|velocity|chamber_pressure|supply_pressure|pump_flow, joint?,
# mode: freeze|zero}; raised_leakage {joint, factor}. Example:
#   - {kind: pump_q_max, at_s: 20.0, q_max_lpm: 17.0}
faults: []
