"""The `hydroarm-bag compare` table of a protocol, with the paper's figures in a `paper` column
and the Figure 13 (mean-filtered) endpoint speed added after the path-length one."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

from hydroarm_control.bags import metrics as bm
from hydroarm_control.bags.analysis import Analysis
from hydroarm_control.bags.compare import ComparisonTable, Row, table_from_analyses
from hydroarm_control.experiments.checks import speed_won_back, unsaturated_run
from hydroarm_control.experiments.metrics import EXPERIMENT_METRICS, RunMetrics
from hydroarm_control.experiments.protocol import Protocol
from hydroarm_control.experiments.reference import figures_for

# Paper figures without a row of their own, shown in the row of the metric they compare with.
SHOWN_IN_ROW: Mapping[str, str] = {
    "mean_power_change": "mean_power",  # the change, beside the powers
    "unsaturated_peak_flow": "peak_demand_before",  # the demand the cap cut
}


def paper_cells(protocol: str) -> dict[str, str]:
    """The compare table's `paper` column: display key of a row -> the paper's figures (the
    figures of metrics with a row in the table, i.e. with a display key)."""
    cells: dict[str, list[str]] = {}
    for f in figures_for(protocol):
        key = EXPERIMENT_METRICS[SHOWN_IN_ROW.get(f.metric, f.metric)].display_key
        if not key:
            continue
        text = f"{f.run} {f.value:g}" + (" (change)" if f.metric == "mean_power_change" else "")
        cells.setdefault(key, []).append(text)
    return {k: "; ".join(v) for k, v in cells.items()}



def compare_table(protocol: Protocol, metrics: Mapping[str, RunMetrics],
                  analyses: Mapping[str, Analysis]) -> ComparisonTable:
    """Every run of the protocol side by side, % against its pseudo-inverse run, with issue 7's
    speed won back when the protocol has anti_saturation and unlimited-pump runs."""
    names = list(analyses)
    baseline: int | str = "pseudo_inverse" if "pseudo_inverse" in names else 0
    won: list[float | None] | None = None
    aso = metrics.get("anti_saturation")
    unl = unsaturated_run(metrics)
    if aso is not None and unl is not None:
        won = []
        for n in names:
            w = speed_won_back(metrics[n], aso, unl)
            won.append(None if not math.isfinite(w) else 100.0 * w)
    table = table_from_analyses([analyses[n] for n in names], baseline=baseline,
                                speed_won_back=won)
    table = with_filtered_speed(table, protocol)
    return table.with_column("paper", paper_cells(protocol.name))


def compare_table_text(protocol: Protocol, metrics: Mapping[str, RunMetrics],
                       analyses: Mapping[str, Analysis]) -> str:
    """`compare_table(...)` as `hydroarm-bag compare` prints it."""
    return compare_table(protocol, metrics, analyses).to_text()


def with_filtered_speed(table: ComparisonTable, protocol: Protocol) -> ComparisonTable:
    """The table with the Figure 13 (mean-filtered) endpoint speed after the path-length one."""
    spec = replace(EXPERIMENT_METRICS["mean_endpoint_speed"],
                   label=f"average endpoint speed, {protocol.motion_filter:g} s mean filter")
    values = tuple(spec.shown(a[spec.key]) for a in table.analyses)
    b = table.baseline
    row = Row(spec, values, tuple(None if i == b else bm.percent_change(x, values[b])
                                  for i, x in enumerate(values)))
    rows = list(table.rows)
    at = next((i + 1 for i, r in enumerate(rows) if r.spec.key == "path_speed"),
              len(rows))
    rows.insert(at, row)
    return replace(table, rows=tuple(rows))
