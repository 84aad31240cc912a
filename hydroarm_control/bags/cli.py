"""`hydroarm-bag`: info, analyse, compare, plot, replay, export and recover for recorded runs.

The library raises `BagError`; this module turns it into one `ERROR: ...` line on stderr and
exit status 1 (2 for usage errors, as argparse does). Progress bars go to stderr when it is a
terminal, or always with --progress.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence

from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.progress import Progress
from hydroarm_control.model.errors import HydroarmError


def _progress(args: argparse.Namespace, label: str) -> Progress:
    return Progress(label, enabled=True if args.progress else None)


def cmd_info(args: argparse.Namespace) -> int:
    from hydroarm_control.bags.info import bag_info, format_info

    info = bag_info(args.bag)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


def cmd_analyse(args: argparse.Namespace) -> int:
    from hydroarm_control.bags.analysis import analyse

    bar = _progress(args, "reading")
    try:
        result = analyse(args.bag, args.reference, args.window, lower_bound=not args.no_bound,
                         bound_samples=args.bound_samples, velocity_filter=args.direction_filter,
                         optimum=args.optimum, progress=bar)
    finally:
        bar.close()
    if args.json:
        print(json.dumps({"bag": result.bag, "method": result.method,
                          "window": str(result.window), "reference": result.reference,
                          "metrics": result.values, "metrics_si": dict(result.si),
                          "notes": list(result.notes)},
                         indent=2))
    else:
        print(result.format())
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from hydroarm_control.bags.compare import compare

    bar = _progress(args, "reading")
    try:
        table = compare(args.bags, reference=args.reference, window=args.window,
                        baseline=_baseline(args.baseline), unsaturated=args.unsaturated,
                        lower_bound=not args.no_bound, optimum=args.optimum, progress=bar)
    finally:
        bar.close()
    print(table.to_markdown() if args.markdown else table.to_text())
    return 0


_OPTIMUM_HELP = ("also the whole-task flow optimum (hydroarm-optimum) along the pseudo_inverse "
                 "reference's path, and each run's share of that cut (a trajectory optimisation "
                 "over the window: seconds per 1000 steps)")


def _baseline(text: str | None) -> int | str:
    if text is None:
        return 0
    return int(text) if text.isdigit() else text


def cmd_plot(args: argparse.Namespace) -> int:
    from hydroarm_control.bags.plots import plot_runs

    bar = _progress(args, "reading")
    try:
        files = plot_runs(args.bags, args.out, reference=args.reference, window=args.window,
                          progress=bar)
    finally:
        bar.close()
    for f in files:
        print(f)
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from hydroarm_control.bags.export import export_csv

    bar = _progress(args, "exporting")
    try:
        files = export_csv(args.bag, args.csv, topics=args.topics, progress=bar,
                           on_skip=lambda topic, why: print(f"WARNING: skipped {topic}: {why}",
                                                            file=sys.stderr))
    finally:
        bar.close()
    for f in files:
        print(f"{f.path}  ({f.rows} rows, {f.topic})")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    from hydroarm_control.bags.recover import recover

    bar = _progress(args, "recovering")
    try:
        report = recover(args.bag, keep_backup=not args.no_backup, progress=bar)
    finally:
        bar.close()
    print(report.summary())
    for b in report.backups:
        print(f"  damaged original kept as {b}")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from hydroarm_control.bags.replay import check_rate

    check_rate(args.rate)
    try:
        from hydroarm_control.nodes.bag_player import play
    except ImportError as err:
        raise BagError(f"replay needs rclpy ({err})") from err
    bar = _progress(args, "replaying")
    try:
        sent = play(args.bag, rate=args.rate, topics=args.topics, clock=args.clock,
                    wait=args.wait, wait_for_subscribers=args.wait_for_subscribers,
                    progress=bar)
    finally:
        bar.close()
    print(f"published {sent} messages")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hydroarm-bag", description="Recorded hydroarm runs (rosbag2 + MCAP): inspect, "
        "analyse with the paper's Section 4 metrics, compare, plot, replay, export, recover.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(name: str, help_: str, aliases: Sequence[str] = ()) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_, aliases=list(aliases))
        p.add_argument("--progress", action="store_true", help="show a progress bar on stderr "
                       "even when it is not a terminal")
        return p

    p = add("info", "topics, types, counts, duration and the run's method and parameters")
    p.add_argument("bag")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_info)

    window_help = "time window START:END in seconds of the run's clock, e.g. 10:40"
    p = add("analyse", "the paper's metrics of one run (Section 4, eq 38, Figure 14)",
            aliases=["analyze"])
    p.add_argument("bag")
    p.add_argument("--reference", help="the reference run (normal trajectory) for path errors")
    p.add_argument("--window", help=window_help)
    p.add_argument("--no-bound", action="store_true",
                   help="skip the instantaneous flow lower bound (an LP per sampled step)")
    p.add_argument("--bound-samples", type=int, default=1500,
                   help="steps sampled for the lower bound (0 = every step; default 1500)")
    p.add_argument("--direction-filter", type=float, metavar="S",
                   help="mean filter [s] on velocities and reference tangents for the direction "
                   "error (default: run_info direction_filter_s, else 0.05)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--optimum", action="store_true", help=_OPTIMUM_HELP)
    p.set_defaults(func=cmd_analyse)

    p = add("compare", "one table of several runs, with %% differences as the paper reports")
    p.add_argument("bags", nargs="+")
    p.add_argument("--reference", help="the reference run for path errors")
    p.add_argument("--window", help=window_help)
    p.add_argument("--baseline", help="run name, method or index the %% are relative to "
                   "(default: the first bag)")
    p.add_argument("--unsaturated", help="the same protocol with an unlimited pump: adds the "
                   "share of the speed lost to saturation each method wins back (issue 7)")
    p.add_argument("--no-bound", action="store_true", help="skip the flow lower bound")
    p.add_argument("--optimum", action="store_true", help=_OPTIMUM_HELP)
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    p.set_defaults(func=cmd_compare)

    p = add("plot", "PNG figures like the paper's Figures 7-14")
    p.add_argument("bags", nargs="+")
    p.add_argument("--out", required=True, help="output directory (created)")
    p.add_argument("--reference", help="reference run (endpoint path, errors of Figure 14)")
    p.add_argument("--window", help=window_help)
    p.set_defaults(func=cmd_plot)

    p = add("replay", "republish a bag with its recorded timing")
    p.add_argument("bag")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (default 1)")
    p.add_argument("--topics", nargs="+", help="only these topics (default: all)")
    p.add_argument("--clock", action="store_true",
                   help="publish /clock with the recorded time (for use_sim_time nodes)")
    p.add_argument("--wait", type=float, default=1.0,
                   help="seconds of discovery before the first message (default 1)")
    p.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                   help="wait up to S seconds until every topic has a subscriber")
    p.set_defaults(func=cmd_replay)

    p = add("export", "one CSV file per topic")
    p.add_argument("bag")
    p.add_argument("--csv", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--topics", nargs="+", help="only these topics (default: all)")
    p.set_defaults(func=cmd_export)

    p = add("recover", "rebuild the MCAP summary and metadata.yaml of a killed recording")
    p.add_argument("bag")
    p.add_argument("--no-backup", action="store_true",
                   help="do not keep the damaged file as <file>.truncated")
    p.set_defaults(func=cmd_recover)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (BagError, HydroarmError) as err:
        print(f"ERROR: {' '.join(str(err).split())}", file=sys.stderr)  # always one line
        return 1
    except KeyboardInterrupt:
        print("ERROR: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (`| head`): not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as err:
        print(f"ERROR: {err.strerror or err}: {getattr(err, 'filename', '') or ''}".rstrip(": "),
              file=sys.stderr)
        return 1

