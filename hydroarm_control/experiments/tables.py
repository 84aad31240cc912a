"""The `hydroarm-bag compare` table of a protocol, with the paper's figures in a `paper` column
and the Figure 13 (mean-filtered) endpoint speed added after the path-length one."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

from hydroarm_control.bags import metrics as bm
from hydroarm_control.bags.analysis import Analysis, MetricSpec
from hydroarm_control.bags.compare import ComparisonTable, Row, table_from_analyses
from hydroarm_control.experiments.analysis import FILTERED_SPEED_KEY
from hydroarm_control.experiments.checks import speed_won_back, unsaturated_run
from hydroarm_control.experiments.metrics import RunMetrics
from hydroarm_control.experiments.protocol import Protocol
from hydroarm_control.experiments.reference import figures_for

# The paper's figures shown in the compare table: our metric key -> `hydroarm-bag` metric key.
COMPARE_KEYS: Mapping[str, str] = {
    "mean_system_flow": "avg_system_flow_lpm",
    "mean_theoretical_flow": "avg_theoretical_joint_flow_lpm",
    "energy": "energy_kj",
    "mean_power_change": "avg_power_w",
    "mean_endpoint_speed": "avg_filtered_speed_mm_s",
    "max_position_error": "max_position_error_mm",
    "mean_position_error": "avg_position_error_mm",
    "max_direction_error": "max_direction_error_deg",
    "unsaturated_peak_flow": "peak_unsaturated_demand_lpm",
    "mean_compute_time": "compute_time_mean_ms",
}


def paper_cells(protocol: str) -> dict[str, str]:
    """The compare table's `paper` column: hydroarm-bag metric key -> the paper's figures."""
    cells: dict[str, list[str]] = {}
    for f in figures_for(protocol):
        key = COMPARE_KEYS.get(f.metric)
        if key is None:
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
    spec = MetricSpec(FILTERED_SPEED_KEY,
                      f"average endpoint speed, {protocol.motion_filter:g} s mean filter",
                      "mm/s", 2)
    values = tuple(a[FILTERED_SPEED_KEY] for a in table.analyses)
    b = table.baseline
    row = Row(spec, values, tuple(None if i == b else bm.percent_change(x, values[b])
                                  for i, x in enumerate(values)))
    rows = list(table.rows)
    at = next((i + 1 for i, r in enumerate(rows) if r.spec.key == "avg_endpoint_speed_mm_s"),
              len(rows))
    rows.insert(at, row)
    return replace(table, rows=tuple(rows))
