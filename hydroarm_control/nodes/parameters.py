"""The nodes' parameters from one schema (config/parameters.yaml), as generate_parameter_library
does for C++ nodes: each node's declarations (type, default, description, range, read-only),
their checks at start-up and on a run-time set, and docs/nodes.md's parameter tables all come
from the schema's entries.

    schema = load_schema()                      # parsed and checked once (ConfigError if bad)
    specs = schema.specs("planner", cfg)        # ParamSpecs for nodes.common.declare_parameters
    schema.markdown_table("planner")            # the docs table (scripts/node_parameters_doc.py)

Defaults written `{cfg: <key>}` take config/hydroarm.yaml's value through the validated
`HydroarmConfig` (the key's unit suffix converts it from SI: `q_f_lpm` is `hydraulics.q_f` in
L/min), so the config stays the one source of truth for them and is loaded once per node.
No rclpy here: `ParamSpec.descriptor()` builds the rcl_interfaces message only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from hydroarm_control.model.config import LPM, MPA, config_dir
from hydroarm_control.model.errors import ConfigError, HydroarmError

if TYPE_CHECKING:
    from rcl_interfaces.msg import ParameterDescriptor

    from hydroarm_control.model.config import HydroarmConfig

SCHEMA_NAME = "parameters.yaml"


class InvalidParameterValue(HydroarmError, ValueError):
    """A parameter value a check refused; `expected` says what would do."""

    def __init__(self, expected: str) -> None:
        self.expected = expected
        super().__init__(expected)


class ParameterError(ConfigError):
    """A node parameter holds a bad value: names the parameter, the value and the expectation."""

    def __init__(self, node: str, name: str, value: object, expected: str) -> None:
        super().__init__(name, value, expected, source=f"node {node} parameter")


# ------------------------------------------------------------------------------------------
# One parameter


@dataclass(frozen=True)
class ParamSpec:
    """One declared parameter. `lo`/`hi` give a range (FloatingPointRange / IntegerRange for
    scalars, checked per element for arrays); `length` fixes an array's length; `choices` a
    string's allowed values."""

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    length: int | None = None
    choices: Sequence[str] | None = None
    read_only: bool = True
    dynamic: bool = False  # several types allowed (validated by `validate`)
    # extra check/convert; raises InvalidParameterValue(expected)
    validate: Callable[[Any], Any] | None = None

    def descriptor(self) -> ParameterDescriptor:
        from rcl_interfaces.msg import (
            FloatingPointRange,
            IntegerRange,
            ParameterDescriptor,
            ParameterType,
        )

        d = ParameterDescriptor(description=self.description, read_only=self.read_only,
                                dynamic_typing=self.dynamic)
        if self.validate is validate_strings:  # an empty default does not say its type
            d.type = ParameterType.PARAMETER_STRING_ARRAY
        extra = []
        if self.choices is not None:
            extra.append(f"one of: {', '.join(self.choices)}")
        if self.length is not None:
            extra.append(f"{self.length} values")
        if extra:
            d.additional_constraints = "; ".join(extra)
        if isinstance(self.default, bool) or self.lo is None or self.hi is None:
            return d
        if isinstance(self.default, float):
            d.floating_point_range = [FloatingPointRange(from_value=float(self.lo),
                                                         to_value=float(self.hi), step=0.0)]
        elif isinstance(self.default, int):
            d.integer_range = [IntegerRange(from_value=int(self.lo), to_value=int(self.hi),
                                            step=1)]
        elif self.length is None and isinstance(self.default, (list, tuple)):
            d.additional_constraints = (d.additional_constraints + "; " if
                                        d.additional_constraints else "") + \
                f"each in [{self.lo}, {self.hi}]"
        return d

    def expected(self) -> str:
        if self.choices is not None:
            return f"one of {', '.join(self.choices)}"
        kind = _kind(self.default)
        if self.lo is not None or self.hi is not None:
            lo = "-inf" if self.lo is None else f"{self.lo:g}"
            hi = "inf" if self.hi is None else f"{self.hi:g}"
            kind += f" in [{lo}, {hi}]"
        if self.length is not None:
            kind = f"{self.length} values, each {kind}"
        return kind

    def check(self, value: Any) -> Any:
        """The validated value (floats for float parameters); InvalidParameterValue if bad."""
        if self.validate is not None:
            return self.validate(value)
        if isinstance(self.default, bool):
            if not isinstance(value, bool):
                raise InvalidParameterValue("true or false")
            return value
        if isinstance(self.default, str):
            if not isinstance(value, str) or not value:
                raise InvalidParameterValue("a non-empty string")
            if self.choices is not None and value not in self.choices:
                raise InvalidParameterValue(self.expected())
            return value
        if isinstance(self.default, (list, tuple)):
            if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
                raise InvalidParameterValue(self.expected())
            items = [self._number(v) for v in value]
            if self.length is not None and len(items) != self.length:
                raise InvalidParameterValue(self.expected())
            return items
        return self._number(value)

    def coerce(self, value: Any) -> Any | None:
        """`value` as this parameter's type where only the number type differs (an integer
        given for a floating-point parameter: `-p start_time_s:=10`), else None."""
        if isinstance(self.default, float) and isinstance(value, int) and \
                not isinstance(value, bool):
            return float(value)
        if isinstance(self.default, (list, tuple)) and self.default and \
                isinstance(self.default[0], float) and isinstance(value, (list, tuple)) and \
                all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
            return [float(x) for x in value]
        return None

    def _number(self, value: Any) -> float | int:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InvalidParameterValue(self.expected())
        integer = isinstance(self.default, int) and not isinstance(self.default, bool)
        if integer and isinstance(value, float):
            raise InvalidParameterValue(self.expected())
        x: float | int = value if integer else float(value)
        if not math.isfinite(float(x)):
            raise InvalidParameterValue(self.expected())
        if (self.lo is not None and x < self.lo) or (self.hi is not None and x > self.hi):
            raise InvalidParameterValue(self.expected())
        return x


def _kind(default: Any) -> str:
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, int):
        return "an integer"
    if isinstance(default, float):
        return "a number"
    if isinstance(default, str):
        return "a string"
    if isinstance(default, (list, tuple)):
        return "a number"
    return type(default).__name__


# ------------------------------------------------------------------------------------------
# Named checks the schema refers to (`validate:`)


def validate_prefix(value: Any) -> str:
    if not isinstance(value, str) or (value and (not value.startswith("/") or " " in value)):
        raise InvalidParameterValue("empty, or the node's namespace (the parameter is retired)")
    return value.rstrip("/") or ("/" if value else "")


def validate_path(value: Any) -> str:
    if not isinstance(value, str):
        raise InvalidParameterValue("a file path (empty: the shipped config)")
    return value


def validate_text(value: Any) -> str:
    """Any string, the empty one included (its meaning is the parameter's)."""
    if not isinstance(value, str):
        raise InvalidParameterValue("a string")
    return value


def validate_strings(value: Any) -> list[str]:
    """A list of strings (topic names), the empty list included."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or \
            not all(isinstance(v, str) for v in value):
        raise InvalidParameterValue("a list of strings")
    return list(value)


DEFAULT_CHAIN_SUBSCRIBERS = 4  # wait_for_subscribers true: planner, optimizer, controller and
# one recorder


def validate_subscribers(value: Any) -> int:
    if isinstance(value, bool):
        return DEFAULT_CHAIN_SUBSCRIBERS if value else 0
    if isinstance(value, int) and 0 <= value <= 1000:
        return value
    raise InvalidParameterValue("an integer in [0, 1000] or true/false (true: 4)")


VALIDATORS: Mapping[str, Callable[[Any], Any]] = {
    "prefix": validate_prefix, "path": validate_path, "subscribers": validate_subscribers,
    "text": validate_text, "strings": validate_strings}


def _resolution_methods() -> list[str]:
    from hydroarm_control.resolution import methods

    return list(methods())


# Choices only known at run time (`choices: {registry: ...}`): name -> the names, in order.
REGISTRIES: Mapping[str, Callable[[], list[str]]] = {"resolution_methods": _resolution_methods}


# ------------------------------------------------------------------------------------------
# Defaults from config/hydroarm.yaml


# A config key's unit suffix -> the conversion of the SI value in HydroarmConfig (longest first).
_FROM_SI: tuple[tuple[str, Callable[[float], float]], ...] = (
    ("_rad_s", lambda v: v), ("_m_s", lambda v: v), ("_lpm", lambda v: v / LPM),
    ("_mpa", lambda v: v / MPA), ("_deg", math.degrees), ("_ms", lambda v: v * 1e3),
    ("_s", lambda v: v), ("_m", lambda v: v),
)
_ALIASES = {"arm.base_frame": "base_frame"}  # keys whose HydroarmConfig field sits elsewhere


def config_value(cfg: HydroarmConfig, key: str) -> Any:
    """The value config/hydroarm.yaml's `key` has after loading, in the key's unit: the
    validated field of `cfg` (SI), converted by the key's suffix (`q_f_lpm`: L/min)."""
    path = _ALIASES.get(key, key).split(".")
    node: Any = cfg
    for part in path[:-1]:
        node = getattr(node, part)
    last = path[-1]
    if hasattr(node, last):
        return _plain(getattr(node, last))
    for suffix, convert in _FROM_SI:
        if last.endswith(suffix) and hasattr(node, last[: -len(suffix)]):
            value = getattr(node, last[: -len(suffix)])
            if isinstance(value, (tuple, list)):
                return [convert(v) for v in value]
            return convert(value)
    raise ConfigError(key, None, "a key of config/hydroarm.yaml", source=SCHEMA_NAME)


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


# ------------------------------------------------------------------------------------------
# The schema


@dataclass(frozen=True)
class Entry:
    """One parameter of one node as the schema gives it (before the config is applied)."""

    name: str
    default: Any  # a value, or {"cfg": key, "inverse": bool}
    description: str
    range: tuple[float, float] | None = None
    length: int | str | None = None  # or "joints"
    choices: tuple[str, ...] | str | None = None  # or a REGISTRIES name
    validate: str | None = None
    dynamic: bool = False
    read_only: bool = True
    doc: str = ""
    range_doc: str = ""
    shared: str | None = None  # the `shared` entry this one is


_KEYS = frozenset({"default", "description", "range", "length", "choices", "validate",
                   "dynamic", "read_only", "doc", "range_doc"})


def _entry(name: str, raw: Any, where: str, shared: str | None = None) -> Entry:
    if not isinstance(raw, Mapping):
        raise ConfigError(where, raw, "a mapping of the parameter's schema", source=SCHEMA_NAME)
    unknown = set(raw) - _KEYS
    if unknown:
        raise ConfigError(where, sorted(unknown), f"only {', '.join(sorted(_KEYS))}",
                          source=SCHEMA_NAME)
    if "default" not in raw or not isinstance(raw.get("description"), str):
        raise ConfigError(where, dict(raw), "a default and a description", source=SCHEMA_NAME)
    default = raw["default"]
    if isinstance(default, Mapping) and not (
            (set(default) <= {"cfg", "inverse"} and isinstance(default.get("cfg"), str))
            or (set(default) == {"bridge"} and isinstance(default.get("bridge"), str))):
        raise ConfigError(f"{where}.default", default, "a value, {cfg: key} or {bridge: key}",
                          source=SCHEMA_NAME)
    span = raw.get("range")
    if span is not None and not (isinstance(span, list) and len(span) == 2
                                 and all(isinstance(v, (int, float)) for v in span)
                                 and span[0] <= span[1]):
        raise ConfigError(f"{where}.range", span, "[lo, hi] with lo <= hi", source=SCHEMA_NAME)
    choices = raw.get("choices")
    if isinstance(choices, Mapping):
        registry = choices.get("registry")
        if registry not in REGISTRIES:
            raise ConfigError(f"{where}.choices", choices,
                              f"a list or {{registry: {', '.join(REGISTRIES)}}}",
                              source=SCHEMA_NAME)
        choices = str(registry)
    elif choices is not None:
        choices = tuple(str(c) for c in choices)
    validate = raw.get("validate")
    if validate is not None and validate not in VALIDATORS:
        raise ConfigError(f"{where}.validate", validate, f"one of {', '.join(VALIDATORS)}",
                          source=SCHEMA_NAME)
    length = raw.get("length")
    if length is not None and length != "joints" and not isinstance(length, int):
        raise ConfigError(f"{where}.length", length, "an integer or joints", source=SCHEMA_NAME)
    return Entry(name, default, " ".join(raw["description"].split()),
                 None if span is None else (span[0], span[1]), length, choices, validate,
                 bool(raw.get("dynamic", False)), bool(raw.get("read_only", True)),
                 " ".join(str(raw.get("doc", "")).split()), str(raw.get("range_doc", "")),
                 shared)


@dataclass(frozen=True)
class Schema:
    """Every node's parameters in declaration order (config/parameters.yaml)."""

    nodes: Mapping[str, tuple[Entry, ...]]
    source: str = SCHEMA_NAME
    shared: Mapping[str, Entry] = field(default_factory=dict)
    _first: Mapping[str, str] = field(default_factory=dict)  # shared name -> its first node

    def entries(self, node: str) -> tuple[Entry, ...]:
        try:
            return self.nodes[node]
        except KeyError:
            raise ConfigError("nodes", node, f"one of {', '.join(self.nodes)}",
                              source=self.source) from None

    def specs(self, node: str, cfg: HydroarmConfig | None,
              bridge: Mapping[str, Any] | None = None) -> list[ParamSpec]:
        """The node's ParamSpecs, defaults taken from `cfg` (the node's loaded config) and, for
        `{bridge: key}`, from `bridge` (config/bridge.yaml's hardware_bridge section)."""
        return [self.spec(e, cfg, bridge) for e in self.entries(node)]

    def shared_spec(self, name: str, cfg: HydroarmConfig | None = None) -> ParamSpec:
        """A `shared` entry's ParamSpec, for a node whose other parameters come elsewhere."""
        entry = self.shared.get(name)
        if entry is None:
            raise ConfigError("shared", name, f"one of {', '.join(self.shared)}",
                              source=self.source)
        return self.spec(entry, cfg)

    def spec(self, e: Entry, cfg: HydroarmConfig | None,
             bridge: Mapping[str, Any] | None = None) -> ParamSpec:
        default = e.default
        if isinstance(default, Mapping) and "bridge" in default:
            if bridge is None or default["bridge"] not in bridge:
                raise ConfigError(e.name, default, "a key of config/bridge.yaml's "
                                  "hardware_bridge section", source=self.source)
            default = bridge[default["bridge"]]
            if e.range is not None and isinstance(e.range[0], float) and \
                    isinstance(default, int) and not isinstance(default, bool):
                default = float(default)  # a float parameter written 2 in the file
        elif isinstance(default, Mapping):
            if cfg is None:
                raise ConfigError(e.name, default, "a config to take the default from",
                                  source=self.source)
            default = config_value(cfg, default["cfg"])
            if e.default.get("inverse"):
                default = 1.0 / default
        length = len(cfg.joints) if e.length == "joints" and cfg is not None else e.length
        if isinstance(length, str):
            raise ConfigError(e.name, length, "a config to count the joints of",
                              source=self.source)
        choices: Sequence[str] | None
        if isinstance(e.choices, str):
            choices = sorted(REGISTRIES[e.choices]())
        else:
            choices = e.choices
        lo, hi = (None, None) if e.range is None else e.range
        if isinstance(default, float) or (isinstance(default, list) and default
                                          and isinstance(default[0], float)):
            lo = None if lo is None else float(lo)
            hi = None if hi is None else float(hi)
        return ParamSpec(e.name, default, e.description, lo=lo, hi=hi,
                         length=length, choices=choices, read_only=e.read_only,
                         dynamic=e.dynamic,
                         validate=None if e.validate is None else VALIDATORS[e.validate])

    # ---- docs ------------------------------------------------------------------------------

    def markdown_table(self, node: str) -> str:
        """docs/nodes.md's table of `node`: parameter | default | range | meaning."""
        rows = ["| parameter | default | range | meaning |", "|---|---|---|---|"]
        for e in self.entries(node):
            first = self._first.get(e.shared or "", node)
            if e.shared is not None and first != node:
                meaning = f"See {first}."
            else:
                meaning = e.description + (f" {e.doc}" if e.doc else "")
            meaning = meaning.replace("|", "\\|")  # a cell's own bars (|v|) are not columns
            rows.append(f"| `{e.name}` | {_default_doc(e)} | {_range_doc(e)} | {meaning} |")
        return "\n".join(rows)


def _number_doc(x: float) -> str:
    """A number as the docs write it: 0.05, 600, 1e-4, 1e9."""
    if x != 0 and (abs(x) < 1e-3 or abs(x) >= 1e6):
        mantissa, exponent = f"{x:.6e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    return f"{x:g}"


def _default_doc(e: Entry) -> str:
    d = e.default
    if isinstance(d, Mapping) and "bridge" in d:
        return f"(bridge {d['bridge']})"
    if isinstance(d, Mapping):
        text = f"(cfg {d['cfg']})"
        return f"1 / {text}" if d.get("inverse") else text
    if isinstance(d, bool):
        return "true" if d else "false"
    if isinstance(d, str):
        return d if d else '""'
    if isinstance(d, (int, float)):
        return _number_doc(d)
    if isinstance(d, list):
        return "[" + ", ".join(str(v) for v in d) + "]"
    return str(d)


def _range_doc(e: Entry) -> str:
    if e.range_doc:
        return e.range_doc
    if isinstance(e.choices, str):
        return "registered names: " + ", ".join(sorted(REGISTRIES[e.choices]()))
    if e.choices is not None:
        return ", ".join(e.choices)
    if e.validate is None and isinstance(e.default, bool):
        return "true, false"
    if e.range is None:
        return ""
    span = f"[{_number_doc(e.range[0])}, {_number_doc(e.range[1])}]"
    if e.length is not None:
        return f"{e.length} values in {span}"
    return span


def schema_path() -> Path:
    return config_dir() / SCHEMA_NAME


def parse_schema(data: Any, source: str = SCHEMA_NAME) -> Schema:
    """The schema of a loaded YAML document (ConfigError naming the key if malformed)."""
    if not isinstance(data, Mapping) or not isinstance(data.get("nodes"), Mapping):
        raise ConfigError("nodes", None, "a mapping of node name -> parameters", source=source)
    shared_raw = data.get("shared") or {}
    shared = {name: _entry(name, raw, f"shared.{name}") for name, raw in shared_raw.items()}
    nodes: dict[str, tuple[Entry, ...]] = {}
    first: dict[str, str] = {}
    for node, params in data["nodes"].items():
        if not isinstance(params, Mapping):
            raise ConfigError(f"nodes.{node}", params, "a mapping of parameters", source=source)
        entries = []
        for name, raw in params.items():
            where = f"nodes.{node}.{name}"
            if isinstance(raw, Mapping) and set(raw) == {"shared"}:
                base = shared.get(raw["shared"])
                if base is None or base.name != name:
                    raise ConfigError(where, dict(raw), f"a shared entry named {name}",
                                      source=source)
                first.setdefault(name, node)
                entries.append(replace(base, shared=name))
            else:
                entries.append(_entry(name, raw, where))
        nodes[node] = tuple(entries)
    return Schema(nodes, source, shared, first)


def load_schema(path: str | Path | None = None) -> Schema:
    """config/parameters.yaml (or `path`), parsed and checked."""
    p = Path(path) if path is not None else schema_path()
    try:
        data = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise ConfigError("file", str(p), f"a readable YAML schema ({err})",
                          source=SCHEMA_NAME) from None
    return parse_schema(data, str(p))


def node_specs(node: str, cfg: HydroarmConfig | None,
               bridge: Mapping[str, Any] | None = None) -> list[ParamSpec]:
    """The ParamSpecs of `node` from the shipped schema, defaults from `cfg` (and `bridge`)."""
    return load_schema().specs(node, cfg, bridge)


# ------------------------------------------------------------------------------------------
# docs/nodes.md


_BEGIN = "<!-- parameters: {node} (generated from config/parameters.yaml: make params-doc) -->"
_END = "<!-- /parameters -->"


def render_docs(text: str, schema: Schema) -> str:
    """`text` (docs/nodes.md) with every node's parameter table, between its markers
    `<!-- parameters: NODE ... -->` and `<!-- /parameters -->`, generated from `schema`.
    ConfigError if a node of the schema has no markers or a marker names no node."""
    out = text
    for node in schema.nodes:
        begin = _BEGIN.format(node=node)
        start = out.find(begin)
        end = out.find(_END, start)
        if start < 0 or end < 0:
            raise ConfigError("docs/nodes.md", node, f"a table between {begin} and {_END}",
                              source=schema.source)
        out = out[:start] + begin + "\n" + schema.markdown_table(node) + "\n" + out[end:]
    marked = {line.split(":", 1)[1].split("(", 1)[0].strip()
              for line in out.splitlines() if line.startswith("<!-- parameters:")}
    unknown = marked - set(schema.nodes)
    if unknown:
        raise ConfigError("docs/nodes.md", sorted(unknown), "nodes of the schema",
                          source=schema.source)
    return out
