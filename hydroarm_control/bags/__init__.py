"""Recorded runs: crash-tolerant rosbag2/MCAP writing, reading, the paper's metrics, plots.

    from hydroarm_control.bags import Bag, analyse, compare
    print(analyse("bags/reference/sat_asfo", reference="bags/reference/nosat_pinv",
                  window="10:40").format())

The command line is `hydroarm-bag` (`hydroarm_control.bags.cli`); the recorder node is
`hydroarm_control.nodes.bag_recorder`. See docs/bags.md.
"""

from hydroarm_control.bags.analysis import (
    METRICS,
    Analysis,
    RunContext,
    RunData,
    Window,
    analyse,
    analyse_many,
    analysis_of,
    load_run,
    lower_bound_average,
    mean_flow_lower_bound,
    path_errors,
    run_context,
)
from hydroarm_control.bags.compare import ComparisonTable, compare, table_from_analyses
from hydroarm_control.bags.errors import (
    BagError,
    BagNotFoundError,
    BagWriteError,
    MissingTopicError,
    TruncatedBagError,
)
from hydroarm_control.bags.reader import Bag, DiagnosticSeries, JointSeries
from hydroarm_control.bags.recover import RecoverReport, recover
from hydroarm_control.bags.registry import Metric, Registry, Unit, UnknownMetricError
from hydroarm_control.bags.writer import BagWriter

__all__ = [
    "METRICS", "Analysis", "Bag", "BagError", "BagNotFoundError", "BagWriteError", "BagWriter",
    "ComparisonTable", "DiagnosticSeries", "JointSeries", "Metric", "MissingTopicError",
    "RecoverReport", "Registry", "RunContext", "RunData", "TruncatedBagError", "Unit",
    "UnknownMetricError", "Window", "analyse", "analyse_many", "analysis_of", "compare",
    "load_run", "lower_bound_average", "mean_flow_lower_bound", "path_errors", "recover",
    "run_context", "table_from_analyses",
]
