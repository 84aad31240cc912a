"""`colcon build --symlink-install` (the pip-installed colcon) gives an install that ROS tools
resolve: the ament index finds the package, `ros2 run hydroarm <exe>` finds
<prefix>/lib/hydroarm/<exe> (the way ros2run does it: get_package_prefix, then the executable
files of lib/<package>), share/hydroarm holds package.xml and the config, and every executable
starts (the nodes come up on a fresh loopback domain and exit cleanly on SIGINT; the CLIs answer
--help)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node

from test.nodes.harness import quiet_domain_environment

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
NODES = ("target_generator", "planner", "flow_optimizer", "valve_controller", "sim_plant",
         "bag_recorder", "hardware_bridge")
CLIS = ("hydroarm-bag", "hydroarm-experiments", "hydroarm-circle", "hydroarm-urdf")
PROCESSES = ("fake_target",)  # not a ROS node: a UDP peer that runs until SIGINT

pytestmark = pytest.mark.slow

Install = tuple[Path, dict[str, str]]  # (install base, environment after sourcing setup.bash)


def _setup_py_executables() -> set[str]:
    import ast

    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "EXECUTABLES":
            return set(ast.literal_eval(node.value))
    raise AssertionError("EXECUTABLES not found in setup.py")


@pytest.fixture(scope="module")
def install(tmp_path_factory: pytest.TempPathFactory) -> Install:
    """colcon build --symlink-install into a temp dir; the environment after sourcing it."""
    base = tmp_path_factory.mktemp("colcon")
    env = quiet_domain_environment()
    result = subprocess.run(
        [str(VENV_BIN / "colcon"), "--log-base", str(base / "log"), "build", "--symlink-install",
         "--base-paths", str(ROOT), "--build-base", str(base / "build"),
         "--install-base", str(base / "install")],
        cwd=base, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    sourced = subprocess.run(
        ["bash", "-c", f"source {base / 'install' / 'setup.bash'} && env -0"],
        env=env, capture_output=True, timeout=60)
    assert sourced.returncode == 0, sourced.stderr
    out = dict(item.split("=", 1) for item in sourced.stdout.decode().split("\0") if "=" in item)
    return base / "install", out


def test_the_ament_index_resolves_the_package_and_every_executable(install: Install) -> None:
    prefix_dir, env = install
    assert str(prefix_dir / "hydroarm") in env["AMENT_PREFIX_PATH"].split(os.pathsep)
    # Exactly what ros2run does: package prefix from the index, then lib/<package>/<exe>.
    code = (
        "import os, sys\n"
        "from ament_index_python.packages import get_package_prefix, "
        "get_package_share_directory\n"
        "prefix = get_package_prefix('hydroarm')\n"
        "lib = os.path.join(prefix, 'lib', 'hydroarm')\n"
        "exes = sorted(f for f in os.listdir(lib) if os.access(os.path.join(lib, f), os.X_OK))\n"
        "print(prefix); print(get_package_share_directory('hydroarm')); print(' '.join(exes))\n")
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    prefix, share, exes = result.stdout.strip().splitlines()
    assert Path(prefix) == prefix_dir / "hydroarm"
    assert set(exes.split()) == _setup_py_executables()
    share_dir = Path(share)
    assert (share_dir / "package.xml").read_text() == (ROOT / "package.xml").read_text()
    for name in ("hydroarm.yaml", "nodes.yaml", "sim.yaml"):
        assert (share_dir / "config" / name).is_file(), name
    assert (prefix_dir / "hydroarm" / "share" / "ament_index" / "resource_index" / "packages" /
            "hydroarm").is_file()


def test_every_node_executable_comes_up_and_exits_cleanly_on_sigint(
        install: Install, tmp_path: Path) -> None:
    prefix_dir, env = install
    lib = prefix_dir / "hydroarm" / "lib" / "hydroarm"
    env = dict(env, PYTHONUNBUFFERED="1")
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs: dict[str, Path] = {}
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    probe = Node("layout_probe", context=ctx)
    try:
        for name in (*NODES, *PROCESSES):
            logs[name] = tmp_path / f"{name}.log"
            with open(logs[name], "wb") as log:
                procs[name] = subprocess.Popen([str(lib / name)], cwd=tmp_path, env=env,
                                               stdout=log, stderr=subprocess.STDOUT,
                                               stdin=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + 60.0
        seen: set[str] = set()
        while time.monotonic() < deadline and not set(NODES) <= seen:
            seen = set(probe.get_node_names())
            dead = [n for n, p in procs.items() if p.poll() is not None]
            assert not dead, f"{dead} exited early:\n" + "\n".join(
                logs[n].read_text(errors="replace")[-2000:] for n in dead)
            time.sleep(0.2)
        assert set(NODES) <= seen, f"not up after 60 s: {set(NODES) - seen}"
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        codes = {}
        for name, p in procs.items():
            try:
                codes[name] = p.wait(timeout=20.0)
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = "hung"
        bad = {n: c for n, c in codes.items() if c != 0}
        assert not bad, f"exit codes {bad}:\n" + "\n".join(
            f"--- {n}\n" + logs[n].read_text(errors="replace")[-2000:] for n in bad)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
        probe.destroy_node()
        ctx.try_shutdown()


@pytest.mark.parametrize("name", CLIS)
def test_every_command_line_tool_answers_help(install: Install, name: str) -> None:
    prefix_dir, env = install
    result = subprocess.run([str(prefix_dir / "hydroarm" / "lib" / "hydroarm" / name), "--help"],
                            env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "usage" in result.stdout.lower()


def test_a_bad_parameter_is_an_error_message_and_exit_code_1_not_a_traceback(
        install: Install) -> None:
    prefix_dir, env = install
    exe = prefix_dir / "hydroarm" / "lib" / "hydroarm" / "planner"
    result = subprocess.run([str(exe), "--ros-args", "-p", "k_v:=-3.0"], env=env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 1
    assert "ERROR" in result.stderr and "k_v" in result.stderr and "-3.0" in result.stderr
    assert "Traceback" not in result.stderr
