"""Bounded, documented config fields shared by every swarmdeck config dataclass.

Each field carries its bounds and a one-line description in its metadata, so one declaration
serves validation (a bad value raises ``ValueError`` naming the field and the allowed range),
the command line's ``--set field=value``, and the JSON schema that the server's forms use.
This module is torch-free on purpose: the API process imports it without loading torch.
"""

import dataclasses
import math
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")


def spec(
    default: Any,
    doc: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    choices: tuple[str, ...] | None = None,
) -> Any:
    """Declare a config field with its default, its inclusive bounds and a description."""
    return dataclasses.field(
        default=default, metadata={"doc": doc, "lo": lo, "hi": hi, "choices": choices}
    )


def _type_name(kind: type) -> str:
    return {bool: "boolean", int: "integer", float: "number", str: "string"}[kind]


def _range_text(meta: Mapping[str, Any]) -> str:
    if meta.get("choices"):
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is not None and hi is not None:
        return f"in [{lo}, {hi}]"
    if lo is not None:
        return f">= {lo}"
    if hi is not None:
        return f"<= {hi}"
    return "any value"


def check_value(owner: str, name: str, kind: type, meta: Mapping[str, Any], value: Any) -> Any:
    """Return ``value`` converted to ``kind`` (int -> float only), or raise naming the field."""
    where = f"{owner}.{name}"
    allowed = f"{_type_name(kind)} {_range_text(meta)}"
    if kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where}: expected a boolean, got {value!r}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ValueError(f"{where}: expected {allowed}, got {value!r}")
        if meta.get("choices") and value not in meta["choices"]:
            raise ValueError(f"{where}: expected {allowed}, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where}: expected {allowed}, got {value!r}")
    if kind is int:
        if not isinstance(value, int):
            raise ValueError(f"{where}: expected {allowed}, got {value!r}")
    else:
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"{where}: expected a finite {allowed}, got {value!r}")
    lo, hi = meta.get("lo"), meta.get("hi")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f"{where}: expected {allowed}, got {value!r}")
    return value


def field_types(cls: type) -> dict[str, type]:
    """The declared type of every field of a config dataclass."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def validate_fields(obj: Any) -> None:
    """Check every field of a config dataclass instance against its declared type and bounds."""
    owner = type(obj).__name__
    types = field_types(type(obj))
    for f in dataclasses.fields(obj):
        checked = check_value(owner, f.name, types[f.name], f.metadata, getattr(obj, f.name))
        object.__setattr__(obj, f.name, checked)


def with_overrides(base: T, overrides: Mapping[str, Any]) -> T:
    """A copy of ``base`` with ``overrides`` applied; an unknown field is an error."""
    names = {f.name for f in dataclasses.fields(base)}  # type: ignore[arg-type]
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(
            f"{type(base).__name__}: unknown field(s) {', '.join(unknown)}; "
            f"known fields: {', '.join(sorted(names))}"
        )
    return dataclasses.replace(base, **dict(overrides))  # type: ignore[type-var]


def parse_assignment(text: str, types: Mapping[str, type]) -> tuple[str, Any]:
    """Parse a command-line ``field=value`` into the field's declared type."""
    if "=" not in text:
        raise ValueError(f"expected field=value, got {text!r}")
    name, raw = text.split("=", 1)
    name = name.strip()
    if name not in types:
        raise ValueError(f"unknown field {name!r}; known fields: {', '.join(sorted(types))}")
    kind = types[name]
    raw = raw.strip()
    try:
        if kind is bool:
            lowered = raw.lower()
            if lowered not in ("true", "false", "1", "0"):
                raise ValueError
            return name, lowered in ("true", "1")
        if kind is int:
            return name, int(raw)
        if kind is float:
            return name, float(raw)
    except ValueError:
        raise ValueError(f"{name}: expected a {_type_name(kind)}, got {raw!r}") from None
    return name, raw


def json_schema(cls: type, defaults: Any | None = None) -> dict[str, Any]:
    """A JSON schema (draft 2020-12 subset) of a config dataclass: types, bounds, descriptions."""
    types = field_types(cls)
    instance = defaults if defaults is not None else cls()
    properties: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        prop: dict[str, Any] = {
            "type": _type_name(types[f.name]),
            "default": getattr(instance, f.name),
            "description": f.metadata.get("doc", ""),
        }
        if f.metadata.get("lo") is not None:
            prop["minimum"] = f.metadata["lo"]
        if f.metadata.get("hi") is not None:
            prop["maximum"] = f.metadata["hi"]
        if f.metadata.get("choices"):
            prop["enum"] = list(f.metadata["choices"])
        properties[f.name] = prop
    return {
        "title": cls.__name__,
        "type": "object",
        "properties": properties,
        "additionalProperties": False,
    }
