"""The topic contract of hydroarm: names, standard message types, QoS, frames, units, converters.

Imports no algorithm; `topics` and `status` import no ROS package either.
"""
