"""DDS discovery on loopback: how long after both ends exist a subscription gets its first message.

A trial starts SUBS subscriber processes SPACING seconds apart and then, GAP seconds after the
last, one publisher process (the order of a test or an experiment run: probe, generator and
chain first, the plant, /clock's publisher, last), each `bench._discovery_peer`, on a
ROS_DOMAIN_ID of its own, and measures per subscriber `first message - max(its subscription
ready, the publisher ready)` (CLOCK_MONOTONIC, one clock for all processes). The publisher
sends every 5 ms, so the figure is the match latency to within 5 ms plus one hop.

Scenarios: `together` (GAP = SPACING = 0.2 s: processes started a fraction of a second apart)
and `late` (GAP 3 s: a participant joining a graph that has run for a while).
Configurations, interleaved trial by trial so the load of this shared machine hits both alike:
- `rmw LOCALHOST`: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST alone, rmw_fastrtps's own transports
  and Fast DDS's default announcements (what the tests used before the profile);
- `profile`: `hydroarm_control.experiments.loopback.loopback_variables()`, the Fast DDS
  profile config/fastdds_loopback.xml, what tests, experiments and benchmarks use now.

    python -m bench discovery            # HYDROARM_BENCH_DISCOVERY_TRIALS (default 15) each
    python -m bench.bench_discovery --env NAME=VALUE [--pub-env ..] [--sub-env ..] [--gap S]
                                         # one custom configuration (on top of LOCALHOST)
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT_S = 12.0  # a subscriber without a message by then counts as TIMEOUT_S
SCENARIOS = (("together", 0.2, 0.2), ("late", 0.2, 3.0))  # (name, spacing [s], gap [s])
_CLEARED = ("ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY", "FASTRTPS_DEFAULT_PROFILES_FILE",
            "FASTDDS_DEFAULT_PROFILES_FILE", "SKIP_DEFAULT_XML_FILE")


@dataclass(frozen=True)
class Trial:
    latencies: tuple[float, ...]  # [s] one per subscriber
    missed: int  # subscribers without a message within TIMEOUT_S


def _domain() -> int:
    from hydroarm_control.experiments.launch import DomainAllocator

    return DomainAllocator().allocate()


def _output(proc: subprocess.Popen[str], deadline: float) -> str:
    """The process's stdout once it has exited; killed at `deadline` (a peer stuck on a machine
    this loaded still reports what it printed)."""
    try:
        return proc.communicate(timeout=max(0.1, deadline - time.monotonic()))[0]
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()[0]


def run_trial(env_extra: Mapping[str, str], subs: int, spacing: float, gap: float, domain: int,
              role_env: Mapping[str, Mapping[str, str]] | None = None) -> Trial:
    env = {k: v for k, v in os.environ.items() if k not in _CLEARED}
    env.update({"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain),
                "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp", "PYTHONUNBUFFERED": "1"})
    env.update(env_extra)
    roles = ["sub"] * subs + ["pub"]
    procs: list[subprocess.Popen[str]] = []
    life = TIMEOUT_S + spacing * subs + gap + 3.0
    try:
        for i, role in enumerate(roles):
            if i:
                time.sleep(gap if role == "pub" else spacing)
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "bench._discovery_peer", role, "/discovery", str(life)],
                cwd=ROOT, env={**env, **(role_env or {}).get(role, {})},
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True))
        deadline = time.monotonic() + life + 10.0
        outs = [_output(p, deadline) for p in procs[:-1]]
        procs[-1].send_signal(signal.SIGINT)
        outs.append(_output(procs[-1], time.monotonic() + 10.0))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    times = [dict((w[0], float(w[1])) for w in (line.split() for line in out.splitlines())
                  if len(w) == 2) for out in outs]
    pub_ready = times[-1].get("ready", float("nan"))
    lat: list[float] = []
    missed = 0
    for t in times[:-1]:
        if "first" in t:
            lat.append(t["first"] - max(t["ready"], pub_ready))
        else:
            missed += 1
            lat.append(TIMEOUT_S)
    return Trial(tuple(lat), missed)


def summary(name: str, trials: Sequence[Trial]) -> str:
    lat = np.array([x for t in trials for x in t.latencies])
    q = np.quantile(lat, [0.1, 0.5, 0.75, 0.9, 1.0])
    slow = int(np.sum(lat > 1.0))
    return (f"{name:24s} n={lat.size:3d}  p10 {q[0]:.3f}  median {q[1]:.3f}  p75 {q[2]:.3f}  "
            f"p90 {q[3]:.3f}  max {q[4]:.3f} s;  > 1 s: {slow}/{lat.size};  "
            f"none in {TIMEOUT_S:.0f} s: {sum(t.missed for t in trials)}")


def measure(configs: Mapping[str, Mapping[str, str]], trials: int, subs: int, spacing: float,
            gap: float, role_env: Mapping[str, Mapping[str, str]] | None = None,
            label: str = "") -> dict[str, list[Trial]]:
    results: dict[str, list[Trial]] = {name: [] for name in configs}
    for k in range(trials):
        for name, extra in configs.items():
            domain = _domain()
            trial = run_trial(extra, subs, spacing, gap, domain, role_env)
            results[name].append(trial)
            print(f"  {label} trial {k:2d} {name:14s} domain {domain:3d}: "
                  + " ".join(f"{x:.3f}" for x in trial.latencies), flush=True)
    return results


def _pairs(items: Sequence[str]) -> dict[str, str]:
    return dict(e.split("=", 1) for e in items)


def main(argv: Sequence[str] | None = None) -> int:
    from hydroarm_control.experiments.loopback import loopback_variables, profile_path

    parser = argparse.ArgumentParser(prog="python -m bench discovery")
    parser.add_argument("--trials", type=int, default=int(os.environ.get(
        "HYDROARM_BENCH_DISCOVERY_TRIALS", "15")))
    parser.add_argument("--subs", type=int, default=3)
    parser.add_argument("--spacing", type=float, default=0.2)
    parser.add_argument("--gap", type=float, default=None,
                        help="custom run: seconds from the last subscriber to the publisher")
    parser.add_argument("--env", action="append", default=[],
                        help="NAME=VALUE: one custom configuration instead of the comparison")
    parser.add_argument("--pub-env", action="append", default=[], help="NAME=VALUE, publisher")
    parser.add_argument("--sub-env", action="append", default=[], help="NAME=VALUE, subscribers")
    args = parser.parse_args([] if argv is None and __name__ != "__main__" else argv)
    role_env = {"pub": _pairs(args.pub_env), "sub": _pairs(args.sub_env)}
    if args.env or args.pub_env or args.sub_env or args.gap is not None:
        configs = {"custom": _pairs(args.env)}
        scenarios: Sequence[tuple[str, float, float]] = (
            ("custom", args.spacing, args.spacing if args.gap is None else args.gap),)
    else:
        if profile_path() is None:
            print("ERROR: config/fastdds_loopback.xml missing or malformed", file=sys.stderr)
            return 1
        configs = {"rmw LOCALHOST": {}, "profile": loopback_variables("rmw_fastrtps_cpp")}
        scenarios = SCENARIOS
    lines = []
    for label, spacing, gap in scenarios:
        print(f"{label}: {args.trials} trials x {args.subs} subscribers {spacing} s apart, "
              f"the publisher {gap} s after the last", flush=True)
        results = measure(configs, args.trials, args.subs, spacing, gap, role_env, label)
        lines += [summary(f"{label} / {name}", trials) for name, trials in results.items()]
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
