"""The paper's Section 4 experiments end to end (`hydroarm-experiments`, docs/experiments.md).

    protocol.py    config/experiments/*.yaml -> Protocol (SI, validated)
    graph.py       Protocol + run -> the node processes and their parameters
    launch.py      start them on a fresh loopback-only ROS domain, wait for the plant, stop
    loopback.py    the DDS variables of every process: config/fastdds_loopback.xml (127.0.0.1)
    job.py         every run of a job, one bag each, a progress line per run
    analysis.py    bag -> RunMetrics (the bag analysis plus experiment-level figures)
    checks.py      the paper's expected directions and issue 7's goals as PASS/FAIL
    reference.py   the paper's own figures with their section/figure
    tables.py      the `hydroarm-bag compare` table with a `paper` column
    figures.py     the plot command's figures, Figure 14 as the report measures it
    report.py      report.md
    cli.py         the command line
"""
