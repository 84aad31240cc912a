"""`pip install .[ros]` alone, into a fresh venv, gives importable nodes (issue 15 item 5).

Opt-in (HYDROARM_FRESH_INSTALL_TEST=1): it installs the whole runtime (numba, scipy, pin,
casadi, matplotlib, the ROS wheels) into a new venv, which takes minutes and hundreds of MB, so
CI's `make test` does not run it; test/test_package_metadata.py checks the same lists
statically in every run.

    HYDROARM_FRESH_INSTALL_TEST=1 .venv/bin/python -m pytest -q test/test_fresh_install.py
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(os.environ.get("HYDROARM_FRESH_INSTALL_TEST") != "1",
                       reason="opt-in: set HYDROARM_FRESH_INSTALL_TEST=1 (minutes, downloads)"),
]


def _entry_modules() -> list[str]:
    """The modules of every console script in setup.py's EXECUTABLES."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "EXECUTABLES":
            return sorted({v.split(":")[0] for v in ast.literal_eval(node.value).values()})
    raise AssertionError("setup.py has no EXECUTABLES")


def test_a_fresh_venv_from_pip_install_imports_every_executable(tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    # A copy of the tree, so the build leaves nothing in the worktree (build/, *.egg-info).
    src = tmp_path / "src"
    src.mkdir()
    subprocess.run(f"git -C {ROOT} ls-files -z | tar -C {ROOT} --null -T - -cf - | "
                   f"tar -C {src} -xf -", shell=True, check=True)
    subprocess.run([str(py), "-m", "pip", "install", "-q", f"{src}[ros]"], check=True,
                   timeout=3000)
    code = "import importlib, sys\n" + "".join(
        f"importlib.import_module({m!r})\n" for m in _entry_modules())
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([str(py), "-c", code], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
