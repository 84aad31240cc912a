"""Methods side by side: one table, percentage differences the way the paper reports them.

    table = compare(["bags/nosat_pinv", "bags/nosat_fo"], reference="bags/nosat_pinv",
                    window="10:40")
    print(table.to_text())
    table.with_column("paper", {"avg_system_flow_lpm": "-9.85 %"})   # the experiments report

Percentages are relative to the baseline run (the first one unless `baseline` names another):
(value - baseline) / |baseline| * 100, so "-9.85 % average system flow" reads as in the abstract.
With `unsaturated` (the same protocol with an unlimited pump) the table adds issue 7's share of
the speed lost to saturation that each method wins back, relative to the anti_saturation run.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from hydroarm_control.bags import metrics as m
from hydroarm_control.bags.analysis import (
    METRIC_SPECS,
    METRICS,
    Analysis,
    Window,
    analyse_many,
    format_value,
    load_run,
)
from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.reader import ProgressFn
from hydroarm_control.bags.registry import Metric, UnknownMetricError
from hydroarm_control.model.arm import ArmModel

SPEED_WON_BACK = METRICS["speed_won_back"]  # across runs: `compare(unsaturated=...)` adds it


@dataclass(frozen=True)
class Row:
    spec: Metric[Any]
    values: tuple[float | None, ...]  # one per run, in the metric's display unit
    percent: tuple[float | None, ...]  # vs the baseline run (None for the baseline itself)
    extra: Mapping[str, str] = field(default_factory=dict)  # added columns, e.g. the paper's


@dataclass(frozen=True)
class ComparisonTable:
    """Rows of metrics, one value column per run plus % vs the baseline; extra text columns."""

    runs: tuple[str, ...]  # run names (bag directory names)
    methods: tuple[str, ...]
    baseline: int
    window: Window
    rows: tuple[Row, ...]
    extra_columns: tuple[str, ...] = ()
    analyses: tuple[Analysis, ...] = ()

    def row(self, key: str) -> Row:
        """The row of a metric, by SI key or display key (`avg_system_flow_lpm`)."""
        for r in self.rows:
            if key in (r.spec.key, r.spec.display_key):
                return r
        names = ", ".join(r.spec.display_key or r.spec.key for r in self.rows)
        raise UnknownMetricError(f"no row {key!r} in this table; rows: {names}")

    def value(self, key: str, run: int | str) -> float | None:
        return self.row(key).values[self._index(run)]

    def percent(self, key: str, run: int | str) -> float | None:
        return self.row(key).percent[self._index(run)]

    def _index(self, run: int | str) -> int:
        if isinstance(run, int):
            return run
        for names in (self.runs, self.methods):
            if run in names:
                return names.index(run)
        raise KeyError(run)

    def with_column(self, name: str, cells: Mapping[str, str]) -> ComparisonTable:
        """A copy with one more text column (display or SI key -> text), e.g. the paper's
        figures."""
        rows = tuple(replace(r, extra={**r.extra, name: cells.get(r.spec.display_key,
                                                                  cells.get(r.spec.key, ""))})
                     for r in self.rows)
        return replace(self, rows=rows, extra_columns=self.extra_columns + (name,))

    def headers(self) -> list[str]:
        cols = ["metric"]
        for i, (run, method) in enumerate(zip(self.runs, self.methods, strict=True)):
            cols.append(f"{method} ({run})" if method != run else run)
            if i != self.baseline:
                cols.append(f"vs {self.methods[self.baseline]}")
        return cols + list(self.extra_columns)

    def cells(self) -> list[list[str]]:
        out = []
        for r in self.rows:
            unit = r.spec.display.symbol
            label = f"{r.spec.label} [{unit}]" if unit else r.spec.label
            line = [label]
            for i, value in enumerate(r.values):
                line.append(format_value(value, r.spec.digits))
                if i != self.baseline:
                    p = r.percent[i]
                    line.append("" if p is None else f"{p:+.2f} %")
            line.extend(r.extra.get(c, "") for c in self.extra_columns)
            out.append(line)
        return out

    def to_text(self) -> str:
        """A plain aligned table (what `hydroarm-bag compare` prints)."""
        rows = [self.headers()] + self.cells()
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        fmt = lambda r: "  ".join(c.ljust(w) if i == 0 else c.rjust(w)  # noqa: E731
                                   for i, (c, w) in enumerate(zip(r, widths, strict=True)))
        base = self.baseline
        lines = [f"window {self.window}; % vs {self.methods[base]} ({self.runs[base]})",
                 fmt(rows[0]), "  ".join("-" * w for w in widths)]
        lines += [fmt(r) for r in rows[1:]]
        return "\n".join(lines)

    def to_markdown(self) -> str:
        rows = [self.headers()] + self.cells()
        lines = ["| " + " | ".join(rows[0]) + " |",
                 "|" + "|".join("---" if i == 0 else "---:" for i in range(len(rows[0]))) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows[1:]]
        return "\n".join(lines)


def table_from_analyses(analyses: Sequence[Analysis], *, baseline: int | str = 0,
                        speed_won_back: Sequence[float | None] | None = None,
                        keep_empty: bool = False) -> ComparisonTable:
    """Build the table from existing analyses (no bag reading)."""
    if not analyses:
        raise BagError("compare needs at least one bag")
    runs = tuple(a.name for a in analyses)
    methods = tuple(a.method for a in analyses)
    if isinstance(baseline, str):
        if baseline in runs:
            b = runs.index(baseline)
        elif baseline in methods:
            b = methods.index(baseline)
        else:
            raise BagError(f"baseline {baseline!r} is none of the runs ({', '.join(runs)}) "
                           f"or methods ({', '.join(methods)})")
    else:
        b = baseline
        if not 0 <= b < len(analyses):
            raise BagError(f"baseline index {b} out of range (0..{len(analyses) - 1})")
    rows = []
    specs = [mt for mt in METRICS if mt.compute is not None]
    specs += [SPEED_WON_BACK] if speed_won_back is not None else []
    for spec in specs:
        if spec is SPEED_WON_BACK:
            values = tuple(speed_won_back or ())
        else:
            values = tuple(spec.shown(a[spec.key]) for a in analyses)
        if not keep_empty and all(x is None for x in values):
            continue
        # No percentage against a baseline that shows as zero (a run against itself as the
        # reference): it would only amplify round-off.
        base = values[b]
        zero_base = base is None or round(abs(base), spec.digits) == 0.0
        pct = tuple(None if i == b or not spec.relative or zero_base
                    else m.percent_change(x, base) for i, x in enumerate(values))
        rows.append(Row(spec, values, pct))
    return ComparisonTable(runs, methods, b, analyses[0].window, tuple(rows),
                           analyses=tuple(analyses))


def compare(bags: Sequence[str | os.PathLike[str]], *, reference: str | os.PathLike[str]
            | None = None, window: str | Window | None = None, baseline: int | str = 0,
            unsaturated: str | os.PathLike[str] | None = None, model: ArmModel | None = None,
            lower_bound: bool = True, optimum: bool = False,
            progress: ProgressFn | None = None) -> ComparisonTable:
    """Analyse `bags` (against `reference`) and tabulate them; see the module docstring."""
    model = model or ArmModel.from_config()
    analyses = analyse_many(list(bags), reference=reference, window=window, model=model,
                            lower_bound=lower_bound, optimum=optimum, progress=progress)
    won_back = None
    if unsaturated is not None:
        win = analyses[0].window
        unsat = analyse_many([unsaturated], window=win, model=model, lower_bound=False)[0]
        v_unsat = unsat["avg_endpoint_speed_mm_s"]
        as_runs = [a for a in analyses if a.method == "anti_saturation"]
        v_as = as_runs[0]["avg_endpoint_speed_mm_s"] if as_runs else None
        if v_as is None:
            raise BagError("speed won back needs an anti_saturation run among the bags")
        won_back = [m.speed_won_back(a["avg_endpoint_speed_mm_s"], v_as, v_unsat)
                    for a in analyses]
    return table_from_analyses(analyses, baseline=baseline, speed_won_back=won_back)


__all__ = ["ComparisonTable", "Row", "compare", "table_from_analyses", "METRIC_SPECS",
           "load_run"]
