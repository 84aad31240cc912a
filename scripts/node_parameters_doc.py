"""Regenerate docs/nodes.md's parameter tables from config/parameters.yaml (`make params-doc`).

    .venv/bin/python scripts/node_parameters_doc.py          # rewrite the tables
    .venv/bin/python scripts/node_parameters_doc.py --check  # exit 1 if they are out of date
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hydroarm_control.model.errors import HydroarmError
from hydroarm_control.nodes.parameters import load_schema, render_docs

DOC = Path(__file__).resolve().parents[1] / "docs" / "nodes.md"
SCHEMA = Path(__file__).resolve().parents[1] / "config" / "parameters.yaml"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only check, change nothing")
    args = parser.parse_args(argv)
    try:
        text = DOC.read_text()
        new = render_docs(text, load_schema(SCHEMA))
    except (OSError, HydroarmError) as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return 1
    if new == text:
        print(f"{DOC.name}: the parameter tables match {SCHEMA.name}")
        return 0
    if args.check:
        print(f"ERROR: {DOC.name}'s parameter tables differ from {SCHEMA.name}; run "
              "make params-doc", file=sys.stderr)
        return 1
    DOC.write_text(new)
    print(f"{DOC.name}: parameter tables regenerated from {SCHEMA.name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
