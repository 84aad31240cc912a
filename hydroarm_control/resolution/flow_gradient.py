"""Flow consumption rates at one q, the flow gradient of eq 29 and the flows of eq 19.

The flow index of eq 26 is H = sum_i Q_i(q_i, q_dot_i) + Q_l with Q_i = G_i |q_dot_i| (eq 19).
Its gradient with respect to the joint *velocities* (eqs 28-29) is

    dH/dq_dot_i = f_i(q_i) A_i = G_i                       [m^3/rad]

where A_i is the area of the chamber the motion fills: A_i1 (rodless) when the cylinder extends,
A_i2 (rod side) when it retracts. hydroarm takes the direction from the special solution
q_s = J+ xdot (the velocity K multiplies in eq 30), so K grad H = k q_s_i G_i(sign q_s_i).

`FlowRates.at(cylinders, q)` evaluates f_i(q_i) once per control step and then serves both the
gradient and the flows of any number of candidate velocities. It lives with the cylinder model
(`hydroarm_control.model.cylinders`, the one home of eq 19) and is re-exported here, where the
resolution methods look for the gradient of eq 29.
"""

from hydroarm_control.model.cylinders import FlowRates

__all__ = ["FlowRates"]
