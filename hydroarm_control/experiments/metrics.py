"""The figures of one run that the experiments report and checks use (SI units).

`RunMetrics` is filled from the bag analysis (`hydroarm_control.bags`, the same numbers
`hydroarm-bag analyse` prints) plus the few experiment-level figures computed here from the same
bag: joint-limit margin and the largest step-to-step change of a commanded joint velocity
(issue 7's smoothness goal).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class RunMetrics:
    """Figures of one run over the protocol's analysis window. NaN where not available."""

    protocol: str
    run: str
    method: str
    q_max: float  # [m^3/s] the pump's maximum of this run
    q_f: float  # [m^3/s]
    window: tuple[float, float]  # [s]
    mean_system_flow: float  # pump outlet flow [m^3/s] (Figure 10/12)
    peak_system_flow: float  # [m^3/s]
    mean_demand_flow: float  # Q_kn of eq 22 (incl. Q_l) [m^3/s]
    peak_demand_flow: float  # [m^3/s]
    peak_demand_before: float  # Q_d of eq 17 before eqs 20-21 [m^3/s]
    mean_theoretical_flow: float  # Q_n of eq 18 from the commanded velocities [m^3/s] (Figure 8)
    energy: float  # eq 38 over the window [J]
    mean_power: float  # [W]
    cumulative_flow: float  # integral of the pump flow over the window [m^3]
    mean_endpoint_speed: float  # mean of the mean-filtered endpoint speed [m/s] (Figure 13)
    max_position_error: float  # against the reference path [m] (Figure 14)
    mean_position_error: float  # [m]
    max_direction_error: float  # [rad]
    saturated_fraction: float  # share of the window with demand above Q_max
    mean_compute_time: float  # [s]
    p99_compute_time: float  # [s]
    mean_joint_speeds: tuple[float, ...]  # mean |q_dot_i| measured [rad/s] (Figure 9)
    lower_bound_flow: float  # mean instantaneous lower bound of the demand flow [m^3/s]
    max_velocity_step: float  # largest |q_dot_cmd(k+1) - q_dot_cmd(k)| over joints [rad/s]
    limit_violation: float  # largest excursion of measured q past a joint limit [rad], 0 = none
    min_limit_margin: float  # smallest distance of measured q to a limit [rad]
    path_speed: float = float("nan")  # path length / time [m/s] (`hydroarm-bag analyse`)
    ripple: float = float("nan")  # largest joint-velocity ripple, rms [rad/s] (analysis.py)
    ripple_joint: str = ""
    ripple_hz: float = float("nan")  # its dominant frequency [Hz]
    role: str = "method"  # "unsaturated" for the unlimited-pump run (issue 7's v_unsaturated)
    fallback_steps: int = 0  # steps where the method fell back (optimal)
    steps: int = 0  # control steps in the window
    # On the run's own states (analysis.own_states_flows): the method's demand, the pure eq 14
    # pseudo-inverse's and the instantaneous bound's, for the endpoint velocity achieved [m^3/s]
    own_method_flow: float = float("nan")
    own_pinv_flow: float = float("nan")
    own_bound_flow: float = float("nan")
    bag: str = field(default="", compare=False)
