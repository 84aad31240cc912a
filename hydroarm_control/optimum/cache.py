"""Solved whole-task optima on disk, keyed by the hash of everything a solve reads.

A whole-task solve takes seconds to a minute; the report's job solves the same problems again
whenever the runs are the same (deterministic kinematic runs, re-analysed bags). `OptimumCache`
stores the figures of a solve (a few floats, JSON) under `root/<key>.json`, the key a SHA-256
of the path, the start trajectory, the arm's limits and areas, the settings and the objective,
so a changed input never hits an old entry. `root=None` caches nothing.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hydroarm_control.optimum.problem import OptimumSettings, TaskPath
from hydroarm_control.optimum.symbolic import FlowKinematics


@dataclass(frozen=True)
class OptimumCache:
    """Solved optima under `root` (None: no cache)."""

    root: Path | None

    def key(self, what: str, path: TaskPath, settings: OptimumSettings, kin: FlowKinematics,
            extra: float = 0.0) -> str:
        return self.key_of(what, (path.positions, path.q_guess, kin.lower, kin.upper,
                                  kin.velocity_limits, kin.area_extend, kin.area_retract),
                           (path.dt, settings, extra))

    @staticmethod
    def key_of(what: str, arrays: Iterable[object], scalars: object) -> str:
        """A key from arrays (their float64 bytes) and anything with a stable repr."""
        h = hashlib.sha256(what.encode())
        for a in arrays:
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        h.update(repr(scalars).encode())
        return h.hexdigest()[:24]

    def load(self, key: str) -> dict[str, Any] | None:
        if self.root is None:
            return None
        try:
            return dict(json.loads((self.root / f"{key}.json").read_text(encoding="utf-8")))
        except (OSError, ValueError):
            return None

    def store(self, key: str, value: Mapping[str, Any]) -> None:
        if self.root is None:
            return
        self.root.mkdir(parents=True, exist_ok=True)
        (self.root / f"{key}.json").write_text(json.dumps(dict(value)), encoding="utf-8")

    def solved(self, key: str, solve: Callable[[], Mapping[str, Any]]
               ) -> tuple[dict[str, Any], float]:
        """The cached figures of `key`, or `solve()`'s, stored; with the wall time the solve
        took [s] (0 for a hit)."""
        hit = self.load(key)
        if hit is not None:
            return hit, 0.0
        t0 = time.monotonic()
        value = dict(solve())
        seconds = time.monotonic() - t0
        self.store(key, value)
        return value, seconds
