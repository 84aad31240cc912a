"""Experiment protocols of Section 4, loaded from `config/experiments/*.yaml`.

A protocol is the paper's experimental setting (supply pressure and Q_max, the eq 36 circle, the
10 ms step, the start pose, the algorithm window t = 10 s .. 40 s) plus the runs to make, one per
resolution method. Everything is validated on load through the shared `Section` reader, so a bad
value fails with the file, the dotted key, the value and what was expected. Units: SI here; the
YAML keeps the paper's units in its key names (L/min, MPa, deg).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

from hydroarm_control.model.config import LPM, MPA, N_JOINTS, Section, config_dir, read_yaml
from hydroarm_control.model.errors import ConfigError

RunRole = Literal["method", "unsaturated", "ablation"]
# Resolution gains a run may override (an ablation: k = 0 switches off eq 30's flow gradient,
# k_m = 0 eq 34's joint-limit term); passed to flow_optimizer's parameters of the same name.
RUN_PARAMETERS = ("k", "k_m")
ClaimKind = Literal["beats", "within", "equal"]
ClaimGroup = Literal["paper", "optimal"]
ParamValue = bool | int | float | str | list[float] | list[int] | list[str]

QUICK_SUFFIX = "_quick"


@dataclass(frozen=True)
class RunSpec:
    """One run of a protocol: a resolution method under the protocol's (or its own) supply."""

    name: str  # unique in the protocol; the bag directory name
    method: str  # resolution method (registry name)
    q_max: float | None = None  # [m^3/s] overrides the protocol's Q_max (unlimited-pump run)
    role: RunRole = "method"  # "unsaturated": the unlimited-pump run; "ablation": a mechanism off
    beyond_paper: bool = False  # not one of the paper's runs
    parameters: Mapping[str, float] = field(default_factory=dict)  # RUN_PARAMETERS overrides


@dataclass(frozen=True)
class ClaimSpec:
    """One claim with its pass margin, fixed in the protocol file before the run.

    kind "beats": `run` beats `against` on `metric` (better = lower/higher) by at least
      `margin_pct` percent of `against`'s value, or by `margin` in the metric's SI unit;
    kind "within": `run`'s `metric` is at most (better = lower) or at least (higher) `limit`
      (SI; a share as a fraction), e.g. the distance to the reference path;
    kind "equal": |run - against| <= `margin_pct` % of `against`.
    """

    claim: str
    kind: ClaimKind
    run: str
    metric: str
    source: str
    against: str = ""
    better: Literal["lower", "higher"] = "lower"
    margin_pct: float | None = None
    margin: float | None = None  # SI
    limit: float | None = None  # SI
    paper: str = ""  # the paper's own figure for this comparison, for the report
    why: str = ""  # why this margin
    group: ClaimGroup = "paper"


@dataclass(frozen=True)
class RunRef:
    """A run of some protocol (the reference path of position/direction errors)."""

    protocol: str
    run: str


@dataclass(frozen=True)
class Protocol:
    """One Section 4 experiment, in SI."""

    name: str
    title: str
    source: str
    supply_pressure: float  # [Pa]
    q_max: float  # [m^3/s]
    q_f: float  # [m^3/s] eq 20 threshold
    control_period: float  # [s]
    start_joints: tuple[float, ...]  # [rad]
    center: tuple[float, float, float]  # eq 36 circle centre [m]
    radius: float  # [m]
    omega: float  # [rad/s]
    algorithm_start: float  # [s] sim time the target starts moving (eq 36 t = 0)
    algorithm_end: float  # [s]
    sim_end: float  # [s] the plant stops here
    analysis_window: tuple[float, float]  # [s]
    motion_filter: float  # [s] mean filter on velocities and the reference path (Figure 14)
    path_window: tuple[float, float]  # [s] the "stable period" of Figures 11 and 14
    reference: RunRef
    runs: tuple[RunSpec, ...]
    claims: tuple[ClaimSpec, ...] = ()
    quick_overrides: Mapping[str, Any] = field(default_factory=dict, compare=False)
    node_parameters: Mapping[str, Mapping[str, ParamValue]] = field(default_factory=dict,
                                                                     compare=False)
    source_file: str = field(default="", compare=False)
    is_quick: bool = False

    @property
    def base_name(self) -> str:
        """The paper's protocol name (without the quick suffix)."""
        return self.name[: -len(QUICK_SUFFIX)] if self.is_quick else self.name

    def run(self, name: str) -> RunSpec:
        for r in self.runs:
            if r.name == name:
                return r
        raise KeyError(f"protocol {self.name} has no run {name!r}; runs: "
                       f"{', '.join(r.name for r in self.runs)}")

    def run_q_max(self, run: RunSpec) -> float:
        """Q_max of one run [m^3/s]."""
        return run.q_max if run.q_max is not None else self.q_max

    @property
    def algorithm_duration(self) -> float:
        return self.algorithm_end - self.algorithm_start

    def quick(self) -> Protocol:
        """The shortened variant (CI, `--quick`): same settings, the `quick:` times."""
        if self.is_quick:
            return self
        q = self.quick_overrides
        window = q.get("analysis_window", self.analysis_window)
        path_window = q.get("path_window", self.path_window)
        out = replace(
            self,
            name=self.name + QUICK_SUFFIX,
            algorithm_start=float(q.get("algorithm_start", self.algorithm_start)),
            algorithm_end=float(q.get("algorithm_end", self.algorithm_end)),
            sim_end=float(q.get("sim_end", self.sim_end)),
            analysis_window=window,
            path_window=path_window,
            reference=RunRef(self.reference.protocol + QUICK_SUFFIX, self.reference.run),
            is_quick=True,
        )
        _check_times(out, Section({}, "protocol.quick", self.source_file))
        return out


def protocol_dir() -> Path:
    """`config/experiments` next to the shipped hydroarm.yaml."""
    return config_dir() / "experiments"


def shipped_protocol_paths() -> list[Path]:
    """The shipped protocol files, in name order (section_4_2 before section_4_3)."""
    return sorted(protocol_dir().glob("*.yaml"))


def load_protocol(path_or_name: str | os.PathLike[str]) -> Protocol:
    """Load one protocol from a file path, or by name from `config/experiments/<name>.yaml`."""
    p = Path(path_or_name)
    if not p.suffix and not p.exists():
        p = protocol_dir() / f"{p.name}.yaml"
    return parse_protocol(read_yaml(p))


def load_protocols(names: list[str] | None = None, *, quick: bool = False) -> list[Protocol]:
    """The named protocols (default: every shipped one), full or quick, ordered so references
    come first. A protocol whose reference run belongs to a protocol not named brings that one
    along with only the reference run."""
    sources: list[str | Path] = list(names) if names else list(shipped_protocol_paths())
    if not sources:
        raise ConfigError("<file>", str(protocol_dir()), "at least one protocol file")
    protocols = [load_protocol(s) for s in sources]
    # A reference run of a protocol not asked for is made too (only that run).
    present = {p.name for p in protocols}
    for p in list(protocols):
        if p.reference.protocol not in present:
            ref = load_protocol(p.reference.protocol)
            protocols.append(replace(ref, runs=(ref.run(p.reference.run),)))
            present.add(ref.name)
    if quick:
        protocols = [p.quick() for p in protocols]
    return order_for_references(protocols)


def order_for_references(protocols: list[Protocol]) -> list[Protocol]:
    """Protocols ordered so that each one's reference run is made before it is needed."""
    by_name = {p.name: p for p in protocols}
    if len(by_name) != len(protocols):
        raise ConfigError("protocol.name", [p.name for p in protocols], "unique protocol names")
    for p in protocols:
        ref = by_name.get(p.reference.protocol)
        if ref is None:
            raise ConfigError("protocol.reference.protocol", p.reference.protocol,
                              f"one of the protocols being run ({', '.join(by_name)})",
                              p.source_file)
        if all(r.name != p.reference.run for r in ref.runs):
            raise ConfigError("protocol.reference.run", p.reference.run,
                              f"a run of {ref.name} ({', '.join(r.name for r in ref.runs)})",
                              p.source_file)
    # References point at a protocol by name; put referenced protocols first (stable otherwise).
    referenced = {p.reference.protocol for p in protocols if p.reference.protocol != p.name}
    return sorted(protocols, key=lambda p: (p.name not in referenced, p.name))


def parse_protocol(root: Section) -> Protocol:
    version = root.integer("schema_version")
    if version != 1:
        raise root.error("schema_version", version, "1")
    sec = root.section("protocol")
    name = sec.string("name")
    if name.endswith(QUICK_SUFFIX):
        raise sec.error("name", name, f"a name not ending in {QUICK_SUFFIX!r}")
    q_max = sec.number("q_max_lpm", lo=0.0, lo_open=True) * LPM
    q_f = sec.number("q_f_lpm", lo=0.0, lo_open=True) * LPM
    if q_f > q_max:
        raise sec.error("q_f_lpm", q_f / LPM, f"at most q_max_lpm ({q_max / LPM})")
    circle = sec.section("circle")
    center = circle.numbers("center_m", 3)
    ref = sec.section("reference")
    runs = tuple(_parse_run(r) for r in sec.sections("runs"))
    if not runs:
        raise sec.error("runs", [], "at least one run")
    names = [r.name for r in runs]
    if len(set(names)) != len(names):
        raise sec.error("runs", names, "unique run names")
    protocol = Protocol(
        name=name,
        title=sec.string("title"),
        source=sec.string("source"),
        supply_pressure=sec.number("supply_pressure_mpa", lo=0.0, lo_open=True, hi=35.0) * MPA,
        q_max=q_max,
        q_f=q_f,
        control_period=sec.number("control_period_s", lo=1e-4, hi=1.0),
        start_joints=tuple(math.radians(v) for v in sec.numbers("start_joints_deg", N_JOINTS)),
        center=(center[0], center[1], center[2]),
        radius=circle.number("radius_m", lo=0.0, lo_open=True),
        omega=circle.number("omega_rad_s"),
        algorithm_start=sec.number("algorithm_start_s", lo=0.0),
        algorithm_end=sec.number("algorithm_end_s", lo=0.0),
        sim_end=sec.number("sim_end_s", lo=0.0, lo_open=True),
        analysis_window=_window(sec, "analysis_window_s"),
        motion_filter=sec.number("motion_filter_s", lo=0.01, hi=2.0),
        path_window=_window(sec, "path_window_s"),
        reference=RunRef(ref.string("protocol"), ref.string("run")),
        runs=runs,
        claims=tuple(_parse_claim(c, names) for c in sec.sections("claims", None))
        if sec.has("claims") else (),
        quick_overrides=_parse_quick(sec),
        node_parameters=_parse_node_parameters(sec),
        source_file=root.source,
    )
    _check_times(protocol, sec)
    if protocol.reference.protocol == name and protocol.reference.run not in names:
        raise ref.error("run", protocol.reference.run, f"one of {', '.join(names)}")
    return protocol


def _parse_run(row: Section) -> RunSpec:
    name = row.string("name")
    if not name.replace("_", "").isalnum():
        raise row.error("name", name, "letters, digits and underscores (a directory name)")
    q_max = row.number("q_max_lpm", None, lo=0.0, lo_open=True) if row.has("q_max_lpm") else None
    role: RunRole = row.choice("role", ("method", "unsaturated", "ablation"), "method")
    parameters: dict[str, float] = {}
    if row.has("parameters"):
        ps = row.section("parameters")
        for key in ps.data:
            if key not in RUN_PARAMETERS:
                raise ps.error(str(key), ps.data[key], f"one of {', '.join(RUN_PARAMETERS)}")
            parameters[str(key)] = ps.number(str(key))
    return RunSpec(
        name=name,
        method=row.string("method"),
        q_max=None if q_max is None else q_max * LPM,
        role=role,
        beyond_paper=row.boolean("beyond_paper", False),
        parameters=parameters,
    )


# Claim margins in the file carry their unit in the key; the loader converts to SI.
_MARGIN_UNITS = {"margin_deg": math.pi / 180.0, "margin_mm": 1e-3, "margin_lpm": LPM,
                 "margin_mm_s": 1e-3}
_LIMIT_UNITS = {"limit_deg": math.pi / 180.0, "limit_mm": 1e-3, "limit_lpm": LPM,
                "limit_pct": 0.01}


def _parse_claim(row: Section, runs: list[str]) -> ClaimSpec:
    kind: ClaimKind = row.choice("kind", ("beats", "within", "equal"), "beats")
    run = row.string("run")
    against = row.string("against") if row.has("against") else ""
    for key, value in (("run", run), ("against", against)):
        if value and value not in runs:
            raise row.error(key, value, f"a run of this protocol ({', '.join(runs)})")
    if kind in ("beats", "equal") and not against:
        raise row.error("against", "<missing>", f"the run a '{kind}' claim compares with")
    margin_pct = row.number("margin_pct", None, lo=0.0) if row.has("margin_pct") else None
    margin = limit = None
    for key, factor in _MARGIN_UNITS.items():
        if row.has(key):
            margin = row.number(key, lo=0.0) * factor
    for key, factor in _LIMIT_UNITS.items():
        if row.has(key):
            limit = row.number(key) * factor
    if kind == "beats" and (margin_pct is None) == (margin is None):
        raise row.error("margin_pct", margin_pct,
                        "exactly one margin (margin_pct or margin_<unit>)")
    if kind == "equal" and margin_pct is None:
        raise row.error("margin_pct", "<missing>", "a tolerance in percent")
    if kind == "within" and limit is None:
        raise row.error("limit_mm", "<missing>", "a limit (limit_<unit>)")
    # Lazily: the metric registry brings in the bag analysis and the arm model.
    from hydroarm_control.experiments.checks import CLAIM_METRICS

    if row.string("metric") not in CLAIM_METRICS:
        raise row.error("metric", row.string("metric"),
                        f"a registered run metric ({', '.join(sorted(CLAIM_METRICS))})")
    return ClaimSpec(
        claim=row.string("claim"), kind=kind, run=run,
        metric=row.string("metric"), source=row.string("source"), against=against,
        better=row.choice("better", ("lower", "higher"), "lower"),
        margin_pct=margin_pct, margin=margin, limit=limit,
        paper=row.string("paper") if row.has("paper") else "",
        why=row.string("why") if row.has("why") else "",
        group=row.choice("group", ("paper", "optimal"), "paper"),
    )


def _window(sec: Section, key: str) -> tuple[float, float]:
    lo, hi = sec.numbers(key, 2, lo=0.0)
    if not lo < hi:
        raise sec.error(key, [lo, hi], "[start, end] with start < end")
    return (lo, hi)


def _parse_quick(sec: Section) -> dict[str, Any]:
    if not sec.has("quick"):
        return {}
    q = sec.section("quick")
    out: dict[str, object] = {}
    for key in ("algorithm_start_s", "algorithm_end_s", "sim_end_s"):
        if q.has(key):
            out[key[:-2]] = q.number(key, lo=0.0)
    for key in ("analysis_window_s", "path_window_s"):
        if q.has(key):
            out[key[:-2]] = _window(q, key)
    allowed = ("algorithm_start_s", "algorithm_end_s", "sim_end_s", "analysis_window_s",
               "path_window_s")
    unknown = sorted(set(q.data) - set(allowed))
    if unknown:
        raise q.error(unknown[0], q.data[unknown[0]], f"one of {', '.join(allowed)}")
    return out


def _parse_node_parameters(sec: Section) -> dict[str, dict[str, ParamValue]]:
    """Optional `node_parameters: {node: {param: value}}`, passed verbatim to that node."""
    if not sec.has("node_parameters"):
        return {}
    nodes = sec.section("node_parameters")
    out: dict[str, dict[str, ParamValue]] = {}
    for node in nodes.data:
        params = nodes.section(str(node))
        for key, value in params.data.items():
            if not isinstance(value, (bool, int, float, str, list)):
                raise params.error(str(key), value, "a scalar or a list of scalars")
        out[str(node)] = dict(params.data)
    return out


def _check_times(p: Protocol, sec: Section) -> None:
    if not p.algorithm_start < p.algorithm_end:
        raise sec.error("algorithm_end_s", p.algorithm_end,
                        f"a time after algorithm_start_s ({p.algorithm_start})")
    if p.sim_end < p.algorithm_end:
        raise sec.error("sim_end_s", p.sim_end, f"at least algorithm_end_s ({p.algorithm_end})")
    for key, (lo, hi) in (("analysis_window_s", p.analysis_window),
                          ("path_window_s", p.path_window)):
        if lo < p.algorithm_start or hi > p.sim_end:
            raise sec.error(key, [lo, hi], f"a window inside [{p.algorithm_start}, {p.sim_end}]")
