"""tlroa_msgs as Cyclone DDS IDL types, derived at run time from msgs/msg/*.msg.

The `.msg` files are the one source of truth: this module parses them (the
same subset of the grammar the Rust drift test accepts) and builds
`cyclonedds.idl.IdlStruct` classes whose DDS type names are the ones rosidl
makes (`tlroa_msgs::msg::dds_::ConverterMeasurement_`). Their
`serialize()`/`deserialize()` produce and consume the same CDR (with the
`00 01 00 00` header) that ROS 2 and the Rust side put on the wire.

    from tlroa_idl import TYPES, to_jsonable
    M = TYPES["ConverterMeasurement"]
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

from cyclonedds.idl import make_idl_struct
from cyclonedds.idl import types as t

MSG_DIR = Path(
    os.environ.get("TLROA_MSG_DIR", Path(__file__).resolve().parents[2] / "msgs" / "msg")
)
PACKAGE = "tlroa_msgs"

_PRIMITIVES = {
    "bool": bool,
    "byte": t.uint8,
    "char": t.uint8,
    "int8": t.int8,
    "uint8": t.uint8,
    "int16": t.int16,
    "uint16": t.uint16,
    "int32": t.int32,
    "uint32": t.uint32,
    "int64": t.int64,
    "uint64": t.uint64,
    "float32": t.float32,
    "float64": t.float64,
    "string": str,
}


def _struct(pkg: str, name: str, fields: list[tuple[str, object]]) -> type:
    """An IdlStruct class with ROS 2's DDS type name."""
    return make_idl_struct(f"{name}_", f"{pkg}::msg::dds_::{name}_", dict(fields))


_BUILTIN = {
    "builtin_interfaces/Time": _struct(
        "builtin_interfaces", "Time", [("sec", t.int32), ("nanosec", t.uint32)]
    ),
    "builtin_interfaces/Duration": _struct(
        "builtin_interfaces", "Duration", [("sec", t.int32), ("nanosec", t.uint32)]
    ),
}


def parse_msg(path: Path) -> tuple[list[tuple[str, str]], dict[str, int]]:
    """(fields [(name, type)], constants {name: value}) of one .msg file."""
    fields, constants = [], {}
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        ty, _, rest = line.partition(" ")
        rest = rest.strip()
        if "=" in rest:
            cname, _, value = rest.partition("=")
            constants[cname.strip()] = int(value.strip(), 0)
        elif rest and " " not in rest:
            fields.append((rest, ty))
        else:
            raise ValueError(f"{path.name}:{n}: cannot parse {raw!r}")
    return fields, constants


def _build() -> tuple[dict[str, type], dict[str, list[tuple[str, str]]], dict[str, dict[str, int]]]:
    specs = {p.stem: parse_msg(p) for p in sorted(MSG_DIR.glob("*.msg"))}
    built: dict[str, type] = {}

    def resolve(ty: str):
        if ty.endswith("[]"):
            return t.sequence[resolve(ty[:-2])]
        if ty in _PRIMITIVES:
            return _PRIMITIVES[ty]
        if ty in _BUILTIN:
            return _BUILTIN[ty]
        name = ty.removeprefix(f"{PACKAGE}/")
        if name not in specs:
            raise ValueError(f"unknown type {ty}")
        return build(name)

    def build(name: str) -> type:
        if name not in built:
            fields, _ = specs[name]
            built[name] = _struct(PACKAGE, name, [(f, resolve(ty)) for f, ty in fields])
        return built[name]

    for name in specs:
        build(name)
    return (
        built,
        {k: v[0] for k, v in specs.items()},
        {k: v[1] for k, v in specs.items()},
    )


TYPES, FIELDS, CONSTANTS = _build()


def to_jsonable(value):
    """Dataclass → dict/list/scalars; NaN → None (as serde_json writes it)."""
    if dataclasses.is_dataclass(value):
        return {f.name: to_jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else value
    return value


def from_jsonable(name: str, obj: dict):
    """dict (as `to_jsonable` or serde_json makes it) → an instance of TYPES[name]."""

    def conv(ty: str, v):
        if ty.endswith("[]"):
            return [conv(ty[:-2], x) for x in v]
        if ty in _BUILTIN:
            return _BUILTIN[ty](**v)
        if ty in _PRIMITIVES:
            if v is None:
                return math.nan
            return _PRIMITIVES[ty](v) if _PRIMITIVES[ty] in (bool, str) else v
        return from_jsonable(ty.removeprefix(f"{PACKAGE}/"), v)

    return TYPES[name](**{f: conv(ty, obj[f]) for f, ty in FIELDS[name]})
