"""Imports point down only (issue 16 item 3; docs/DEVELOPING.md "Layers").

Every module of the five packages is given a layer below (longest matching prefix); its imports,
parsed with `ast` (also those inside functions and under TYPE_CHECKING: they are dependencies by
design all the same), may name modules of a lower tier, or of its own group. Two groups of one
tier are siblings that must not import each other: the simulator never imports the controller's
algorithms, the link neither, and so on. A failure lists every offending import with its file
and line, and which layers it crosses.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hydroarm_base", "hydroarm_msgs_py", "hydroarm_control", "hydroarm_link",
            "hydroarm_sim")

# Tiers from the bottom up; each maps group -> module prefixes. The most specific prefix wins.
TIERS: tuple[dict[str, tuple[str, ...]], ...] = (
    {"base": ("hydroarm_base",)},  # errors, units, typing, counters: dependency-free
    {"contract": ("hydroarm_msgs_py",)},  # topics, status, converters, QoS, UDP codec
    {"model": ("hydroarm_control.model",)},  # config, arm, cylinders (eqs 1-19)
    {  # the ROS-free libraries, side by side
        "control algorithms": (
            "hydroarm_control.resolution", "hydroarm_control.planning",
            "hydroarm_control.valve_control", "hydroarm_control.safety",
            "hydroarm_control.experiments.tasks",  # the task paths the planner and the runs use
        ),
        "simulator": ("hydroarm_sim",),  # the plant and its lock-step stepper
        "link": ("hydroarm_link",),  # the UDP link both ends share
        "bag storage": tuple(f"hydroarm_control.bags.{m}" for m in (
            "chunk_index", "decode", "encode", "errors", "export", "info", "metadata", "metrics",
            "progress", "reader", "recording", "recover", "replay", "schemas", "types",
            "writer")),
    },
    {  # the cores the node shells and the experiments drive
        "chain": ("hydroarm_control.chain",),
        "bridge": ("hydroarm_control.bridge",),
        "fake target": ("hydroarm_sim.fake_target",),
        "kinematic loop": ("hydroarm_control.kinematic_loop",),
    },
    {"optimum": ("hydroarm_control.optimum",)},  # whole-task optima along recorded paths
    {"bag analysis": ("hydroarm_control.bags",)},  # analyse, compare, plots (and the facade)
    {"experiments": ("hydroarm_control.experiments",)},
    {  # programs: rclpy node shells, launchers, command lines
        "programs": ("hydroarm_control.nodes", "hydroarm_control.launcher",
                     "hydroarm_control.bags.cli", "hydroarm_control.bags.__main__",
                     "hydroarm_sim.fake_target_main"),
    },
    {"package roots": ("hydroarm_control",)},  # the bare package (its __init__ imports nothing)
)

# Below the programs, the simulator and the link use nothing of the controller but its model
# (the shared arm, cylinders and config reader): whatever else they need is given to them (the
# fake target's PID) or lives lower down (hydroarm_base).
CONTROLLER = "hydroarm_control"
CONTROLLER_ALLOWED = {"hydroarm_sim": ("hydroarm_control.model",),
                      "hydroarm_link": ("hydroarm_control.model",)}


@dataclass(frozen=True)
class Layer:
    tier: int
    group: str


@dataclass(frozen=True)
class Violation:
    path: str
    line: int
    importer: str
    imported: str
    importer_layer: Layer
    imported_layer: Layer
    how: str  # "up", "sideways" or "into the controller"

    def __str__(self) -> str:
        a, b = self.importer_layer, self.imported_layer
        return (f"{self.path}:{self.line}: {self.importer} ({a.group}, tier {a.tier}) imports "
                f"{self.imported} ({b.group}, tier {b.tier}): {self.how}")


def layer_of(module: str) -> Layer | None:
    best: tuple[int, Layer] | None = None
    for tier, groups in enumerate(TIERS):
        for group, prefixes in groups.items():
            for prefix in prefixes:
                if module == prefix or module.startswith(prefix + "."):
                    if best is None or len(prefix) > best[0]:
                        best = (len(prefix), Layer(tier, group))
    return best[1] if best is not None else None


def module_name(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")


def all_modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def imported_modules(tree: ast.AST, importer: str, known: set[str]) -> list[tuple[int, str]]:
    """(line, module) of every import of the packages; `from pkg import sub` counts as pkg.sub
    when that is a module, relative imports are resolved against `importer`."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = importer.split(".")
                package = parts[:len(parts) - node.level] if importer in known else parts
                base = ".".join(package + ([base] if base else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                out.append((node.lineno, sub if sub in known else base))
    return sorted({(line, m) for line, m in out if m.split(".")[0] in PACKAGES})


def _how(importer: str, mine: Layer, imported: str, theirs: Layer) -> str | None:
    if theirs.tier > mine.tier:
        return "up"
    if theirs.tier == mine.tier and theirs.group != mine.group:
        return "sideways"
    allowed = CONTROLLER_ALLOWED.get(importer.split(".")[0])
    if (allowed is not None and mine.group != "programs" and imported.startswith(CONTROLLER + ".")
            and not any(imported == a or imported.startswith(a + ".") for a in allowed)):
        return "into the controller"
    return None


def violations(sources: dict[str, tuple[str, str]]) -> list[Violation]:
    """Upward and sideways imports among `sources` (module -> (path, source text))."""
    known = set(sources)
    found = []
    for importer, (path, text) in sorted(sources.items()):
        mine = layer_of(importer)
        assert mine is not None, f"{path}: no layer for {importer} (add it to TIERS)"
        for line, imported in imported_modules(ast.parse(text, path), importer, known):
            theirs = layer_of(imported)
            assert theirs is not None, f"{path}:{line}: no layer for {imported}"
            how = _how(importer, mine, imported, theirs)
            if how is not None:
                found.append(Violation(path, line, importer, imported, mine, theirs, how))
    return found


def _sources() -> dict[str, tuple[str, str]]:
    return {m: (str(p.relative_to(ROOT)), p.read_text(encoding="utf-8"))
            for m, p in all_modules().items()}


def test_every_module_has_a_layer() -> None:
    missing = sorted(m for m in all_modules() if layer_of(m) is None)
    assert not missing, f"modules without a layer (add them to TIERS): {missing}"


def test_imports_point_down_only() -> None:
    found = violations(_sources())
    assert not found, "imports against the layers:\n" + "\n".join(map(str, found))


def test_the_checker_sees_upward_sideways_and_controller_imports() -> None:
    """The check itself can fail: a model module importing a node helper (up), the plant
    importing the controller's PID (sideways), the contract importing the model's errors (up),
    the fake target importing the PID again (into the controller), each inside a function, as
    lazy imports hide."""
    sources = _sources()
    path, text = sources["hydroarm_control.model.arm"]
    sources["hydroarm_control.model.arm"] = (
        path, text + "\n\ndef _f():\n    from hydroarm_control.nodes.common import run_node\n")
    path, text = sources["hydroarm_sim.plant"]
    sources["hydroarm_sim.plant"] = (
        path, text + "\n\ndef _g():\n    from hydroarm_control.valve_control import JointPid\n")
    path, text = sources["hydroarm_msgs_py.convert"]
    sources["hydroarm_msgs_py.convert"] = (
        path, text + "\n\ndef _h():\n    from hydroarm_control.model import errors\n")
    path, text = sources["hydroarm_sim.fake_target"]
    sources["hydroarm_sim.fake_target"] = (
        path, text + "\n\ndef _i():\n    from hydroarm_control.valve_control import pid\n")
    found = {(v.importer, v.imported, v.how) for v in violations(sources)}
    assert found == {
        ("hydroarm_control.model.arm", "hydroarm_control.nodes.common", "up"),
        ("hydroarm_sim.plant", "hydroarm_control.valve_control", "sideways"),
        ("hydroarm_msgs_py.convert", "hydroarm_control.model.errors", "up"),
        ("hydroarm_sim.fake_target", "hydroarm_control.valve_control.pid", "into the controller"),
    }


def test_only_the_programs_and_the_qos_module_import_rclpy() -> None:
    """The ruff ban (TID251) in pyproject.toml says the same; this keeps it true where ruff is
    not run. hydroarm_msgs_py.qos turns the contract's QoS classes into rclpy profiles."""
    allowed = {"hydroarm_msgs_py.qos"}
    bad = []
    for module, (path, text) in _sources().items():
        layer = layer_of(module)
        if module in allowed or (layer is not None and layer.group == "programs"):
            continue
        for node in ast.walk(ast.parse(text, path)):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            bad += [f"{path}:{node.lineno}" for n in names if n.split(".")[0] == "rclpy"]
    assert not bad, f"rclpy imported outside the node shells: {bad}"


def test_no_import_is_wrapped_in_a_broad_except() -> None:
    """An import that fails is a broken install or a bug, not an optional feature: only
    ImportError (and narrower) may be caught around an import, never Exception (issue 16 item 3:
    bags/analysis.py once hid resolution.optimal this way)."""
    broad = {"Exception", "BaseException"}
    bad = []
    for _module, (path, text) in sorted(_sources().items()):
        for node in ast.walk(ast.parse(text, path)):
            if not isinstance(node, ast.Try) or not any(
                    isinstance(b, (ast.Import, ast.ImportFrom)) for b in node.body):
                continue
            for handler in node.handlers:
                caught = [] if handler.type is None else (
                    handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type])
                if handler.type is None or any(ast.unparse(c) in broad for c in caught):
                    bad.append(f"{path}:{handler.lineno}")
    assert not bad, f"imports wrapped in a broad except: {bad}"
