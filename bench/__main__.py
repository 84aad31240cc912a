"""Run the team's benchmarks: every bench/bench_*.py module's `main() -> int`, in name order.

    python -m bench                  # all of them
    python -m bench resolution       # bench/bench_resolution.py only (several names allowed)
    python -m bench --list           # the available names

Each module prints its own figures (medians, p99, a baseline timed in the same run). The runner
prints a header per module, times it, and exits non-zero if any module fails (returns non-zero or
raises); the others still run.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
import traceback
from collections.abc import Sequence
from pathlib import Path

PREFIX = "bench_"


def available() -> list[str]:
    """Names of the benchmark modules (bench_<name>.py -> <name>), sorted."""
    here = Path(__file__).resolve().parent
    return sorted(p.stem[len(PREFIX):] for p in here.glob(f"{PREFIX}*.py"))


def run_one(name: str) -> bool:
    print(f"==== bench {name} " + "=" * max(0, 70 - len(name)), flush=True)
    start = time.perf_counter()
    try:
        module = importlib.import_module(f"bench.{PREFIX}{name}")
        rc = module.main()
    except Exception:  # a broken benchmark is reported, the others still run
        traceback.print_exc()
        rc = 1
    ok = rc == 0
    print(f"---- bench {name}: {'ok' if ok else f'FAILED (rc={rc})'} "
          f"in {time.perf_counter() - start:.1f} s", flush=True)
    return ok


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    parser.add_argument("--list", action="store_true", help="print the available names")
    args = parser.parse_args(argv)
    names = available()
    if args.list:
        print("\n".join(names))
        return 0
    unknown = [n for n in args.names if n not in names]
    if unknown:
        print(f"ERROR: unknown benchmark(s) {', '.join(unknown)}; available: "
              f"{', '.join(names) or '(none)'}", file=sys.stderr)
        return 2
    selected = args.names or names
    failed = [n for n in selected if not run_one(n)]
    if failed:
        print(f"FAILED: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
