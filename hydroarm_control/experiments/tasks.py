"""Target paths for the held-out task suite (`hydroarm-experiments --suite heldout`).

Every path is a small frozen object with `point(t) -> (3,) [m]`, t the algorithm time [s] from
the start of the target (the same interface as the paper's eq 36 `CircleTarget`, so the target
generator core and the kinematic loop take any of them). The eq 37 planner turns the point into
the endpoint velocity command exactly as on the circle.

    circle       eq 36 generalised: centre, radius, angular speed, and the plane spanned by two
                 unit axes u, v: c + R (cos(w t) u + sin(w t) v)
    lissajous    a figure-eight: c + a sin(w t) u + b sin(2 w t) v
    polygon      the corners of a closed polygon visited at a constant speed (a path with corners)
    waypoints    point-to-point moves: each point held for `dwell` seconds (steps in the target)

Tasks (`HeldOutTask`) are read from `config/experiments/suites/heldout.yaml` by `load_suite`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from hydroarm_base.errors import InvalidArgument
from hydroarm_base.typing import FloatArray
from hydroarm_control.model.config import LPM, Section, config_dir, read_yaml
from hydroarm_control.model.errors import ConfigError


class TargetPath(Protocol):
    """Anything with `point(t)` [m] at algorithm time t [s]."""

    def point(self, t: float) -> FloatArray: ...


def _unit(v: tuple[float, float, float], what: str) -> FloatArray:
    a = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(a))
    if not n > 0.0:
        raise InvalidArgument(f"{what} must be a non-zero vector, got {v}")
    return a / n


@dataclass(frozen=True)
class CirclePath:
    """c + R (cos(w t) u + sin(w t) v); u = (0,1,0), v = (0,0,1) is the paper's eq 36."""

    center: tuple[float, float, float]
    radius: float
    omega: float
    u: tuple[float, float, float] = (0.0, 1.0, 0.0)
    v: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def point(self, t: float) -> FloatArray:
        c = np.asarray(self.center, dtype=np.float64)
        a = self.omega * t
        return c + self.radius * (math.cos(a) * _unit(self.u, "u")
                                  + math.sin(a) * _unit(self.v, "v"))


@dataclass(frozen=True)
class LissajousPath:
    """A figure-eight: c + a sin(w t) u + b sin(2 w t) v (one eight per 2 pi / w)."""

    center: tuple[float, float, float]
    a: float
    b: float
    omega: float
    u: tuple[float, float, float] = (0.0, 1.0, 0.0)
    v: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def point(self, t: float) -> FloatArray:
        c = np.asarray(self.center, dtype=np.float64)
        w = self.omega * t
        return c + self.a * math.sin(w) * _unit(self.u, "u") \
            + self.b * math.sin(2.0 * w) * _unit(self.v, "v")


@dataclass(frozen=True)
class PolygonPath:
    """The closed polygon through `corners`, travelled at `speed` [m/s], first corner at t = 0."""

    corners: tuple[tuple[float, float, float], ...]
    speed: float

    def point(self, t: float) -> FloatArray:
        pts = np.asarray(self.corners + (self.corners[0],), dtype=np.float64)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = (self.speed * max(t, 0.0)) % float(seg.sum())
        for i, length in enumerate(seg):
            if s <= length or i == len(seg) - 1:
                return pts[i] + (pts[i + 1] - pts[i]) * (min(s, length) / length)
            s -= length
        return pts[0]  # pragma: no cover (the loop always returns)


@dataclass(frozen=True)
class WaypointPath:
    """Point-to-point moves: points[i] from t = i dwell, cycling; the eq 37 field makes each
    step a fast move (speed k_v times the jump, up to the planner's speed cap)."""

    points: tuple[tuple[float, float, float], ...]
    dwell: float

    def point(self, t: float) -> FloatArray:
        i = int(max(t, 0.0) // self.dwell) % len(self.points)
        return np.asarray(self.points[i], dtype=np.float64)


@dataclass(frozen=True)
class HeldOutTask:
    """One task of the suite: a path, a start pose, how long, and the two supplies it runs at."""

    name: str
    description: str
    path: TargetPath
    start_joints: tuple[float, ...]  # [rad]
    duration: float  # algorithm time [s]
    settle: float  # [s] metrics start this long after the target starts (eq 37 lag)

    def window(self) -> tuple[float, float]:
        """The analysis window [s] in algorithm time."""
        return (self.settle, self.duration)


@dataclass(frozen=True)
class Suite:
    """The held-out tasks and the two supplies they run at (no saturation; as severe a
    saturation as the paper's Section 4.3 on its circle)."""

    tasks: tuple[HeldOutTask, ...]
    free_q_max: float  # [m^3/s] a pump no task saturates (reference path, v_unsaturated)
    free_q_f: float
    saturated_share_of_peak: float  # Q_max = this x the unsaturated pseudo-inverse's peak
    saturated_q_f_share: float  # Q_f = this x Q_max
    target_start: float = 1.0  # [s] sim time the targets start moving
    source_file: str = ""

    def task(self, name: str) -> HeldOutTask:
        for t in self.tasks:
            if t.name == name:
                return t
        names = ", ".join(t.name for t in self.tasks)
        raise KeyError(f"no held-out task {name!r}; tasks: {names}")


def _vec3(sec: Section, key: str, default: tuple[float, float, float] | None = None
          ) -> tuple[float, float, float]:
    if default is not None and not sec.has(key):
        return default
    x, y, z = sec.numbers(key, 3)
    return (float(x), float(y), float(z))


def _path(sec: Section) -> TargetPath:
    kind = sec.string("kind", choices=("circle", "lissajous", "polygon", "waypoints"))
    if kind == "circle":
        return CirclePath(_vec3(sec, "center_m"), sec.number("radius_m", lo=0.0, lo_open=True),
                          sec.number("omega_rad_s"), _vec3(sec, "u", (0.0, 1.0, 0.0)),
                          _vec3(sec, "v", (0.0, 0.0, 1.0)))
    if kind == "lissajous":
        return LissajousPath(_vec3(sec, "center_m"), sec.number("a_m", lo=0.0, lo_open=True),
                             sec.number("b_m", lo=0.0, lo_open=True), sec.number("omega_rad_s"),
                             _vec3(sec, "u", (0.0, 1.0, 0.0)), _vec3(sec, "v", (0.0, 0.0, 1.0)))
    rows = sec.sequence("points_m")
    if len(rows) < 2:
        raise sec.error("points_m", rows, "at least two points")
    pts: list[tuple[float, float, float]] = []
    for i, r in enumerate(rows):
        if not (isinstance(r, list) and len(r) == 3
                and all(isinstance(x, (int, float)) and math.isfinite(x) for x in r)):
            raise sec.error(f"points_m[{i}]", r, "[x, y, z] in metres")
        pts.append((float(r[0]), float(r[1]), float(r[2])))
    if kind == "polygon":
        return PolygonPath(tuple(pts), sec.number("speed_m_s", lo=0.0, lo_open=True))
    return WaypointPath(tuple(pts), sec.number("dwell_s", lo=0.0, lo_open=True))


def parse_suite(root: Section) -> Suite:
    if root.integer("schema_version") != 1:
        raise root.error("schema_version", root.raw("schema_version"), "1")
    sec = root.section("suite")
    tasks = []
    for row in sec.sections("tasks"):
        start = tuple(math.radians(v) for v in row.numbers("start_joints_deg", 7))
        duration = row.number("duration_s", lo=0.0, lo_open=True)
        settle = row.number("settle_s", lo=0.0)
        if not settle < duration:
            raise row.error("settle_s", settle, f"less than duration_s ({duration})")
        tasks.append(HeldOutTask(row.string("name"), row.string("description"),
                                 _path(row.section("path")), start, duration, settle))
    names = [t.name for t in tasks]
    if len(tasks) < 1 or len(set(names)) != len(names):
        raise sec.error("tasks", names, "at least one task, unique names")
    return Suite(
        tasks=tuple(tasks),
        free_q_max=sec.number("free_q_max_lpm", lo=0.0, lo_open=True) * LPM,
        free_q_f=sec.number("free_q_f_lpm", lo=0.0, lo_open=True) * LPM,
        saturated_share_of_peak=sec.number("saturated_share_of_peak", lo=0.0, lo_open=True,
                                           hi=1.0),
        saturated_q_f_share=sec.number("saturated_q_f_share", lo=0.0, lo_open=True, hi=1.0),
        target_start=sec.number("target_start_s", 1.0, lo=0.0),
        source_file=root.source,
    )


def load_suite(path: str | os.PathLike[str] | None = None) -> Suite:
    """`config/experiments/suites/heldout.yaml` (or `path`), validated."""
    p = Path(path) if path is not None else \
        config_dir() / "experiments" / "suites" / "heldout.yaml"
    if not p.exists():
        raise ConfigError("<file>", str(p), "a held-out suite file")
    return parse_suite(read_yaml(p))
