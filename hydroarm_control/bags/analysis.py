"""The paper's Section 4 metrics of one recorded run (and against a reference run).

    from hydroarm_control.bags import analyse
    a = analyse("bags/sat_asfo", reference="bags/nosat_pinv", window="10:40")
    a["path_speed"], a["max_direction_error"]                  # SI: m/s, rad
    a["avg_endpoint_speed_mm_s"], a["max_direction_error_deg"]  # the same, as displayed

Each figure is one `Metric` of the registry `METRICS` (SI key, function over a `RunContext`,
SI unit, display unit and display key; `hydroarm_control.bags.registry`); `analyse` builds the
context and evaluates the registry (`analysis_of`).

What is measured, and from which topic (times are header stamps, sim time when it runs from 0):

- system flow (pump_flow of hps_state, the flow meter at the HPS outlet, Figures 10 and 12),
  average (time-weighted) and peak [L/min];
- demand flow Q_kn (demand_flow_after of flow_estimate, eq 22) and the unsaturated demand Q_d
  before eqs 20-21 (demand_flow_before, eq 17) [L/min];
- energy E_c = integral p Q dt (eq 38) with p the system pressure setting (pressure_setpoint,
  12 MPa: the paper's 80.128 kJ is 12 MPa x 6677.3 mL) and Q = pump_flow [kJ], the average power
  E_c / T [W], and the same integral at the measured outlet pressure (supply_pressure) [kJ];
- theoretical joint flow, eq 18 summed over joints from the desired joint velocities of
  joint_setpoint (Figure 8; joint_states if no setpoints were recorded) [L/min];
- average endpoint speed: path length of the forward kinematics (eq 3) of the recorded joint
  positions over the elapsed time (Section 4.3) [mm/s];
- with a reference run (the "normal trajectory", Figure 11): in the x = 0 plane, the distance of
  each endpoint point to the reference path curve, max and average [mm] (Figure 14), and the
  largest angle between the endpoint velocity and the reference path tangent at the nearest point
  [deg] (velocity by central differences after a 50 ms mean filter, ignored below 10 mm/s);
- time saturated (saturated flag of flow_estimate) [s]; compute time per step, mean and p99 [ms];
- issue 7: the instantaneous flow lower bound (`resolution.optimal.flow_lower_bound`) at the
  recorded (q, commanded xdot) steps, averaged [L/min]; with a pseudo_inverse reference, the share
  of the possible reduction captured: (D_ref - D) / (D_ref - B_ref) with D the average demand flow
  and B_ref the bound averaged over the reference run's steps [%].
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hydroarm_base.typing import FloatArray
from hydroarm_base.units import LPM
from hydroarm_control.bags import metrics as m
from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.reader import (
    SIM_TIME_LIMIT_NS,
    Bag,
    DiagnosticSeries,
    JointSeries,
    ProgressFn,
    ValuesSeries,
    decode_stamped_doubles,
)
from hydroarm_control.bags.registry import (
    COUNT,
    DEGREE,
    KILOJOULE,
    L_PER_MIN,
    MILLIMETRE,
    MILLISECOND,
    MM_PER_S,
    PERCENT,
    SECOND,
    WATT,
    Metric,
    Registry,
    Unit,
    UnknownMetricError,
)
from hydroarm_control.model.arm import ArmModel
from hydroarm_msgs_py import topics as contract

PLANE = (1, 2)  # the x = 0 plane of Figure 11: (y, z) columns


# ---- topics and windows --------------------------------------------------------------------


@dataclass(frozen=True)
class RunTopics:
    """Full names of the topics the analysis reads, under one prefix."""

    joint_states: str
    joint_setpoint: str
    flow_estimate: str
    hps_state: str
    flow_values: str  # numeric twins, preferred when recorded (older bags have only the above)
    hps_values: str
    ee_velocity_cmd: str
    target_point: str

    @classmethod
    def under(cls, prefix: str = contract.DEFAULT_PREFIX) -> RunTopics:
        return cls(
            joint_states=contract.JOINT_STATES.resolve(prefix),
            joint_setpoint=contract.JOINT_SETPOINT.resolve(prefix),
            flow_estimate=contract.FLOW_ESTIMATE.resolve(prefix),
            hps_state=contract.HPS_STATE.resolve(prefix),
            flow_values=contract.FLOW_VALUES.resolve(prefix),
            hps_values=contract.HPS_VALUES.resolve(prefix),
            ee_velocity_cmd=contract.EE_VELOCITY_CMD.resolve(prefix),
            target_point=contract.TARGET_POINT.resolve(prefix),
        )


@dataclass(frozen=True)
class Window:
    """A time window [s] on the run's clock (sim time; else seconds since the first message)."""

    start: float | None = None
    end: float | None = None

    @classmethod
    def parse(cls, text: str | Window | tuple[float, float] | None) -> Window:
        """"10:40", "10:", ":40", "" or None (everything), or a (start, end) pair."""
        if text is None or isinstance(text, Window):
            return text or cls()
        if isinstance(text, (tuple, list)):
            if len(text) != 2:
                raise BagError(f"window must be (start, end), got {text!r}")
            return cls._checked(float(text[0]), float(text[1]))
        s = str(text).strip()
        if not s:
            return cls()
        if ":" not in s:
            raise BagError(f"window {text!r} must look like START:END in seconds, e.g. 10:40")
        a, b = s.split(":", 1)
        try:
            start = float(a) if a.strip() else None
            end = float(b) if b.strip() else None
        except ValueError:
            raise BagError(f"window {text!r} must look like START:END in seconds, "
                           "e.g. 10:40") from None
        return cls._checked(start, end)

    @classmethod
    def _checked(cls, start: float | None, end: float | None) -> Window:
        for v in (start, end):
            if v is not None and not math.isfinite(v):
                raise BagError(f"window bounds must be finite seconds, got {start}:{end}")
        if start is not None and end is not None and end <= start:
            raise BagError(f"window end {end} s must be after its start {start} s")
        return cls(start, end)

    def mask(self, t: FloatArray) -> NDArray[np.bool_]:
        ok = np.ones(len(t), bool)
        if self.start is not None:
            ok &= t >= self.start - 1e-9
        if self.end is not None:
            ok &= t <= self.end + 1e-9
        return ok

    def __str__(self) -> str:
        if self.start is None and self.end is None:
            return "whole run"
        a = "" if self.start is None else f"{self.start:g}"
        b = "" if self.end is None else f"{self.end:g}"
        return f"{a}:{b} s"


# ---- the recorded run as arrays ------------------------------------------------------------


@dataclass(frozen=True)
class RunData:
    """Everything the metrics and plots need from one bag, as numpy arrays (SI, t in s)."""

    path: str
    name: str
    method: str
    run_info: Mapping[str, Any]
    joint_names: tuple[str, ...]
    t_state: FloatArray
    q: FloatArray  # (N, 7) [rad]
    qdot: FloatArray  # (N, 7) [rad/s]
    endpoint: FloatArray  # (N, 3) tool position by forward kinematics [m]
    t_setpoint: FloatArray
    q_setpoint: FloatArray
    qdot_setpoint: FloatArray
    t_hps: FloatArray
    pump_flow: FloatArray  # [m^3/s]
    supply_pressure: FloatArray  # [Pa] measured at the pump outlet
    pressure_setpoint: FloatArray  # [Pa] the system pressure setting (eq 38's p)
    hps_q_max: FloatArray  # [m^3/s]
    hps_energy: FloatArray  # plant's running E_c [J]
    t_flow: FloatArray
    demand_before: FloatArray  # [m^3/s]
    demand_after: FloatArray
    q_f: FloatArray
    q_max: FloatArray
    saturated: NDArray[np.bool_]
    compute_time: FloatArray  # [s]
    fallback: NDArray[np.bool_]
    t_cmd: FloatArray
    xdot_cmd: FloatArray  # (N, 3) [m/s]
    t_target: FloatArray
    target: FloatArray  # (N, 3) [m]
    origin_ns: int = 0
    counts: Mapping[str, int] = field(default_factory=dict)


def _seconds(ns: NDArray[np.int64], origin: int) -> FloatArray:
    return (np.asarray(ns, np.int64) - origin).astype(np.float64) / 1e9


def _fk_positions(model: ArmModel, q: FloatArray) -> FloatArray:
    """Eq 3 at every row of q: tool positions [m] (Pinocchio, one pass per sample)."""
    import pinocchio as pin

    out = np.empty((len(q), 3))
    pm, pd, fid = model.pin_model, model.pin_model.createData(), model.tool_frame_id
    fk = pin.framesForwardKinematics
    for i in range(len(q)):
        fk(pm, pd, q[i])
        out[i] = pd.oMf[fid].translation
    return out


def _majority(values: list[str]) -> str:
    counts: dict[str, int] = {}
    for v in values:
        if v:
            counts[v] = counts.get(v, 0) + 1
    return max(counts, key=counts.__getitem__) if counts else ""


def load_run(path: str | os.PathLike[str] | Bag, model: ArmModel | None = None, *,
             prefix: str | None = None, progress: ProgressFn | None = None) -> RunData:
    """Read a run's topics in one pass and compute the endpoint path (forward kinematics)."""
    if isinstance(path, Bag):
        return _load(path, model, prefix, progress)
    with Bag(path) as bag:
        return _load(bag, model, prefix, progress)


def _load(bag: Bag, model: ArmModel | None, prefix: str | None,
          progress: ProgressFn | None) -> RunData:
    model = model or ArmModel.from_config()
    info = bag.run_info
    tp = RunTopics.under(prefix or str(info.get("prefix", contract.DEFAULT_PREFIX)))
    bag.require(tp.joint_states, "sensor_msgs/msg/JointState")
    wanted = [t for t in vars(tp).values() if bag.has(t)]
    if bag.has(tp.hps_values):
        wanted = [t for t in wanted if t != tp.hps_state]
    if bag.has(tp.flow_values) and info.get("method"):  # else flow_estimate names the method
        wanted = [t for t in wanted if t != tp.flow_estimate]
    raw = bag.collect(wanted, progress)
    names = model.joint_names

    def joints(topic: str) -> JointSeries | None:
        if topic not in raw:
            return None
        return JointSeries.from_raw(*raw[topic]).select(names).last_per_stamp()

    def diag(topic: str) -> DiagnosticSeries | None:
        return DiagnosticSeries.from_raw(*raw[topic]).last_per_stamp() if topic in raw else None

    js = joints(tp.joint_states)
    assert js is not None
    sp = joints(tp.joint_setpoint)
    def values(topic: str) -> ValuesSeries | None:
        return ValuesSeries.from_raw(*raw[topic]).last_per_stamp() if topic in raw else None

    # The numeric topics when recorded, else the DiagnosticArrays of older bags (same numbers).
    hps = values(tp.hps_values) or diag(tp.hps_state)
    fe_diag = diag(tp.flow_estimate)
    fe = values(tp.flow_values) or fe_diag
    cmd = (decode_stamped_doubles(*raw[tp.ee_velocity_cmd], 6) if tp.ee_velocity_cmd in raw
           else None)
    tgt = decode_stamped_doubles(*raw[tp.target_point], 3) if tp.target_point in raw else None

    firsts = [int(s[0]) for s in (js.time_ns, sp.time_ns if sp else None,
                                  hps.time_ns if hps else None, fe.time_ns if fe else None)
              if s is not None and len(s)]
    lasts = [int(s[-1]) for s in (js.time_ns,) if len(s)]
    origin = 0 if max(lasts + firsts) < SIM_TIME_LIMIT_NS else min(firsts)

    def t(ns: NDArray[np.int64] | None) -> FloatArray:
        return np.zeros(0) if ns is None else _seconds(ns, origin)

    empty2 = np.zeros((0, len(names)))
    method = str(info.get("method") or (_majority(fe_diag.strings("method")) if fe_diag else "")
                 or bag.name)
    return RunData(
        path=str(bag.path), name=bag.name, method=method, run_info=info, joint_names=names,
        t_state=t(js.time_ns), q=js.position, qdot=js.velocity,
        endpoint=_fk_positions(model, js.position),
        t_setpoint=t(sp.time_ns if sp else None),
        q_setpoint=sp.position if sp else empty2, qdot_setpoint=sp.velocity if sp else empty2,
        t_hps=t(hps.time_ns if hps else None),
        pump_flow=hps.floats("pump_flow") if hps else np.zeros(0),
        supply_pressure=hps.floats("supply_pressure") if hps else np.zeros(0),
        pressure_setpoint=hps.floats("pressure_setpoint") if hps else np.zeros(0),
        hps_q_max=hps.floats("q_max") if hps else np.zeros(0),
        hps_energy=hps.floats("energy") if hps else np.zeros(0),
        t_flow=t(fe.time_ns if fe else None),
        demand_before=fe.floats("demand_flow_before") if fe else np.zeros(0),
        demand_after=fe.floats("demand_flow_after") if fe else np.zeros(0),
        q_f=fe.floats("q_f") if fe else np.zeros(0),
        q_max=fe.floats("q_max") if fe else np.zeros(0),
        saturated=fe.bools("saturated") if fe else np.zeros(0, bool),
        compute_time=fe.floats("compute_time") if fe else np.zeros(0),
        fallback=fe.bools("fallback") if fe else np.zeros(0, bool),
        t_cmd=t(cmd[0] if cmd else None),
        xdot_cmd=cmd[1][:, :3] if cmd else np.zeros((0, 3)),
        t_target=t(tgt[0] if tgt else None), target=tgt[1] if tgt else np.zeros((0, 3)),
        origin_ns=origin, counts={k: len(v[0]) for k, v in raw.items()},
    )


# ---- the shared pieces: path errors, the flow bounds ---------------------------------------


@dataclass(frozen=True)
class PathErrors:
    """Endpoint errors against a reference path in the x = 0 plane, per joint-state sample."""

    t: FloatArray
    position: FloatArray  # [m]
    direction: FloatArray  # [rad], NaN where the endpoint is (nearly) still


def path_errors(run: RunData, reference: RunData, window: Window, *,
                velocity_filter: float = 0.05, min_speed: float = 0.01,
                reference_window: Window | None = None) -> PathErrors:
    """Figure 14: distance to the reference path curve and velocity-direction error.

    `velocity_filter` [s] mean-filters the endpoint velocity and the reference path used for the
    tangents (not for the distances, so the filter cannot shrink the circle into an error).
    """
    ref_mask = (reference_window or window).mask(reference.t_state)
    ref_plane = reference.endpoint[:, PLANE]
    ref_smooth = m.mean_filter(ref_plane, m.samples_for(velocity_filter, reference.t_state))
    ref_path = ref_plane[ref_mask]
    mask = window.mask(run.t_state)
    if ref_mask.sum() < 2 or mask.sum() < 2:
        raise BagError("not enough endpoint samples in the window for path errors")
    # Differentiate and filter over the whole run, then cut the window: no artificial edges.
    plane = run.endpoint[:, PLANE]
    vel_all = m.mean_filter(m.velocities(run.t_state, plane),
                            m.samples_for(velocity_filter, run.t_state))
    t = run.t_state[mask]
    try:
        dist, tangent = m.nearest_on_path(plane[mask], ref_path,
                                          tangent_path=ref_smooth[ref_mask])
    except ValueError as err:
        raise BagError(f"reference {reference.name}: {err}") from err
    vel = vel_all[mask]
    return PathErrors(t, dist, m.direction_errors(vel, tangent, min_speed))


BoundFn = Callable[[ArmModel, FloatArray, FloatArray, Any], float]


def _bound_function() -> tuple[BoundFn | None, str]:
    from hydroarm_control.resolution.optimal import flow_lower_bound  # a plain import (issue 16)

    return flow_lower_bound, ""


def mean_flow_lower_bound(run: RunData, model: ArmModel, window: Window, *,
                          samples: int = 1500, progress: ProgressFn | None = None
                          ) -> tuple[float | None, str]:
    """Issue 7's instantaneous bound averaged over the run's steps in the window [m^3/s], and a
    note on why it is missing or partial ("" when complete)."""
    fn, why = _bound_function()
    if fn is None:
        return None, why
    if len(run.t_cmd) == 0:
        return None, "flow lower bound needs ee_velocity_cmd (not recorded)"
    from hydroarm_control.resolution.base import ResolutionParams

    params = ResolutionParams.from_config(model.config)
    if len(run.q_max) and np.isfinite(run.q_max).any():
        finite = lambda a: float(a[np.isfinite(a)][-1])  # noqa: E731
        params = replace(params, q_max=finite(run.q_max))
    idx = np.flatnonzero(window.mask(run.t_cmd))
    if len(idx) == 0:
        return None, "no commanded endpoint velocity in the window"
    if samples and len(idx) > samples:
        idx = idx[np.linspace(0, len(idx) - 1, samples).round().astype(int)]
    state_idx = np.searchsorted(run.t_state, run.t_cmd[idx], side="right") - 1
    values, times, failures = [], [], 0
    for n, (i, j) in enumerate(zip(idx, state_idx, strict=True)):
        if j < 0:
            continue
        q, xdot = run.q[j], run.xdot_cmd[i]
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(xdot))):
            continue
        try:
            values.append(fn(model, q, xdot, params))
            times.append(run.t_cmd[i])
        except Exception:  # noqa: BLE001 (a failed LP is counted, not fatal)
            failures += 1
        if progress is not None and n % 100 == 0:
            progress(n, len(idx))
    if not values:
        return None, f"flow lower bound failed at every step ({failures})"
    note = f"flow lower bound failed at {failures} steps (skipped)" if failures else ""
    return float(np.mean(values)), note


def lower_bound_average(run: RunData, model: ArmModel, window: Window, *, samples: int = 1500,
                        progress: ProgressFn | None = None) -> tuple[float | None, str]:
    """Deprecated: `mean_flow_lower_bound` in L/min (it returns m^3/s)."""
    warnings.warn("lower_bound_average returns L/min; use mean_flow_lower_bound (m^3/s)",
                  DeprecationWarning, stacklevel=2)
    value, note = mean_flow_lower_bound(run, model, window, samples=samples, progress=progress)
    return (None if value is None else value / LPM), note


def whole_task_optimum_flow(run: RunData, model: ArmModel, window: Window
                            ) -> tuple[float | None, str]:
    """Issue 17: the least mean demand flow any method could have used along this run's
    endpoint path in `window`, at its timing (`hydroarm_control.optimum`) [m^3/s]."""
    from hydroarm_control.optimum import (
        FlowKinematics,
        OptimumError,
        OptimumSettings,
        TaskPath,
        min_mean_flow,
    )

    t, first = np.unique(run.t_state, return_index=True)
    keep = window.mask(t)
    if keep.sum() < 3:
        return None, "whole-task optimum needs at least 3 joint states in the window"
    q, t = run.q[first][keep], t[keep]
    dts = np.diff(t)
    dt = float(np.median(dts))
    if float(np.max(np.abs(dts - dt))) > 0.05 * dt:
        return None, "whole-task optimum needs evenly stamped joint states (a lock-step run)"
    positions = run.endpoint[first][keep]
    try:
        path = TaskPath(positions=positions, dt=dt, q_guess=q)
        opt = min_mean_flow(FlowKinematics.of(model), path,
                            OptimumSettings(q_leak=model.config.hydraulics.q_leak,
                                            closure_tolerance=0.0))
    except OptimumError as err:
        return None, f"whole-task optimum unavailable: {err}"
    return opt.mean_flow, ""


def whole_task_optimum(run: RunData, model: ArmModel, window: Window) -> tuple[float | None, str]:
    """Deprecated: `whole_task_optimum_flow` in L/min (it returns m^3/s)."""
    warnings.warn("whole_task_optimum returns L/min; use whole_task_optimum_flow (m^3/s)",
                  DeprecationWarning, stacklevel=2)
    value, note = whole_task_optimum_flow(run, model, window)
    return (None if value is None else value / LPM), note


# ---- the metrics: one registry, in SI ------------------------------------------------------

DEFAULT_VELOCITY_FILTER = 0.05  # [s] mean filter for Figure 14's directions (run_info may say)
DEFAULT_BOUND_SAMPLES = 1500  # sampled steps for the lower bound (an LP each)


def _mean_peak(t: FloatArray, y: FloatArray, mask: NDArray[np.bool_]
               ) -> tuple[float | None, float | None]:
    """Time-weighted mean and peak of a signal over the mask (None when nothing is finite)."""
    tt, yy = t[mask], y[mask]
    ok = np.isfinite(yy)
    if ok.sum() == 0:
        return None, None
    return m.time_average(tt, yy), float(np.max(yy[ok]))


@dataclass(frozen=True, eq=False)
class RunContext:
    """One decoded run over one window with the analysis' options: what every metric reads.

    The pieces several metrics share (masks, eq 38's energy, Figure 14's errors, the bounds) are
    computed once per context, on first use (`cached_property`; the context stays immutable).
    """

    data: RunData
    window: Window
    model: ArmModel
    reference: RunData | None = None
    velocity_filter: float = DEFAULT_VELOCITY_FILTER  # [s]
    min_speed: float = 0.01  # [m/s] directions below it are not judged
    lower_bound: bool = True  # issue 7's bound (an LP per sampled step)
    bound_samples: int = DEFAULT_BOUND_SAMPLES
    cut_share: bool = True  # the share of the cut against a pseudo-inverse reference's bound
    optimum: bool = False  # issue 17's whole-task optimum (a trajectory optimisation)
    whole_task: tuple[float | None, str] | None = None  # precomputed along the reference [m^3/s]

    # -- windows
    @cached_property
    def state_mask(self) -> NDArray[np.bool_]:
        return self.window.mask(self.data.t_state)

    @cached_property
    def hps_mask(self) -> NDArray[np.bool_]:
        return self.window.mask(self.data.t_hps)

    @cached_property
    def flow_mask(self) -> NDArray[np.bool_]:
        return self.window.mask(self.data.t_flow)

    @property
    def has_hps(self) -> bool:
        return bool(self.hps_mask.sum() > 1)

    @property
    def has_flow(self) -> bool:
        return bool(self.flow_mask.sum())

    # -- shared measurements
    @cached_property
    def system_flow(self) -> tuple[float | None, float | None]:
        """Pump outlet flow, mean and peak [m^3/s] (Figures 10 and 12)."""
        return _mean_peak(self.data.t_hps, self.data.pump_flow, self.hps_mask)

    @cached_property
    def demand_flow(self) -> tuple[float | None, float | None]:
        """Q_kn of eq 22, mean and peak [m^3/s]."""
        return _mean_peak(self.data.t_flow, self.data.demand_after, self.flow_mask)

    @cached_property
    def demand_before(self) -> tuple[float | None, float | None]:
        """Q_d of eq 17 before eqs 20-21, mean and peak [m^3/s]."""
        return _mean_peak(self.data.t_flow, self.data.demand_before, self.flow_mask)

    @cached_property
    def energy(self) -> tuple[float, float, float] | None:
        """(E_c at the pressure setting [J], its span [s], E_c at the measured pressure [J])."""
        if not self.has_hps:
            return None
        d, mh = self.data, self.hps_mask
        # Eq 38 as the paper evaluates it: the system pressure p (the 12 MPa setting) times the
        # measured flow; the plant's measured outlet pressure sags when the pump saturates.
        p_set = d.pressure_setpoint[mh] if np.isfinite(d.pressure_setpoint[mh]).all() \
            else d.supply_pressure[mh]
        e = m.energy(d.t_hps[mh], p_set, d.pump_flow[mh])
        span = float(d.t_hps[mh][-1] - d.t_hps[mh][0])
        return e, span, m.energy(d.t_hps[mh], d.supply_pressure[mh], d.pump_flow[mh])

    @property
    def joint_flow_from_states(self) -> bool:
        """Eq 18 from joint_states, because no joint_setpoint was recorded."""
        return not len(self.data.t_setpoint)

    @cached_property
    def path(self) -> tuple[PathErrors | None, str]:
        """Figure 14's errors against the reference (None and why when unavailable)."""
        if self.reference is None:
            return None, ""
        try:
            return path_errors(self.data, self.reference, self.window,
                               velocity_filter=self.velocity_filter,
                               min_speed=self.min_speed), ""
        except BagError as err:
            return None, f"path errors unavailable: {err}"

    @property
    def judged_against_pseudo_inverse(self) -> bool:
        return self.reference is not None and self.reference.method == "pseudo_inverse"

    @cached_property
    def bound(self) -> tuple[float | None, str]:
        if not self.lower_bound:
            return None, ""
        return mean_flow_lower_bound(self.data, self.model, self.window,
                                     samples=self.bound_samples)

    @cached_property
    def reference_bound(self) -> tuple[float | None, str]:
        """The bound along the pseudo-inverse reference run (for the share of the cut)."""
        if not self.cut_share or self.bound[0] is None or not self.judged_against_pseudo_inverse:
            return None, ""
        assert self.reference is not None
        return mean_flow_lower_bound(self.reference, self.model, self.window,
                                     samples=self.bound_samples)

    @cached_property
    def reference_demand(self) -> float | None:
        """The reference run's mean demand flow Q_kn over the window [m^3/s]."""
        assert self.reference is not None
        ref = self.reference
        return _mean_peak(ref.t_flow, ref.demand_after, self.window.mask(ref.t_flow))[0]

    @cached_property
    def whole_task_flow(self) -> tuple[float | None, str]:
        """Issue 17's optimum along the pseudo-inverse reference's path (the task every run is
        judged on) when there is one, else along the run's own path [m^3/s]."""
        if not self.optimum:
            return None, ""
        on_reference = self.judged_against_pseudo_inverse
        if self.whole_task is not None and on_reference:
            return self.whole_task
        assert self.reference is not None or not on_reference
        return whole_task_optimum_flow(self.reference if on_reference and self.reference
                                       else self.data, self.model, self.window)

    def notes(self) -> tuple[str, ...]:
        """Why figures are missing or where they come from, in the order of the analysis."""
        out = []
        if not self.has_hps:
            out.append("no hps_state in the window: system flow and energy unavailable")
        if self.joint_flow_from_states:
            out.append("theoretical joint flow from joint_states (no joint_setpoint recorded)")
        if self.path[1]:
            out.append(self.path[1])
        if not self.has_flow:
            out.append("no flow_estimate in the window: demand flow, saturation and timing "
                       "unavailable")
        if self.lower_bound:
            if self.bound[1]:
                out.append(self.bound[1])
            if self.reference_bound[1]:
                out.append(f"reference: {self.reference_bound[1]}")
        if self.optimum:
            if self.whole_task_flow[1]:
                out.append(self.whole_task_flow[1])
            elif not self.judged_against_pseudo_inverse:
                out.append("whole-task optimum along this run's own path (no pseudo_inverse "
                           "reference given)")
        return tuple(out)


# The metric functions, one per figure (SI; None when the run cannot give it).

def _duration(c: RunContext) -> float | None:
    ts = c.data.t_state[c.state_mask]
    return float(ts[-1] - ts[0]) if len(ts) > 1 else 0.0


def _theoretical_flow(c: RunContext) -> float | None:
    """Eq 18 summed over the joints from the desired joint velocities (Figure 8)."""
    d = c.data
    if c.joint_flow_from_states:
        t, q, qdot, mask = d.t_state, d.q, d.qdot, c.state_mask
    else:
        t, q, qdot = d.t_setpoint, d.q_setpoint, d.qdot_setpoint
        mask = c.window.mask(t)
    if mask.sum() < 2:
        return None
    qq, vv = q[mask], qdot[mask]
    ok = np.all(np.isfinite(qq), axis=1) & np.all(np.isfinite(vv), axis=1)
    if ok.sum() < 2:
        return None
    flows = c.model.cylinders.joint_flows(qq[ok], vv[ok]).sum(axis=1)  # eq 18 [m^3/s]
    return m.time_average(t[mask][ok], flows)


def _path_speed(c: RunContext) -> float | None:
    """Path length of the forward kinematics over the elapsed time (Section 4.3)."""
    ts = c.data.t_state[c.state_mask]
    return m.average_speed(ts, c.data.endpoint[c.state_mask]) if len(ts) > 1 else None


def _max_position_error(c: RunContext) -> float | None:
    errs = c.path[0]
    return None if errs is None else float(np.max(errs.position))


def _mean_position_error(c: RunContext) -> float | None:
    errs = c.path[0]
    return None if errs is None else m.time_average(errs.t, errs.position)


def _max_direction_error(c: RunContext) -> float | None:
    errs = c.path[0]
    if errs is None:
        return None
    d = errs.direction[np.isfinite(errs.direction)]
    return float(d.max()) if len(d) else None


def _energy(i: int) -> Callable[[RunContext], float | None]:
    def energy(c: RunContext) -> float | None:
        e = c.energy
        return None if e is None else e[i]
    return energy


def _mean_power(c: RunContext) -> float | None:
    if c.energy is None:
        return None
    e, span, _ = c.energy
    return e / span if span > 0 else None


def _on_flow_estimate(fn: Callable[[RunData, NDArray[np.bool_]], float | None]
                      ) -> Callable[[RunContext], float | None]:
    def metric(c: RunContext) -> float | None:
        return fn(c.data, c.flow_mask) if c.has_flow else None
    return metric


def _compute_times(d: RunData, mf: NDArray[np.bool_]) -> FloatArray:
    ct = d.compute_time[mf]
    return ct[np.isfinite(ct)]


def _mean_compute_time(d: RunData, mf: NDArray[np.bool_]) -> float | None:
    ct = _compute_times(d, mf)
    return float(np.mean(ct)) if len(ct) else None


def _p99_compute_time(d: RunData, mf: NDArray[np.bool_]) -> float | None:
    ct = _compute_times(d, mf)
    return float(np.percentile(ct, 99)) if len(ct) else None


def _reduction_share(c: RunContext) -> float | None:
    """(D_ref - D) / (D_ref - B_ref): the per-step achievable cut captured, as a fraction."""
    bound = c.reference_bound[0]
    if bound is None:
        return None
    return m.fraction_of_reduction(c.reference_demand, c.demand_flow[0], bound)


def _whole_task_share(c: RunContext) -> float | None:
    best, why = c.whole_task_flow
    if why or best is None or not c.judged_against_pseudo_inverse:
        return None
    return m.fraction_of_reduction(c.reference_demand, c.demand_flow[0], best)


def _pick(fn: Callable[[RunContext], tuple[float | None, ...]], i: int
          ) -> Callable[[RunContext], float | None]:
    def metric(c: RunContext) -> float | None:
        return fn(c)[i]
    return metric


def _system_flow(c: RunContext) -> tuple[float | None, ...]:
    return c.system_flow


def _demand(c: RunContext) -> tuple[float | None, ...]:
    return c.demand_flow


def _demand_before(c: RunContext) -> tuple[float | None, ...]:
    return c.demand_before


def _bound(c: RunContext) -> tuple[float | None, ...]:
    return (c.bound[0],)


def _whole_task(c: RunContext) -> tuple[float | None, ...]:
    return (c.whole_task_flow[0],)


M = Metric  # keeps the table below readable
METRICS: Registry[RunContext] = Registry((
    M("duration", "analysed time", "s", SECOND, _duration, 2, "duration_s", relative=False),
    M("mean_system_flow", "average system flow", "m^3/s", L_PER_MIN, _pick(_system_flow, 0), 3,
      "avg_system_flow_lpm", kind="flow"),
    M("peak_system_flow", "peak system flow", "m^3/s", L_PER_MIN, _pick(_system_flow, 1), 3,
      "peak_system_flow_lpm", kind="flow"),
    M("mean_demand_flow", "average demand flow", "m^3/s", L_PER_MIN, _pick(_demand, 0), 3,
      "avg_demand_flow_lpm", report_label="average demand flow Q_kn (eq 22)", kind="flow"),
    M("peak_demand_flow", "peak demand flow", "m^3/s", L_PER_MIN, _pick(_demand, 1), 3,
      "peak_demand_flow_lpm", kind="flow"),
    M("mean_demand_before", "average demand before eqs 20-21", "m^3/s", L_PER_MIN,
      _pick(_demand_before, 0), 3, "avg_unsaturated_demand_lpm", kind="flow"),
    M("peak_demand_before", "peak demand before eqs 20-21", "m^3/s", L_PER_MIN,
      _pick(_demand_before, 1), 3, "peak_unsaturated_demand_lpm",
      report_label="peak demand Q_d before eqs 20-21", kind="flow"),
    M("mean_theoretical_flow", "theoretical joint flow (eq 18)", "m^3/s", L_PER_MIN,
      _theoretical_flow, 3, "avg_theoretical_joint_flow_lpm", kind="flow"),
    M("energy", "energy E_c (eq 38)", "J", KILOJOULE, _energy(0), 3, "energy_kj", kind="flow"),
    M("mean_power", "average power", "W", WATT, _mean_power, 1, "avg_power_w", kind="flow"),
    M("energy_measured", "energy at the measured pressure", "J", KILOJOULE, _energy(2), 3,
      "energy_measured_kj", kind="flow"),
    M("path_speed", "average endpoint speed", "m/s", MM_PER_S, _path_speed, 2,
      "avg_endpoint_speed_mm_s", report_label="average endpoint speed (path length / time)",
      kind="speed"),
    M("max_position_error", "max position error", "m", MILLIMETRE, _max_position_error, 2,
      "max_position_error_mm", kind="path"),
    M("mean_position_error", "average position error", "m", MILLIMETRE, _mean_position_error, 2,
      "avg_position_error_mm", kind="path"),
    M("max_direction_error", "max velocity direction error", "rad", DEGREE,
      _max_direction_error, 2, "max_direction_error_deg", report_label="max direction error",
      kind="path"),
    M("saturated_time", "time saturated", "s", SECOND,
      _on_flow_estimate(lambda d, mf: m.time_true(d.t_flow[mf], d.saturated[mf])), 2,
      "saturated_time_s", kind="flow"),
    M("mean_compute_time", "compute time per step, mean", "s", MILLISECOND,
      _on_flow_estimate(_mean_compute_time), 3, "compute_time_mean_ms",
      report_label="average compute time per step", kind="compute"),
    M("p99_compute_time", "compute time per step, p99", "s", MILLISECOND,
      _on_flow_estimate(_p99_compute_time), 3, "compute_time_p99_ms",
      report_label="p99 compute time per step", kind="compute"),
    M("fallback_steps", "fallback steps", "", COUNT,
      _on_flow_estimate(lambda d, mf: float(np.sum(d.fallback[mf]))), 0, "fallback_steps",
      relative=False),
    M("lower_bound_flow", "instantaneous flow lower bound", "m^3/s", L_PER_MIN,
      _pick(_bound, 0), 3, "avg_flow_lower_bound_lpm",
      report_label="instantaneous lower bound of demand", kind="flow"),
    M("reduction_share", "share of the per-step achievable cut", "", PERCENT, _reduction_share,
      1, "possible_reduction_share_pct", relative=False),
    M("whole_task_optimum_flow", "whole-task flow optimum (hydroarm-optimum)", "m^3/s",
      L_PER_MIN, _pick(_whole_task, 0), 3, "whole_task_optimum_lpm", kind="flow"),
    M("whole_task_share", "share of the whole-task achievable cut", "", PERCENT,
      _whole_task_share, 1, "whole_task_share_pct", relative=False),
    # Issue 7, across runs (this run, anti_saturation's, the unlimited pump's): no function of
    # one run; `compare(unsaturated=...)` and the experiments' claims compute it.
    M("speed_won_back", "speed lost to saturation won back", "", PERCENT, None, 1,
      "speed_won_back_pct", relative=False),
))
"""Every figure `hydroarm-bag analyse` gives, in the order it prints them."""

# Deprecated: the display-key view of the registry (`METRICS[key]` takes either key).
METRIC_SPECS: Mapping[str, Metric[RunContext]] = MappingProxyType(
    {mt.display_key: mt for mt in METRICS})


def MetricSpec(key: str, label: str, unit: str, digits: int = 2,  # noqa: N802
               relative: bool = True) -> Metric[Any]:
    """Deprecated: a `Metric` shown in `unit` as computed (no SI value behind it)."""
    warnings.warn("MetricSpec is replaced by registry.Metric", DeprecationWarning, stacklevel=2)
    return Metric(key, label, unit, Unit(unit), None, digits, key, relative)


@dataclass(frozen=True)
class Analysis:
    """Metrics of one run over one window.

    `si[key]` holds SI values by metric key (None when not measurable); `a[key]` looks up a
    metric of `metrics` by SI key (the SI value) or by display key (the value in its display
    unit, e.g. `a["avg_system_flow_lpm"]`), and raises `UnknownMetricError` for other keys.
    """

    bag: str
    name: str
    method: str
    window: Window
    si: Mapping[str, float | None]
    reference: str | None = None
    run_info: Mapping[str, Any] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    metrics: Registry[Any] = field(default=METRICS, repr=False, compare=False)

    def __getitem__(self, key: str) -> float | None:
        metric = self.metrics[key]
        value = self.si.get(metric.key)
        return value if key == metric.key else metric.shown(value)

    @property
    def values(self) -> dict[str, float | None]:
        """Display values by display key, in registry order (`hydroarm-bag analyse --json`)."""
        return {mt.display_key: mt.shown(self.si[mt.key]) for mt in self.metrics
                if mt.key in self.si and mt.display_key}

    def with_si(self, **values: float | None) -> Analysis:
        """A copy with these SI values set (keys must be registered)."""
        for k in values:
            if self.metrics[k].key != k:
                raise UnknownMetricError(f"with_si takes SI keys, got display key {k!r}")
        return replace(self, si={**self.si, **values})

    def rows(self) -> Iterator[tuple[Metric[Any], float | None]]:
        """(metric, SI value) of every metric this analysis has, in registry order."""
        for metric in self.metrics:
            if metric.key in self.si:
                yield metric, self.si[metric.key]

    def format(self) -> str:
        lines = [f"{self.name}  (method {self.method}; window {self.window}"
                 + (f"; reference {self.reference})" if self.reference else ")")]
        width = max(len(f"{mt.label} [{mt.display.symbol}]") for mt in METRICS)
        for metric, value in self.rows():
            lines.append(f"  {_row_label(metric):<{width}}  {metric.format(value)}")
        lines.extend(f"  note: {n}" for n in self.notes)
        return "\n".join(lines)


def _row_label(metric: Metric[Any]) -> str:
    unit = metric.display.symbol
    return f"{metric.label} [{unit}]" if unit else metric.label


def format_value(value: float | None, digits: int = 2) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:.{digits}f}"


def analyse(run: str | os.PathLike[str] | RunData, reference: str | os.PathLike[str] | RunData
            | None = None, window: str | Window | tuple[float, float] | None = None, *,
            model: ArmModel | None = None, lower_bound: bool = True,
            bound_samples: int = DEFAULT_BOUND_SAMPLES, optimum: bool = False,
            whole_task_flow: tuple[float | None, str] | None = None,
            velocity_filter: float | None = None, min_speed: float = 0.01,
            progress: ProgressFn | None = None,
            whole_task: tuple[float | None, str] | None = None) -> Analysis:
    """All metrics of one run (see the module docstring). `window` defaults to the run's
    `run_info["window"]` when the recorder was given one, else the whole run.
    `whole_task_flow` is the whole-task optimum along the reference's path [m^3/s] when already
    solved (`analyse_many` solves it once); `whole_task` is the deprecated L/min form."""
    if whole_task is not None:
        warnings.warn("analyse(whole_task=...) takes L/min; pass whole_task_flow (m^3/s)",
                      DeprecationWarning, stacklevel=2)
        best, why = whole_task
        whole_task_flow = (None if best is None else best * LPM), why
    ctx = run_context(run, reference, window, model=model, lower_bound=lower_bound,
                      bound_samples=bound_samples, optimum=optimum,
                      whole_task=whole_task_flow, velocity_filter=velocity_filter,
                      min_speed=min_speed, progress=progress)
    return analysis_of(ctx)


def run_context(run: str | os.PathLike[str] | RunData, reference: str | os.PathLike[str]
                | RunData | None = None, window: str | Window | tuple[float, float] | None = None,
                *, model: ArmModel | None = None, velocity_filter: float | None = None,
                progress: ProgressFn | None = None, **options: Any) -> RunContext:
    """The `RunContext` `analyse` evaluates: loads what is a path, resolves the window and the
    velocity filter from the run's `run_info` when not given."""
    model = model or ArmModel.from_config()
    data = run if isinstance(run, RunData) else load_run(run, model, progress=progress)
    ref = (reference if isinstance(reference, RunData) or reference is None
           else load_run(reference, model, progress=progress))
    win = Window.parse(window) if window is not None else _default_window(data)
    if velocity_filter is None:
        velocity_filter = _run_number(data, "direction_filter_s", DEFAULT_VELOCITY_FILTER)
    return RunContext(data, win, model, ref, velocity_filter, **options)


def analysis_of(ctx: RunContext, metrics: Registry[Any] = METRICS) -> Analysis:
    """Evaluate every metric of `metrics` over one context."""
    values = metrics.evaluate(ctx)
    return Analysis(bag=ctx.data.path, name=ctx.data.name, method=ctx.data.method,
                    window=ctx.window, si=values,
                    reference=ctx.reference.name if ctx.reference is not None else None,
                    run_info=ctx.data.run_info, notes=ctx.notes(), metrics=metrics)


def _run_number(run: RunData, key: str, default: float) -> float:
    try:
        value = float(run.run_info.get(key, default))
    except (TypeError, ValueError):
        return default
    return value if math.isfinite(value) and value >= 0 else default


def _default_window(run: RunData) -> Window:
    w = run.run_info.get("window")
    if isinstance(w, (list, tuple)) and len(w) == 2:
        try:
            return Window.parse((float(w[0]), float(w[1])))
        except (TypeError, ValueError, BagError):
            return Window()
    if isinstance(w, str):
        return Window.parse(w)
    return Window()


def analyse_many(paths: list[str | os.PathLike[str]], *, reference: str | os.PathLike[str]
                 | None = None, window: str | Window | None = None,
                 model: ArmModel | None = None, lower_bound: bool = True,
                 optimum: bool = False, progress: ProgressFn | None = None) -> list[Analysis]:
    """Analyse several runs against one reference, loading the reference and the model once."""
    model = model or ArmModel.from_config()
    ref = load_run(reference, model, progress=progress) if reference is not None else None
    whole_task = None  # along the reference's path: solved once for every run
    if optimum and ref is not None and ref.method == "pseudo_inverse":
        win = Window.parse(window) if window is not None else _default_window(ref)
        whole_task = whole_task_optimum_flow(ref, model, win)
    out = []
    for p in paths:
        same = ref is not None and Path(p).resolve() == Path(ref.path).resolve()
        out.append(analyse(ref if same and ref is not None else p, ref, window, model=model,
                           lower_bound=lower_bound, optimum=optimum, whole_task_flow=whole_task,
                           progress=progress))
    return out
