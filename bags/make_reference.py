"""Generate the small reference runs in bags/reference/ (offline, no ROS, deterministic).

    .venv/bin/python bags/make_reference.py            # all five runs, about half a minute
    .venv/bin/python bags/make_reference.py --hold 10 --seconds 30   # Section 4's full timing

Each run is the Section 4 loop of the node graph in one process, through the in-process
lock-step runner (`hydroarm_control.experiments.inprocess`): the simulated hydraulic plant
(`hydroarm_sim.plant`, stepped by sim_plant's own `PlantStepper`), the eq 36 circle target from
t = hold (10 s in the paper; 2 s here to keep the files small) for `seconds`, and the composed
chain: the planner, flow optimizer and valve controller cores the nodes run (eq 37, the
resolution method, setpoint integration inside the joint limits, the Table 3 PID). The bag has
the node graph's topics and stamps, written with hydroarm's BagWriter (zstd MCAP chunks):
/clock, joint_states, hps_state, chamber_pressures, target_schedule, target_point,
ee_velocity_cmd, joint_setpoint, flow_estimate, status and valve_command, and the numeric twins
hps_values, joint_flows and flow_values (test/experiments/test_inprocess.py checks that such a
bag equals the node graph's). The bags now in bags/reference/ were made before the numeric
twins existed: they are the test that `hydroarm-bag` still reads such bags.

These are reference data for tests and README examples, not the main job: the experiments
(`hydroarm-experiments`) run the node graph over DDS and write their own bags.
Runs: Section 4.2 (Q_max 26.5 L/min) pseudo_inverse and flow_optimization; Section 4.3
(Q_max 17, Q_f 15 L/min) pseudo_inverse, anti_saturation, anti_saturation_flow_optimization.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess

HERE = Path(__file__).resolve().parent
OUT = HERE / "reference"
SUPPLY_PRESSURE_MPA = 12.0
RUNS = (  # (bag name, method, Q_max [L/min], Q_f [L/min])
    ("nosat_pseudo_inverse", "pseudo_inverse", 26.5, 25.0),
    ("nosat_flow_optimization", "flow_optimization", 26.5, 25.0),
    ("sat_pseudo_inverse", "pseudo_inverse", 17.0, 15.0),
    ("sat_anti_saturation", "anti_saturation", 17.0, 15.0),
    ("sat_anti_saturation_flow_optimization", "anti_saturation_flow_optimization", 17.0, 15.0),
)


def run_one(name: str, method: str, q_max_lpm: float, q_f_lpm: float, hold: float,
            seconds: float, out: Path) -> Path:
    start, end = hold, hold + seconds
    info = {"method": method, "q_max_lpm": q_max_lpm, "q_f_lpm": q_f_lpm,
            "supply_pressure_mpa": SUPPLY_PRESSURE_MPA, "window": [start, end],
            # The simulated arm has a 12.7 Hz joint 2 ripple (see config/experiments): Figure 14's
            # direction error needs velocities and reference tangents filtered over 0.3 s.
            "direction_filter_s": 0.3, "generator": "bags/make_reference.py",
            "note": "offline reference run (in-process lock-step: sim plant + composed chain)"}
    path = out / name
    if path.exists():
        shutil.rmtree(path)
    run_inprocess(InProcessRun(
        duration_s=end, method=method, q_max_lpm=q_max_lpm, q_f_lpm=q_f_lpm,
        supply_pressure_mpa=SUPPLY_PRESSURE_MPA, target_start_s=start,
        target_duration_s=seconds, bag=path, run_info=info))
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hold", type=float, default=2.0,
                        help="seconds at the start joints before the algorithm (paper: 10)")
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="seconds of the algorithm on the circle (paper: 30)")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--only", nargs="*", help="bag names to make (default: all)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for name, method, q_max, q_f in RUNS:
        if args.only and name not in args.only:
            continue
        t0 = time.perf_counter()
        path = run_one(name, method, q_max, q_f, args.hold, args.seconds, args.out)
        size = sum(f.stat().st_size for f in path.iterdir()) / 1e6
        print(f"{path}: {size:.2f} MB in {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
