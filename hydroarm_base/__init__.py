"""The bottom layer of hydroarm: plain definitions every other package may import.

It imports nothing of hydroarm and no ROS package (numpy only, for the array types), so the topic
contract (`hydroarm_msgs_py`), the simulator (`hydroarm_sim`) and the controller
(`hydroarm_control`) can all stand on it without reaching sideways into each other.
"""
