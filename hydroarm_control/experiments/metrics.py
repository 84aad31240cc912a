"""The figures of one run that the experiments report and check: one registry, in SI.

`EXPERIMENT_METRICS` is the bag analysis' registry (`hydroarm_control.bags.analysis.METRICS`,
the figures `hydroarm-bag analyse` prints) extended by the experiment-level figures computed
here from the same loaded bag: the Figure 13 (mean-filtered) endpoint speed, the cumulative
flow, per-joint speeds (Figure 9), the joint-limit margin and the largest step-to-step change
of a commanded joint velocity (issue 7's smoothness goal), the velocity ripple, and issue 13's
flows on the run's own states. Figures derived across runs (the power change, the claims'
shares) are registered for their units and names without a function. `RunMetrics` is the
record of one run's figures, its fields named by the registry's SI keys.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from hydroarm_control.bags import metrics as bm
from hydroarm_control.bags.analysis import METRICS, RunContext, RunData, Window
from hydroarm_control.bags.registry import (
    COUNT,
    DEG_PER_S,
    DEGREE,
    L_PER_MIN,
    MILLILITRE,
    MM_PER_S,
    PERCENT,
    WATT,
    Metric,
    Registry,
    Unit,
)
from hydroarm_control.model.arm import ArmModel

OWN_SAMPLES = 300  # sampled steps per run for the share on the run's own states
OWN_STATE_METHODS = ("flow_optimization", "optimal")  # the runs whose own-state share is shown
FILTERED_SPEED_KEY = "avg_filtered_speed_mm_s"  # the Figure 13 speed's display key [mm/s]




def own_states_flows(data: RunData, model: ArmModel, window: Window, *,
                     samples: int = OWN_SAMPLES) -> tuple[float, float, float]:
    """(Q_method, Q_pi, Q_bound) averaged over sampled steps of the run's own states [m^3/s].

    At each sampled setpoint step: q the last measured joint state, q_dot the commanded joint
    velocities, x_a = J(q) q_dot the endpoint velocity that command achieves at that pose.
    Q_method = eq 17-19 demand of q_dot; Q_pi = that of the pure eq 14 pseudo-inverse J+ x_a (no
    limit handling); Q_bound = the instantaneous lower bound for x_a (`flow_lower_bound`).
    Judging the method against Q_pi and Q_bound of the same x_a means a method cannot earn a
    share by slowing down, and the bound follows the method's own poses, not the baseline's
    (issue 13). NaN when the bound is unavailable or no step can be sampled."""
    from hydroarm_control.resolution.base import ResolutionParams
    from hydroarm_control.resolution.optimal import flow_lower_bound  # a plain import (issue 16)

    params = ResolutionParams.from_config(model.config)
    idx = np.flatnonzero(window.mask(data.t_setpoint))
    if len(idx) == 0 or len(data.t_state) == 0:
        return math.nan, math.nan, math.nan
    if len(idx) > samples:
        idx = idx[np.linspace(0, len(idx) - 1, samples).round().astype(int)]
    state = np.searchsorted(data.t_state, data.t_setpoint[idx], side="right") - 1
    qm, qp, qb = [], [], []
    for i, j in zip(idx, state, strict=True):
        if j < 0:
            continue
        q, qdot = data.q[j], data.qdot_setpoint[i]
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qdot))):
            continue
        jac = model.position_jacobian(q)
        xa = jac @ qdot
        if float(np.linalg.norm(xa)) < 1e-6:
            continue
        try:
            bound = flow_lower_bound(model, q, xa, params)
        except Exception:  # noqa: BLE001 (a failed LP is skipped, as in the bag analysis)
            continue
        qm.append(model.demand_flow(q, qdot))
        qp.append(model.demand_flow(q, np.linalg.pinv(jac) @ xa))
        qb.append(bound)
    if not qm:
        return math.nan, math.nan, math.nan
    return float(np.mean(qm)), float(np.mean(qp)), float(np.mean(qb))


def joint_extras(data: RunData, model: ArmModel, window: Window) -> dict[str, object]:
    """Per-joint figures: mean |q_dot_i| in the window [rad/s] (Figure 9), the largest step
    change of a commanded joint velocity in the window [rad/s], and over the whole run the
    largest excursion past a Table 1 limit and the smallest margin to one [rad]."""
    ms = window.mask(data.t_state)
    t, qd = data.t_state[ms], data.qdot[ms]
    speeds = tuple(bm.time_average(t, np.abs(qd[:, j])) if len(t) else math.nan
                   for j in range(qd.shape[1]))
    msp = window.mask(data.t_setpoint)
    v = data.qdot_setpoint[msp]
    step = float(np.nanmax(np.abs(np.diff(v, axis=0)))) if len(v) > 1 else math.nan
    q = data.q[np.all(np.isfinite(data.q), axis=1)]
    if len(q):
        below = model.lower[None, :] - q
        above = q - model.upper[None, :]
        violation = float(max(0.0, np.max(below), np.max(above)))
        margin = float(np.min(np.minimum(-below, -above)))
    else:
        violation = margin = math.nan
    return {"mean_joint_speeds": speeds, "max_velocity_step": step,
            "limit_violation": violation, "min_limit_margin": margin}



RIPPLE_SPAN = 0.25  # [s] joint-velocity ripple = q_dot minus its moving average over this span


def velocity_ripple(data: RunData, window: Window) -> tuple[float, str, float]:
    """The largest joint-velocity ripple in the window: (rms of q_dot_i minus its 0.25 s moving
    average [rad/s], that joint's name, the ripple's dominant frequency [Hz]). A smooth motion
    has almost none; a joint oscillating around its setpoint shows up here."""
    ms = window.mask(data.t_state)
    t, qd = data.t_state[ms], data.qdot[ms]
    if len(t) < 8:
        return math.nan, "", math.nan
    n = bm.samples_for(RIPPLE_SPAN, t)
    hf = qd - bm.mean_filter(qd, n)
    rms = np.sqrt(np.nanmean(hf ** 2, axis=0))
    j = int(np.nanargmax(rms))
    dt = float(np.median(np.diff(t)))
    spectrum = np.abs(np.fft.rfft(np.nan_to_num(hf[:, j])))
    freqs = np.fft.rfftfreq(len(t), dt)
    freq = float(freqs[1:][np.argmax(spectrum[1:])]) if len(freqs) > 1 else math.nan
    return float(rms[j]), data.joint_names[j], freq


def filtered_speed(data: RunData, window: Window, span: float) -> float:
    """Average endpoint speed [m/s] as Figure 13 shows it: the norm of the endpoint velocity
    (central differences of the forward-kinematics path) after a `span` [s] mean filter,
    time-averaged over the window."""
    # The plant re-sends step 0 until the chain answers: keep one sample per stamp (the last).
    t, keep = np.unique(data.t_state[::-1], return_index=True)
    pos = data.endpoint[::-1][keep]
    if len(t) < 3:
        return math.nan
    vel = bm.mean_filter(bm.velocities(t, pos), bm.samples_for(span, t))
    ms = window.mask(t)
    if ms.sum() < 2:
        return math.nan
    return bm.time_average(t[ms], np.linalg.norm(vel[ms], axis=1))


@dataclass(frozen=True, eq=False)
class ExperimentContext(RunContext):
    """A `RunContext` with the protocol's settings the experiment-level figures need."""

    motion_filter: float = 0.05  # [s] Figure 13's mean filter (`motion_filter_s`)
    own_states: bool = False  # compute issue 13's flows on the run's own states (LPs)

    @cached_property
    def joints(self) -> dict[str, object]:
        return joint_extras(self.data, self.model, self.window)

    @cached_property
    def ripple(self) -> tuple[float, str, float]:
        return velocity_ripple(self.data, self.window)

    @cached_property
    def own(self) -> tuple[float, float, float]:
        if not self.own_states:
            return math.nan, math.nan, math.nan
        return own_states_flows(self.data, self.model, self.window)


def _x(c: RunContext) -> ExperimentContext:
    if not isinstance(c, ExperimentContext):
        raise TypeError(f"experiment metrics need an ExperimentContext, got {type(c).__name__}")
    return c


def _filtered_speed(c: RunContext) -> float | None:
    return filtered_speed(c.data, c.window, _x(c).motion_filter)


def _cumulative_flow(c: RunContext) -> float | None:
    """Integral of the pump flow over the window [m^3] (eq 38's volume)."""
    d, mh = c.data, c.hps_mask
    return bm.integral(d.t_hps[mh], d.pump_flow[mh]) if mh.sum() > 1 else math.nan


def _saturated_fraction(c: RunContext) -> float | None:
    sat, duration = METRICS["saturated_time"].compute, METRICS["duration"].compute
    assert sat is not None and duration is not None
    s, t = sat(c), duration(c)
    s_f = math.nan if s is None else s
    return s_f / t if t is not None and t > 0 else math.nan


def _joint_speed(j: int) -> Callable[[RunContext], float | None]:
    def speed(c: RunContext) -> float | None:
        speeds = _x(c).joints["mean_joint_speeds"]
        assert isinstance(speeds, tuple)
        return float(speeds[j]) if j < len(speeds) else math.nan
    return speed


def _joint(key: str) -> Callable[[RunContext], float | None]:
    def value(c: RunContext) -> float | None:
        v = _x(c).joints[key]
        assert isinstance(v, float)
        return v
    return value


def _ripple(i: int) -> Callable[[RunContext], float | None]:
    def value(c: RunContext) -> float | None:
        v = _x(c).ripple[i]
        assert isinstance(v, float)
        return v
    return value


def _own(i: int) -> Callable[[RunContext], float | None]:
    def value(c: RunContext) -> float | None:
        return _x(c).own[i]
    return value


def _steps(c: RunContext) -> float | None:
    return float(c.flow_mask.sum())


HERTZ = Unit("Hz")
M = Metric
EXPERIMENT_METRICS: Registry[Any] = METRICS.extend((
    M("mean_endpoint_speed", "average endpoint speed, mean filtered", "m/s", MM_PER_S,
      _filtered_speed, 2, FILTERED_SPEED_KEY,
      report_label="average endpoint speed (mean filtered)", kind="speed"),
    M("cumulative_flow", "cumulative flow", "m^3", MILLILITRE, _cumulative_flow, 1,
      kind="flow"),
    M("saturated_fraction", "time saturated", "", PERCENT, _saturated_fraction, 1,
      kind="flow"),
    *(M(f"mean_joint{j + 1}_speed", f"average joint {j + 1} speed", "rad/s", DEG_PER_S,
        _joint_speed(j), 2, kind="joints") for j in range(7)),
    M("max_velocity_step", "largest joint velocity step", "rad/s", DEG_PER_S,
      _joint("max_velocity_step"), 3, kind="joints"),
    M("limit_violation", "largest excursion past a joint limit", "rad", DEGREE,
      _joint("limit_violation"), 3, kind="joints"),
    M("min_limit_margin", "smallest joint-limit margin", "rad", DEGREE,
      _joint("min_limit_margin"), 2, kind="joints"),
    M("ripple", "largest joint-velocity ripple (rms)", "rad/s", DEG_PER_S, _ripple(0), 2,
      kind="joints"),
    M("ripple_hz", "dominant frequency of that ripple", "Hz", HERTZ, _ripple(2), 1,
      kind="joints"),
    M("own_method_flow", "demand on its own states", "m^3/s", L_PER_MIN, _own(0), 3,
      kind="flow"),
    M("own_pinv_flow", "eq 14 on its own states", "m^3/s", L_PER_MIN, _own(1), 3, kind="flow"),
    M("own_bound_flow", "bound on its own states", "m^3/s", L_PER_MIN, _own(2), 3,
      kind="flow"),
    M("steps", "control steps", "", COUNT, _steps, 0, relative=False),
    # Across runs: registered for their units and names, computed by the report and checks.
    M("unsaturated_peak_flow", "unsaturated peak flow", "m^3/s", L_PER_MIN, None, 3,
      kind="flow"),
    M("max_flow_reduction", "largest instantaneous flow reduction", "m^3/s", L_PER_MIN, None, 3,
      kind="flow"),
    M("mean_power_change", "average power change", "W", WATT, None, 1, kind="flow"),
    M("bound_share_own", "share of the achievable cut on its own states", "", PERCENT, None, 1,
      relative=False),
    # Issue 17: (v - v_AS) / (v_opt - v_AS) in the fastest traversal of a path under Q_f, v_opt
    # the whole-task optimum's (experiments.wholetask).
    M("speed_up_share", "share of the achievable speed-up", "", PERCENT, None, 1,
      relative=False),
))
"""The experiments' registry: the bag analysis' figures, then the experiment-level ones."""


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
    # Issue 17: the whole-task optimum along the pseudo-inverse reference's recorded path over
    # the window (the registry's `whole_task_optimum_flow` [m^3/s]) and the share of its cut.
    whole_task_optimum_flow: float = float("nan")
    whole_task_share: float = float("nan")
    bag: str = field(default="", compare=False)
