"""Message types of one bag, registered from the bag's own schemas.

A rosbag2 MCAP carries the definition of every recorded type (schema records: `ros2msg` text
with its dependencies after `===` lines, or `ros2idl`), so a bag of types hydroarm has never
heard of (test_msgs/msg/Arrays, a vendor's messages) can still be decoded. rosbag2's service
event topics (`pkg/srv/Name_Event`, whose schema is the .srv text) and empty definitions
(std_msgs/Empty) are understood as rosbag2 writes them. `BagTypes` parses
each topic's schema with rosbags' typesys into a typestore of its own (two schemas may define
one dependency differently: bags from two distros, a changed custom message) and falls back to
the ROS 2 Jazzy typestore only for a connection without a schema.

`columns(msgtype)` gives the CSV columns of a type from its definition, not from the values:
constants are not fields, a fixed-size array gets one column per element, a variable-length
sequence one column holding the list, so every row of a topic has the same columns.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from hydroarm_control.bags.errors import BagError
from hydroarm_control.bags.schemas import typestore as jazzy_typestore

Getter = Callable[[Any], Any]


@dataclass(frozen=True)
class Definition:
    """A connection's schema: rosbags' MessageDefinitionFormat name ("MSG", "IDL", "NONE")."""

    msgtype: str
    format: str
    text: str


_SEPARATOR = "=" * 80


def _service_event(defn: Definition) -> dict[str, Any] | None:
    """rosbag2 records service events (`pkg/srv/Name_Event`) with the .srv text as schema
    (request, `---`, response, then dependencies): build the event type rosidl generates,
    `service_msgs/ServiceEventInfo info, Name_Request[<=1] request, Name_Response[<=1]
    response`. None when the definition is not one."""
    from rosbags.interfaces import Nodetype
    from rosbags.typesys import get_types_from_msg

    m = re.fullmatch(r"(?P<pkg>[^/]+)/srv/(?P<name>.+)_Event", defn.msgtype)
    main, _, deps = defn.text.partition(_SEPARATOR)
    lines = main.splitlines()
    if m is None or "---" not in [ln.strip() for ln in lines]:
        return None
    cut = [ln.strip() for ln in lines].index("---")
    pkg, name = m.group("pkg"), m.group("name")
    dep_text = (_SEPARATOR + deps) if deps else ""
    types: dict[str, Any] = {}
    for part, body in (("Request", lines[:cut]), ("Response", lines[cut + 1:])):
        parsed = get_types_from_msg("\n".join(body) + "\n" + dep_text,
                                    f"{pkg}/msg/{name}_{part}")
        types.update(parsed)
        types[f"{pkg}/srv/{name}_{part}"] = types.pop(f"{pkg}/msg/{name}_{part}")
    jazzy = jazzy_typestore()
    for dep in ("service_msgs/msg/ServiceEventInfo", "builtin_interfaces/msg/Time"):
        types.setdefault(dep, jazzy.fielddefs[dep])
    types[defn.msgtype] = ([], [
        ("info", (Nodetype.NAME, "service_msgs/msg/ServiceEventInfo")),
        ("request", (Nodetype.SEQUENCE, ((Nodetype.NAME, f"{pkg}/srv/{name}_Request"), 1))),
        ("response", (Nodetype.SEQUENCE, ((Nodetype.NAME, f"{pkg}/srv/{name}_Response"), 1))),
    ])
    return types


def _parse(defn: Definition) -> dict[str, Any]:
    from rosbags.typesys import get_types_from_idl, get_types_from_msg

    if defn.format == "MSG":
        event = _service_event(defn)
        if event is not None:
            return event
        return dict(get_types_from_msg(defn.text, defn.msgtype))
    types: dict[str, Any] = {}
    sep = "=" * 80 + "\n"
    if defn.text.startswith(f"{sep}IDL: "):
        for part in defn.text.split(sep)[1:]:
            _, idl = part.split("\n", 1)
            types.update(get_types_from_idl(idl))
    else:
        types.update(get_types_from_idl(defn.text))
    return types


class BagTypes:
    """Per-type typestores built from a bag's schemas (module docstring)."""

    def __init__(self, definitions: Iterable[Definition], bag: str = "") -> None:
        from rosbags.typesys import Stores, get_typestore

        self.bag = bag
        self._stores: dict[str, Any] = {}
        self._errors: dict[str, str] = {}
        for defn in definitions:
            if defn.msgtype in self._stores or defn.msgtype in self._errors:
                continue
            # An empty ros2msg text is a message without fields (std_msgs/Empty).
            if defn.format == "MSG" or (defn.format == "IDL" and defn.text.strip()):
                try:
                    store = get_typestore(Stores.EMPTY)
                    types = _parse(defn)
                    store.register(types)
                    if _canonical(defn.msgtype) not in store.fielddefs:
                        raise BagError(f"the schema does not define {defn.msgtype}")
                    _check_defined(store, _canonical(defn.msgtype))
                    self._stores[defn.msgtype] = store
                    continue
                except Exception as err:  # noqa: BLE001 (rosbags raises several kinds)
                    reason = " ".join(str(err).split()) or type(err).__name__
                    self._errors[defn.msgtype] = f"its schema does not parse ({reason})"
            jazzy = jazzy_typestore()
            if defn.msgtype in jazzy.types:
                self._stores[defn.msgtype] = jazzy
                self._errors.pop(defn.msgtype, None)
            elif defn.msgtype not in self._errors:
                self._errors[defn.msgtype] = "the bag has no schema for it and it is not a " \
                    "standard ROS 2 Jazzy type"

    def store(self, msgtype: str) -> Any:
        """The typestore that defines `msgtype`; BagError saying why there is none."""
        store = self._stores.get(msgtype)
        if store is None:
            reason = self._errors.get(msgtype, "no topic of the bag has this type")
            raise BagError(f"{self.bag}: cannot decode {msgtype}: {reason}")
        return store

    def deserialize(self, raw: bytes | memoryview, msgtype: str) -> Any:
        try:
            return self.store(msgtype).deserialize_cdr(raw, _canonical(msgtype))
        except BagError:
            raise
        except Exception as err:  # noqa: BLE001 (rosbags SerdeError, struct errors, ...)
            raise BagError(f"{self.bag}: a {msgtype} message does not decode with the bag's "
                           f"schema ({type(err).__name__}: {err})") from err

    def columns(self, msgtype: str) -> list[tuple[str, Getter]]:
        """CSV columns of `msgtype`: (name, value getter), from the definition alone."""
        store = self.store(msgtype)
        return list(_columns(store, _canonical(msgtype), "", lambda m: m))


def _check_defined(store: Any, msgtype: str) -> None:
    """BagError naming the first type `msgtype` uses that the schema does not define."""
    from rosbags.interfaces import Nodetype

    todo, seen = [msgtype], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        if name not in store.fielddefs:
            raise BagError(f"it uses {name}, which the schema does not define")
        for _, (kind, spec) in store.fielddefs[name][1]:
            if kind == Nodetype.NAME:
                todo.append(spec)
            elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE) and spec[0][0] == Nodetype.NAME:
                todo.append(spec[0][1])


def _canonical(msgtype: str) -> str:
    """The typestore's name of a type: ROS 1 style `pkg/Name` is `pkg/msg/Name` there."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


def _columns(store: Any, msgtype: str, prefix: str, get: Getter) -> Iterable[tuple[str, Getter]]:
    from rosbags.interfaces import Nodetype

    _, fields = store.fielddefs[msgtype]
    for name, (kind, spec) in fields:
        col = f"{prefix}.{name}" if prefix else name

        def field(m: Any, name: str = name, get: Getter = get) -> Any:
            return getattr(get(m), name)

        if kind == Nodetype.NAME:
            yield from _columns(store, spec, col, field)
        elif kind == Nodetype.ARRAY:
            (sub_kind, sub_spec), length = spec
            for i in range(length):
                def item(m: Any, i: int = i, field: Getter = field) -> Any:
                    return field(m)[i]

                if sub_kind == Nodetype.NAME:
                    yield from _columns(store, sub_spec, f"{col}[{i}]", item)
                else:
                    def plain_item(m: Any, item: Getter = item) -> Any:
                        return _plain(item(m))

                    yield f"{col}[{i}]", plain_item
        elif kind == Nodetype.SEQUENCE:
            def as_json(m: Any, field: Getter = field) -> Any:
                return _json(field(m))

            yield col, as_json
        else:
            def plain(m: Any, field: Getter = field) -> Any:
                return _plain(field(m))

            yield col, plain


def _plain(value: Any) -> Any:
    """A CSV cell: numbers and strings as they are, messages and arrays as JSON-ready data."""
    if hasattr(value, "__dataclass_fields__"):
        return _json(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    return value


def _to_data(value: Any) -> Any:
    if hasattr(value, "__dataclass_fields__"):
        store_fields = [k for k in value.__dataclass_fields__ if k != "__msgtype__"
                        and not k.isupper()]
        return {k: _to_data(getattr(value, k)) for k in store_fields}
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_to_data(x) for x in value]
    return value


def _json(value: Any) -> str:
    import json

    return json.dumps(_to_data(value))
