"""The ROS 2 XML launch files of share/hydroarm/launch, read without a ROS install (ROS-free).

`ros2 launch hydroarm sim.launch.xml` reads them with launch/launch_ros; `hydroarm-launch`
reads the same files through this module, which understands a small subset of the ROS 2 XML
launch format (docs/nodes.md, "Launch"), enough for the shipped files and anything written in
the same style:

- `<launch>` root; `<arg name default description>`; `<group if unless>` (children);
- `<include file>` with `<arg name value>` children (the included file sees the including
  file's arguments, as in ROS 2, with the include's own values on top);
- `<node pkg exec name namespace args ros_args if unless on_exit>` with `<param name value>`,
  `<param from>` (a params file) and `<remap from to>` children;
- substitutions `$(var NAME)`, `$(find-pkg-share PKG)`, `$(env NAME [DEFAULT])`, nested or
  inside text; conditions "true"/"false"/"1"/"0" (any case), as launch evaluates them.

Anything else is refused with the element and the file named, so a file never half-runs. A node
becomes a `NodeProcess`: its command line is what launch_ros passes (`--ros-args -r __node:=
-r __ns:= --params-file -p -r`).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from hydroarm_control.model.errors import HydroarmError

PACKAGE = "hydroarm"
_TRUE = ("true", "1")
_FALSE = ("false", "0")
_NODE_ATTRS = {"pkg", "exec", "name", "namespace", "args", "ros_args", "if", "unless",
               "on_exit", "output"}


class LaunchError(HydroarmError):
    """A launch file outside the subset, or a bad argument: one line naming file and cause."""


@dataclass(frozen=True)
class Argument:
    name: str
    default: str | None
    description: str


@dataclass(frozen=True)
class NodeProcess:
    """One `<node>`: the executable and the ROS arguments launch_ros would give it."""

    package: str
    executable: str
    name: str | None
    namespace: str | None
    params_files: tuple[str, ...] = ()
    params: tuple[tuple[str, str], ...] = ()  # (name, value as written: YAML, like -p)
    remaps: tuple[tuple[str, str], ...] = ()
    args: tuple[str, ...] = ()
    ros_args: tuple[str, ...] = ()
    shutdown_on_exit: bool = False  # on_exit="shutdown"
    source: str = ""

    @property
    def label(self) -> str:
        """`ns/name` as ros2 launch shows it (the executable when there is no name)."""
        who = self.name or self.executable
        ns = (self.namespace or "").strip("/")
        return f"{ns}/{who}" if ns else who

    def ros_arguments(self) -> list[str]:
        out = ["--ros-args"]
        if self.name:
            out += ["-r", f"__node:={self.name}"]
        if self.namespace:
            out += ["-r", f"__ns:={self.namespace}"]
        for path in self.params_files:
            out += ["--params-file", path]
        for key, value in self.params:
            out += ["-p", f"{key}:={value if value != '' else chr(39) * 2}"]
        for a, b in self.remaps:
            out += ["-r", f"{a}:={b}"]
        return out + list(self.ros_args)

    def command(self, executable_path: str) -> list[str]:
        return [executable_path, *self.args, *self.ros_arguments()]


@dataclass(frozen=True)
class LaunchPlan:
    """What a launch file starts, with its arguments' final values."""

    file: Path
    arguments: Mapping[str, str]
    declared: tuple[Argument, ...]
    nodes: tuple[NodeProcess, ...] = field(default=())


def package_share(package: str = PACKAGE) -> Path:
    """share/<package> for `$(find-pkg-share)`: the ament index (a colcon install or a ROS
    install), else the source tree this module runs from (editable / symlink installs)."""
    if package == PACKAGE:
        here = Path(__file__).resolve().parents[2]
        if (here / "launch").is_dir() and (here / "config").is_dir():
            return here
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        share = Path(prefix) / "share" / package
        if prefix and (share / "package.xml").is_file():
            return share
    raise LaunchError(f"$(find-pkg-share {package}): package not found (AMENT_PREFIX_PATH)")


def find_launch_file(name: str) -> Path:
    """A path, or a file name in share/hydroarm/launch (as `ros2 launch hydroarm NAME`)."""
    path = Path(name)
    if path.is_file():
        return path.resolve()
    shipped = package_share() / "launch" / name
    if shipped.is_file():
        return shipped
    available = sorted(p.name for p in (package_share() / "launch").glob("*.launch.xml"))
    raise LaunchError(f"{name}: no such file, and not one of the shipped launch files "
                      f"({', '.join(available)})")


# ------------------------------------------------------------------------------ substitutions


def substitute(text: str, values: Mapping[str, str], where: str) -> str:
    """`text` with every `$(...)` replaced (nested ones first)."""
    out: list[str] = []
    i = 0
    while i < len(text):
        if text.startswith("$(", i):
            depth, j = 1, i + 2
            while j < len(text) and depth:
                if text.startswith("$(", j):
                    depth += 1
                    j += 2
                    continue
                if text[j] == ")":
                    depth -= 1
                j += 1
            if depth:
                raise LaunchError(f"{where}: unclosed $( in {text!r}")
            inner = substitute(text[i + 2:j - 1], values, where)
            out.append(_evaluate(inner, values, where))
            i = j
        else:
            out.append(text[i])
            i += 1
    return "".join(out)


def _evaluate(expr: str, values: Mapping[str, str], where: str) -> str:
    kind, _, rest = expr.strip().partition(" ")
    words = rest.split()
    if kind == "var" and len(words) == 1:
        if words[0] not in values:
            raise LaunchError(f"{where}: $(var {words[0]}): no such argument")
        return values[words[0]]
    if kind == "find-pkg-share" and len(words) == 1:
        return str(package_share(words[0]))
    if kind == "env" and len(words) in (1, 2):
        value = os.environ.get(words[0], words[1] if len(words) == 2 else None)
        if value is None:
            raise LaunchError(f"{where}: $(env {words[0]}): not set and no default")
        return value
    raise LaunchError(f"{where}: $({expr}) is not in hydroarm-launch's subset "
                      "(var, find-pkg-share, env)")


def _condition(element: ET.Element, values: Mapping[str, str], where: str) -> bool:
    """False when the element's `if` is false or its `unless` is true."""
    for attr, want in (("if", True), ("unless", False)):
        raw = element.get(attr)
        if raw is None:
            continue
        value = substitute(raw, values, where).strip().lower()
        if value not in _TRUE + _FALSE:
            raise LaunchError(f"{where}: {attr}={raw!r} is {value!r}, expected true or false")
        if (value in _TRUE) != want:
            return False
    return True


# ------------------------------------------------------------------------------ parsing


class _Reader:
    def __init__(self, on_include: Callable[[Path], None] | None = None) -> None:
        self.nodes: list[NodeProcess] = []
        self.on_include = on_include

    def read(self, path: Path, given: Mapping[str, str], inherited: Mapping[str, str],
             depth: int = 0) -> tuple[dict[str, str], list[Argument]]:
        if depth > 8:
            raise LaunchError(f"{path}: includes nested more than 8 deep")
        try:
            root = ET.parse(path).getroot()
        except (OSError, ET.ParseError) as err:
            raise LaunchError(f"{path}: {err}") from None
        if root.tag != "launch":
            raise LaunchError(f"{path}: the root element is <{root.tag}>, expected <launch>")
        values = dict(inherited)
        declared: list[Argument] = []
        self._children(root, path, values, given, declared, depth)
        unknown = sorted(set(given) - {a.name for a in declared})
        if depth == 0 and unknown:
            names = ", ".join(a.name for a in declared)
            raise LaunchError(f"{path.name}: unknown argument(s) {', '.join(unknown)} "
                              f"(this file takes: {names})")
        return values, declared

    def _children(self, parent: ET.Element, path: Path, values: dict[str, str],
                  given: Mapping[str, str], declared: list[Argument], depth: int) -> None:
        for el in parent:
            if not isinstance(el.tag, str):  # a comment
                continue
            where = f"{path.name}:<{el.tag}>"
            if el.tag == "arg":
                self._arg(el, where, values, given, declared)
            elif not _condition(el, values, where):
                continue
            elif el.tag == "group":
                self._check_attrs(el, {"if", "unless", "scoped", "forwarding"}, where)
                self._children(el, path, values, given, declared, depth)
            elif el.tag == "include":
                self._include(el, path, values, depth, where)
            elif el.tag == "node":
                self.nodes.append(self._node(el, values, where))
            else:
                raise LaunchError(f"{where} is not in hydroarm-launch's subset (arg, group, "
                                  "include, node; docs/nodes.md)")

    @staticmethod
    def _check_attrs(el: ET.Element, allowed: set[str], where: str) -> None:
        extra = sorted(set(el.attrib) - allowed)
        if extra:
            raise LaunchError(f"{where}: attribute(s) {', '.join(extra)} not supported")

    def _arg(self, el: ET.Element, where: str, values: dict[str, str],
             given: Mapping[str, str], declared: list[Argument]) -> None:
        self._check_attrs(el, {"name", "default", "description"}, where)
        name = el.get("name")
        if not name:
            raise LaunchError(f"{where}: an <arg> needs a name")
        default = el.get("default")
        declared.append(Argument(name, default, el.get("description", "")))
        if name in given:
            values[name] = given[name]
        elif default is not None:
            values[name] = substitute(default, values, where)
        elif name not in values:
            raise LaunchError(f"{where}: argument {name!r} is required (give {name}:=VALUE)")

    def _include(self, el: ET.Element, path: Path, values: dict[str, str], depth: int,
                 where: str) -> None:
        self._check_attrs(el, {"file", "if", "unless"}, where)
        raw = el.get("file")
        if not raw:
            raise LaunchError(f"{where}: an <include> needs a file")
        target = Path(substitute(raw, values, where))
        if not target.is_absolute():
            target = path.parent / target
        given: dict[str, str] = {}
        for child in el:
            if not isinstance(child.tag, str):
                continue
            if child.tag != "arg" or child.get("name") is None or child.get("value") is None:
                raise LaunchError(f"{where}: only <arg name= value=/> inside <include>")
            given[child.get("name", "")] = substitute(child.get("value", ""), values, where)
        if self.on_include is not None:
            self.on_include(target)
        self.read(target, given, values, depth + 1)

    def _node(self, el: ET.Element, values: Mapping[str, str], where: str) -> NodeProcess:
        self._check_attrs(el, _NODE_ATTRS, where)

        def attr(name: str) -> str | None:
            raw = el.get(name)
            return None if raw is None else substitute(raw, values, where)

        pkg, exe = attr("pkg"), attr("exec")
        if not pkg or not exe:
            raise LaunchError(f"{where}: a <node> needs pkg and exec")
        ns = attr("namespace")
        if ns is not None and ns and not ns.startswith("/"):
            ns = "/" + ns  # launch_ros makes a relative namespace absolute
        files: list[str] = []
        params: list[tuple[str, str]] = []
        remaps: list[tuple[str, str]] = []
        for child in el:
            if not isinstance(child.tag, str):
                continue
            cw = f"{where}<{child.tag}>"
            if child.tag == "param":
                if child.get("from") is not None:
                    self._check_attrs(child, {"from"}, cw)
                    files.append(substitute(child.get("from", ""), values, cw))
                elif child.get("name") is not None and child.get("value") is not None:
                    self._check_attrs(child, {"name", "value"}, cw)
                    params.append((substitute(child.get("name", ""), values, cw),
                                   substitute(child.get("value", ""), values, cw)))
                else:
                    raise LaunchError(f"{cw}: needs from=, or name= and value=")
            elif child.tag == "remap":
                self._check_attrs(child, {"from", "to"}, cw)
                a, b = child.get("from"), child.get("to")
                if a is None or b is None:
                    raise LaunchError(f"{cw}: needs from= and to=")
                remaps.append((substitute(a, values, cw), substitute(b, values, cw)))
            else:
                raise LaunchError(f"{cw} is not supported inside <node> (param, remap)")
        on_exit = attr("on_exit")
        if on_exit not in (None, "shutdown"):
            raise LaunchError(f"{where}: on_exit={on_exit!r}: only 'shutdown' is supported")
        return NodeProcess(pkg, exe, attr("name"), ns, tuple(files), tuple(params),
                           tuple(remaps), tuple((attr("args") or "").split()),
                           tuple((attr("ros_args") or "").split()), on_exit == "shutdown",
                           where)


def parse_arguments(items: Sequence[str]) -> dict[str, str]:
    """`name:=value` words (as `ros2 launch` takes them) into a mapping."""
    out: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition(":=")
        if not sep or not name:
            raise LaunchError(f"{item!r}: launch arguments are name:=value")
        out[name] = value
    return out


def load_plan(file: str | os.PathLike[str], arguments: Mapping[str, str] | None = None
              ) -> LaunchPlan:
    """Read a launch file (a path or a shipped name) with `name:=value` arguments."""
    path = find_launch_file(os.fspath(file))
    reader = _Reader()
    values, declared = reader.read(path, dict(arguments or {}), {})
    top = {a.name for a in declared}
    return LaunchPlan(path, {k: v for k, v in values.items() if k in top}, tuple(declared),
                      tuple(reader.nodes))
