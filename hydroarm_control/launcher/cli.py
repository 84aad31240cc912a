"""`hydroarm-launch FILE [name:=value ...]`: run a ROS 2 XML launch file without a ROS install.

    hydroarm-launch sim.launch.xml                          # a shipped file, by name
    hydroarm-launch sim.launch.xml namespace:=/arm2 method:=pseudo_inverse real_time_factor:=0
    hydroarm-launch real.launch.xml autostart:=true record:=true bag:=bags/arm1
    hydroarm-launch sim.launch.xml --show-args              # like ros2 launch -s
    hydroarm-launch sim.launch.xml --print                  # the commands, nothing started

The same files run under `ros2 launch hydroarm FILE` on a ROS install; this reads the subset
of the format that hydroarm_control.launcher.description documents (docs/nodes.md, "Launch").
Ctrl-C (SIGINT) or SIGTERM stops every process cleanly; the exit code is 0 when every process
ended cleanly.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence

from hydroarm_control.launcher.description import LaunchError, load_plan, parse_arguments
from hydroarm_control.launcher.runner import Launcher, find_executable


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="hydroarm-launch", description="Run a hydroarm ROS 2 XML launch file "
        "(share/hydroarm/launch) without a ROS install.")
    parser.add_argument("file", help="a launch file path, or a shipped name (sim.launch.xml)")
    parser.add_argument("arguments", nargs="*", help="launch arguments, name:=value")
    parser.add_argument("-s", "--show-args", action="store_true",
                        help="list the file's arguments and exit")
    parser.add_argument("-p", "--print", action="store_true",
                        help="print the processes' command lines and exit")
    opts = parser.parse_intermixed_args(argv)
    try:
        plan = load_plan(opts.file, parse_arguments(opts.arguments))
        if opts.show_args:
            for a in plan.declared:
                default = "(required)" if a.default is None else f"(default: '{a.default}')"
                print(f"    '{a.name}':\n        {a.description}\n        {default}")
            return 0
        if opts.print:
            for node in plan.nodes:
                print(" ".join(node.command(find_executable(node))))
            return 0
        launcher = Launcher(plan)
        stop: list[str] = []

        def on_signal(signum: int, frame: object) -> None:
            stop.append(signal.Signals(signum).name)

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        launcher.start()
        return launcher.run(lambda: stop[0] if stop else None)
    except LaunchError as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
