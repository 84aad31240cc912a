"""The `fake_target` executable: the simulated real-time target (`hydroarm_sim.fake_target`)
composed with its plant, its link settings and the PID the real target runs (the controller's
`hydroarm_control.valve_control.JointPid`, Table 3), injected into `FakeTarget`.

    fake_target                                  # config/bridge.yaml, section fake_target
    fake_target --drop 0.05 --jitter 0.02 --seed 1 --duration 30 --stats /tmp/target.json
    python -m hydroarm_sim.fake_target_main ...  # the same without the installed executable

A top-layer program (like the node shells): it may import every layer below it. It imports no ROS
package.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from hydroarm_base.errors import HydroarmError
from hydroarm_link.config import (
    FakeTargetConfig,
    ImpairmentConfig,
    default_bridge_config_path,
    load_fake_target_config,
)
from hydroarm_msgs_py.udp_codec import N_JOINTS
from hydroarm_sim.fake_target import FakeTarget, PidLike


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fake_target",
        description="Play the real-time target of the hydraulic arm on loopback: the simulated "
                    "plant behind hydroarm's UDP datagrams, with optional network faults.")
    p.add_argument("--config", type=Path, default=None,
                   help="bridge config (default: config/bridge.yaml), section fake_target")
    p.add_argument("--sim-config", type=Path, default=None, help="plant config (config/sim.yaml)")
    p.add_argument("--arm-config", type=Path, default=None,
                   help="arm config (config/hydroarm.yaml)")
    g = p.add_argument_group("link (override the config)")
    g.add_argument("--local-address")
    g.add_argument("--local-port", type=int)
    g.add_argument("--peer-address")
    g.add_argument("--peer-port", type=int)
    g.add_argument("--period", type=float, help="control and state period [s]")
    g.add_argument("--command-timeout", type=float, help="target watchdog [s]")
    i = p.add_argument_group("network faults (override the config; seeded)")
    i.add_argument("--drop", type=float, help="probability a datagram is lost")
    i.add_argument("--duplicate", type=float, help="probability a datagram is sent twice")
    i.add_argument("--reorder", type=float, help="probability a datagram is held behind the next")
    i.add_argument("--corrupt", type=float, help="probability one byte is flipped")
    i.add_argument("--delay", type=float, help="fixed one-way delay [s]")
    i.add_argument("--jitter", type=float, help="extra delay uniform in [0, jitter] [s]")
    i.add_argument("--seed", type=int)
    i.add_argument("--impair", choices=("both", "state", "command"),
                   help="which direction the faults hit")
    g.add_argument("--trigger", choices=("period", "command"),
                   help="command: also send a state in reply to every accepted command")
    p.add_argument("--start-joints-deg", type=float, nargs=N_JOINTS, metavar="Q",
                   help="initial joint positions [deg] (default: planner.start_joints_deg)")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--stats", type=Path, help="write the run's counters here as JSON on exit")
    p.add_argument("--quiet", action="store_true")
    return p


def config_from_args(args: argparse.Namespace) -> FakeTargetConfig:
    """The fake_target config with the command-line overrides applied (validated again)."""
    cfg = load_fake_target_config(args.config if args.config is not None
                                  else default_bridge_config_path())
    link = cfg.link
    changes = {k: v for k, v in (("local_address", args.local_address),
                                 ("local_port", args.local_port),
                                 ("peer_address", args.peer_address),
                                 ("peer_port", args.peer_port)) if v is not None}
    link = dataclasses.replace(link, **changes)
    imp = cfg.impairments
    imp_changes = {k: v for k, v in (("drop", args.drop), ("duplicate", args.duplicate),
                                     ("reorder", args.reorder), ("corrupt", args.corrupt),
                                     ("delay", args.delay), ("jitter", args.jitter),
                                     ("seed", args.seed), ("direction", args.impair))
                   if v is not None}
    imp = dataclasses.replace(imp, **imp_changes)
    cfg = dataclasses.replace(
        cfg, link=link, impairments=imp,
        period=cfg.period if args.period is None else args.period,
        trigger=cfg.trigger if args.trigger is None else args.trigger,
        command_timeout=cfg.command_timeout if args.command_timeout is None
        else args.command_timeout)
    _revalidate(cfg)
    return cfg


def _revalidate(cfg: FakeTargetConfig) -> None:
    """Command-line values pass the same checks as the file's (reuse the parser on them)."""
    from hydroarm_control.model.config import Section
    from hydroarm_link.config import parse_fake_target_config

    link, imp = cfg.link, cfg.impairments
    raw = {
        "local_address": link.local_address, "local_port": link.local_port,
        "peer_address": link.peer_address, "peer_port": link.peer_port,
        "max_command_age_s": link.max_age, "clock": link.clock,
        "clock_window_s": link.clock_window, "resync_after_s": link.resync_after,
        "period_s": cfg.period, "command_timeout_s": cfg.command_timeout,
        "trigger": cfg.trigger,
        "impairments": {"direction": imp.direction, "drop": imp.drop,
                        "duplicate": imp.duplicate, "reorder": imp.reorder,
                        "corrupt": imp.corrupt, "delay_s": imp.delay, "jitter_s": imp.jitter,
                        "seed": imp.seed},
    }
    parse_fake_target_config(Section(raw, "fake_target", "command line"))


def _pid_factory(arm_config: Path | None) -> Callable[[], PidLike]:
    from hydroarm_control.model.config import load_config
    from hydroarm_control.valve_control import JointPid

    cfg = load_config(arm_config)

    def make() -> PidLike:
        return JointPid.from_config(cfg)

    return make


def _describe(cfg: FakeTargetConfig) -> str:
    imp: ImpairmentConfig = cfg.impairments
    faults = "none"
    if imp.active:
        faults = (f"{imp.direction}: drop {imp.drop:g}, duplicate {imp.duplicate:g}, reorder "
                  f"{imp.reorder:g}, corrupt {imp.corrupt:g}, delay {imp.delay * 1e3:g} ms, "
                  f"jitter {imp.jitter * 1e3:g} ms, seed {imp.seed}")
    return (f"fake_target: {cfg.link.local_address}:{cfg.link.local_port} <-> peer "
            f"{cfg.link.peer_address}:{cfg.link.peer_port}, period {cfg.period * 1e3:g} ms, "
            f"watchdog {cfg.command_timeout * 1e3:g} ms, network faults {faults}")


def command(argv: Sequence[str] | None = None) -> int:
    """Run the fake target; returns the exit code (errors print `ERROR: ...` and return 1)."""
    args = _parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
        from hydroarm_sim.plant import HydraulicArmPlant

        plant = HydraulicArmPlant.from_config(args.sim_config, args.arm_config)
        q0 = None if args.start_joints_deg is None else [math.radians(v)
                                                         for v in args.start_joints_deg]
        target = FakeTarget(cfg, plant, pid_factory=_pid_factory(args.arm_config), q0=q0)
    except (HydroarmError, ValueError, OSError) as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return 1
    stop = threading.Event()

    def _stop(_signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    if not args.quiet:
        print(_describe(cfg), file=sys.stderr, flush=True)
    try:
        target.run(stop, args.duration)
    finally:
        stats = target.finish()
        if args.stats is not None:
            args.stats.write_text(json.dumps(dataclasses.asdict(stats), indent=1),
                                  encoding="utf-8")
        if not args.quiet:
            dropped = {k: v for k, v in stats.drops.items() if v}
            print(f"fake_target: {stats.ticks} ticks, {stats.commands_accepted} commands "
                  f"accepted, drops {dropped or 'none'}, {stats.overruns} overruns",
                  file=sys.stderr, flush=True)
    return 0


def _interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `fake_target` executable. SIGINT/SIGTERM while it is still building
    its plant (numba compiles for a while) end it quietly with 0, like later ones."""
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return command(argv)
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    sys.exit(main())
