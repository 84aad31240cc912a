"""The metric registry: every figure of a run defined once, in SI, with how it is shown.

    from hydroarm_control.bags.analysis import METRICS
    m = METRICS["mean_system_flow"]          # Metric: SI key, unit m^3/s, shown in L/min
    m.display.from_si(2.5e-4)                # 15.0 (L/min)
    METRICS.by_display_key("avg_system_flow_lpm") is m

A `Metric` is a key (the SI name, as `RunMetrics` fields are named), a function over a decoded
run (a context that holds the run, its window and options), the SI unit, the display unit, and
the key it has in display units (`display_key`, the names `hydroarm-bag analyse --json` prints,
which carry their unit as the house names non-SI values: `avg_system_flow_lpm`).
A `Registry` is an immutable ordered set of metrics; `extend` returns a new one, so the
experiments add their figures to the bag analysis' without any module-level mutation.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from hydroarm_base.units import LPM
from hydroarm_control.bags.errors import BagError, MetricDefinitionError

C = TypeVar("C")  # the context a metric's function reads (the decoded run and its options)


class UnknownMetricError(BagError, KeyError):
    """A metric key that no registry entry has (neither as SI key nor as display key)."""

    def __str__(self) -> str:  # KeyError would print the message quoted
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True)
class Unit:
    """A unit a value is shown in: shown = si * scale / size.

    `size` is one display unit in SI where that is how the unit is defined (L/min = LPM m^3/s,
    kJ = 1e3 J); `scale` is display units per SI unit where that number is exact (1e3 mm per m,
    180/pi deg per rad). Keeping the one that defines the unit makes the conversion the same
    floating-point operation everywhere (x / LPM, x * 1e3), so figures do not drift by an ulp
    between the CLI, the report and the tests.
    """

    symbol: str
    size: float = 1.0
    scale: float = 1.0

    def from_si(self, value: float) -> float:
        return value * self.scale / self.size

    def to_si(self, value: float) -> float:
        return value * self.size / self.scale


# SI units (shown as themselves) and the display units of the reports.
SECOND = Unit("s")
WATT = Unit("W")
COUNT = Unit("")
FRACTION = Unit("")  # a dimensionless share in SI (0.5), shown in %
FLOW_SI = Unit("m^3/s")
L_PER_MIN = Unit("L/min", size=LPM)
KILOJOULE = Unit("kJ", size=1e3)
MILLILITRE = Unit("mL", scale=1e6)
MILLIMETRE = Unit("mm", scale=1e3)
MM_PER_S = Unit("mm/s", scale=1e3)
MILLISECOND = Unit("ms", scale=1e3)
DEGREE = Unit("deg", scale=180.0 / math.pi)  # math.degrees / np.degrees multiply by this
DEG_PER_S = Unit("deg/s", scale=180.0 / math.pi)
PERCENT = Unit("%", scale=100.0)


@dataclass(frozen=True)
class Metric(Generic[C]):
    """One figure of a run: SI key, function, SI unit, display unit and presentation.

    `compute` is None for figures derived across runs (the report's power change, the claims'
    shares): they are registered for their units and labels, and computed where both runs are.
    """

    key: str  # SI name, e.g. "mean_system_flow" (a `RunMetrics` field where there is one)
    label: str  # as `hydroarm-bag analyse`/`compare` print it
    unit: str  # SI unit symbol, e.g. "m^3/s" ("" for counts and fractions)
    display: Unit  # how it is shown, e.g. L/min
    compute: Callable[[C], float | None] | None = field(default=None, compare=False)
    digits: int = 2  # decimals shown
    display_key: str = ""  # the key in display units (hydroarm-bag analyse --json)
    relative: bool = True  # a % difference between runs means something (not for shares)
    report_label: str = ""  # the report's longer name, if it differs from `label`
    kind: str = ""  # the family of causes the report groups magnitude differences by

    def __post_init__(self) -> None:
        if not self.key.isidentifier():
            raise MetricDefinitionError(f"metric key {self.key!r} must be an identifier")
        if self.digits < 0:
            raise MetricDefinitionError(
                f"metric {self.key}: digits must be >= 0, got {self.digits}")

    @property
    def title(self) -> str:
        """The name the report uses."""
        return self.report_label or self.label

    def shown(self, si: float | None) -> float | None:
        """The SI value in the display unit (None and NaN pass through)."""
        return None if si is None else self.display.from_si(si)

    def format(self, si: float | None) -> str:
        """The SI value as shown: display unit, `digits` decimals, "n/a" when unmeasured."""
        v = self.shown(si)
        return "n/a" if v is None or not math.isfinite(v) else f"{v:.{self.digits}f}"


@dataclass(frozen=True)
class Registry(Generic[C]):
    """An ordered, immutable set of metrics, looked up by SI key or by display key."""

    metrics: tuple[Metric[C], ...]
    _by_key: Mapping[str, Metric[C]] = field(init=False, repr=False, compare=False)
    _by_display: Mapping[str, Metric[C]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        by_key: dict[str, Metric[C]] = {}
        by_display: dict[str, Metric[C]] = {}
        for m in self.metrics:
            for k in {m.key, m.display_key} - {""}:  # one name space: SI and display keys
                if k in by_key or k in by_display:
                    raise MetricDefinitionError(f"metric key {k!r} is registered twice")
            by_key[m.key] = m
            if m.display_key:
                by_display[m.display_key] = m
        object.__setattr__(self, "_by_key", by_key)
        object.__setattr__(self, "_by_display", by_display)

    def __iter__(self) -> Iterator[Metric[C]]:
        return iter(self.metrics)

    def __len__(self) -> int:
        return len(self.metrics)

    def __contains__(self, key: object) -> bool:
        return key in self._by_key or key in self._by_display

    def __getitem__(self, key: str) -> Metric[C]:
        """The metric with SI key (or display key) `key`; `UnknownMetricError` otherwise."""
        m = self._by_key.get(key) or self._by_display.get(key)
        if m is None:
            raise UnknownMetricError(f"unknown metric {key!r}; known: "
                                     f"{', '.join(self._by_key)}")
        return m

    def by_display_key(self, key: str) -> Metric[C]:
        m = self._by_display.get(key)
        if m is None:
            raise UnknownMetricError(f"unknown display key {key!r}; known: "
                                     f"{', '.join(self._by_display)}")
        return m

    def keys(self) -> tuple[str, ...]:
        return tuple(self._by_key)

    def extend(self, metrics: Iterable[Metric[Any]]) -> Registry[Any]:
        """A new registry with `metrics` after these (same keys are an error)."""
        return Registry((*self.metrics, *metrics))

    def evaluate(self, context: C, keys: Iterable[str] | None = None
                 ) -> dict[str, float | None]:
        """SI values of the computable metrics (or of `keys`) over one context, in order."""
        chosen = self.metrics if keys is None else tuple(self[k] for k in keys)
        return {m.key: m.compute(context) for m in chosen if m.compute is not None}


__all__ = ["COUNT", "DEGREE", "DEG_PER_S", "FLOW_SI", "FRACTION", "KILOJOULE", "L_PER_MIN",
           "MILLILITRE", "MILLIMETRE", "MILLISECOND", "MM_PER_S", "PERCENT", "SECOND", "WATT",
           "Metric", "Registry", "Unit", "UnknownMetricError"]
