"""ROS-free cores of the control-chain nodes (planner, flow optimizer, valve controller).

Each core is driven by events (a joint state, a command, a timeout) and returns what its node
publishes; the node shells in `hydroarm_control.nodes` only move messages between topics and these
cores. Every output carries the stamp of the joint state it was computed from, which is what makes
the chain deterministic in lock-step with the simulated plant (docs/lockstep.md).
"""
