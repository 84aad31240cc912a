"""The package metadata declares the whole runtime (issue 15 item 5).

Three lists must agree: requirements.txt (the pins `make setup` installs), setup.py
(`install_requires` = the runtime, `extras_require["ros"]` = ROS from PyPI wheels,
`extras_require["test"]` = test and build tools) and package.xml (`exec_depend` rosdep keys, or a
"pip only" comment where rosdistro has no key). Independently of those lists, every module the
package imports must be covered: third-party imports by an install_requires distribution, ROS
packages by an exec_depend. A failure names what is missing and where to add it.
"""

from __future__ import annotations

import ast
import importlib.metadata
import importlib.util
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hydroarm_base", "hydroarm_control", "hydroarm_link", "hydroarm_sim",
            "hydroarm_msgs_py")
# pip distribution -> rosdep key where the key is not python3-<name> (ros/rosdistro
# rosdep/python.yaml; pinocchio is a ROS package in jazzy/distribution.yaml).
ROSDEP_KEYS = {"pyyaml": "python3-yaml", "pin": "pinocchio", "rosbags": "python3-rosbags-pip"}
NOT_A_DEPENDENCY = {"setuptools"}  # the build backend of an ament_python package


def canonical(name: str) -> str:
    """PEP 503 normalised distribution name without extras or version."""
    name = re.split(r"[\[<>=!~; ]", name.strip(), maxsplit=1)[0]
    return re.sub(r"[-_.]+", "-", name).lower()


def requirements() -> set[str]:
    out = set()
    for line in (ROOT / "requirements.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line and not line.startswith("-"):
            out.add(canonical(line))
    return out


def setup_lists() -> tuple[set[str], dict[str, set[str]]]:
    """INSTALL_REQUIRES and EXTRAS_REQUIRE of setup.py, read without running it."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    values = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and isinstance(node.targets[0], ast.Name):
            if node.targets[0].id in ("INSTALL_REQUIRES", "EXTRAS_REQUIRE"):
                values[node.targets[0].id] = ast.literal_eval(node.value)
    assert "INSTALL_REQUIRES" in values, "setup.py must define INSTALL_REQUIRES = [...]"
    extras = {k: {canonical(x) for x in v} for k, v in values.get("EXTRAS_REQUIRE", {}).items()}
    return {canonical(x) for x in values["INSTALL_REQUIRES"]}, extras


def package_xml() -> tuple[set[str], str]:
    text = (ROOT / "package.xml").read_text()
    root = ET.fromstring(text)
    keys = {e.text.strip() for tag in ("exec_depend", "depend") for e in root.iter(tag) if e.text}
    comments = " ".join(re.findall(r"<!--(.*?)-->", text, flags=re.S))
    return keys, comments


def test_requirements_txt_is_declared_in_setup_py() -> None:
    runtime, extras = setup_lists()
    declared = runtime | set().union(*extras.values())
    missing = sorted(requirements() - declared)
    assert not missing, (
        f"requirements.txt pins {missing} but setup.py declares them nowhere: add runtime "
        "dependencies to INSTALL_REQUIRES (and package.xml), ROS wheels to "
        "EXTRAS_REQUIRE['ros'], test/build tools to EXTRAS_REQUIRE['test']")


def test_setup_py_dependencies_are_pinned_in_requirements_txt() -> None:
    runtime, extras = setup_lists()
    declared = (runtime | set().union(*extras.values())) - NOT_A_DEPENDENCY
    unpinned = sorted(declared - requirements())
    assert not unpinned, (f"setup.py declares {unpinned} but requirements.txt does not pin "
                          "them (make setup installs from requirements.txt)")


def test_runtime_dependencies_are_in_package_xml() -> None:
    runtime, _ = setup_lists()
    keys, comments = package_xml()
    pip_only = {canonical(w.strip("._-")) for w in re.findall(r"[A-Za-z0-9_.-]+", comments)}
    missing = []
    for dist in sorted(runtime - NOT_A_DEPENDENCY):
        key = ROSDEP_KEYS.get(dist, f"python3-{dist}")
        if not {key, f"{key}-pip", f"{dist}-pip"} & keys and dist not in pip_only:
            missing.append(f"{dist} (rosdep key {key}, or a 'pip only: {dist}' comment)")
    assert not missing, f"package.xml lacks exec_depend for {missing}"


def _imports() -> dict[str, list[str]]:
    """Top-level module -> the files importing it, over the package's modules (absolute
    imports, also inside functions)."""
    found: dict[str, list[str]] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            tree = ast.parse(path.read_text(), filename=str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for n in names:
                    found.setdefault(n.split(".")[0], []).append(str(path.relative_to(ROOT)))
    return found


def _is_ros_package(module: str) -> bool:
    return (module in ("rclpy", "ament_index_python") or module.startswith("rosidl_")
            or module.endswith(("_msgs", "_srvs", "_interfaces")))


def test_every_imported_ros_package_is_an_exec_depend() -> None:
    keys, _ = package_xml()
    missing = {m: files[0] for m, files in _imports().items()
               if _is_ros_package(m) and m not in keys}
    assert not missing, f"package.xml lacks <exec_depend> for ROS packages imported by {missing}"


def _providers_by_path(module: str) -> set[str]:
    """Distributions owning the module's files, for wheels that install through a .pth prefix
    (pin installs pinocchio under cmeel.prefix/)."""
    spec = importlib.util.find_spec(module)
    if spec is None or not spec.origin:
        return set()
    origin = Path(spec.origin).resolve()
    out = set()
    for dist in importlib.metadata.distributions():
        for f in dist.files or ():
            if f.name == origin.name and Path(dist.locate_file(f)).resolve() == origin:
                out.add(canonical(dist.metadata["Name"]))
                break
    return out


def test_every_third_party_import_is_in_install_requires() -> None:
    runtime, _ = setup_lists()
    dists = importlib.metadata.packages_distributions()
    own = set(PACKAGES)
    missing = {}
    for module, files in sorted(_imports().items()):
        if module in own or module in sys.stdlib_module_names or _is_ros_package(module):
            continue
        providers = {canonical(d) for d in dists.get(module, [])} or _providers_by_path(module)
        assert providers, f"{module} (imported by {files[0]}) is not installed in this venv"
        if not providers & runtime:
            missing[module] = (sorted(providers), files[0])
    assert not missing, ("modules imported by the package but not in setup.py "
                         f"INSTALL_REQUIRES (module: (distribution, first importer)): {missing}")
