"""hydroarm control: model, redundancy resolution, planner, PID/valve control, ROS 2 nodes."""
