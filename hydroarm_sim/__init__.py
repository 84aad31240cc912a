"""hydroarm_sim: the ROS-free simulated rig (pump station, servo valves, cylinders, arm dynamics).

`hydroarm_sim.plant.HydraulicArmPlant` is the entry point; see docs/simulator.md.
"""
