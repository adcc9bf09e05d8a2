"""The one base of every scenario section model: strict types, finite numbers, no unknown keys.

Every ``[section]`` model of a scenario (``Route``, ``ImuSection``, ``Gnss``, the
``[[faults]]``, ``TerrainConfig``, ``CameraConfig``, ``VisionConfig``, ``BaroConfig``,
``RadarAltimeterConfig``, ``FilterConfig``) inherits :class:`Section`, so the rules below
hold for all of them, and for any key a subsystem adds later, without a word in its field:

- strict types: a string or a boolean where a number is expected is refused
  (``width_px = "640"``, ``rate_hz = true``), as is a number where a boolean or a string is
  expected, and a float with a fraction (or any float) where an integer is expected;
  integers are accepted where a float is expected;
- finite numbers: NaN and +-infinity are refused in every float field, nested ones included;
- unknown keys are refused (``extra = "forbid"``); models are frozen.

TOML arrays arrive as Python lists; a field declared as a tuple (``tuple[float, float,
float]``) accepts them (strict pydantic would not).

:func:`describe_error` turns the first error of a :class:`pydantic.ValidationError` into
``key 'section.key': expected ... (got ...)`` words, used by the scenario loader and by
every place that validates user overrides.
"""

from __future__ import annotations

import types
import typing
from typing import Any

import pydantic
from pydantic import BaseModel, ConfigDict, model_validator

__all__ = ["Section", "describe_error", "format_loc"]


def _is_tuple_type(annotation) -> bool:
    return typing.get_origin(annotation) is tuple or annotation is tuple


def _arrays_to_tuples(annotation, value):
    """``value`` with lists turned into tuples where ``annotation`` (recursively) wants a tuple."""
    if not isinstance(value, list):
        return value
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _arrays_to_tuples(typing.get_args(annotation)[0], value)
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(annotation):
            if _is_tuple_type(arg) or typing.get_origin(arg) is list or typing.get_origin(arg) is typing.Annotated:
                out = _arrays_to_tuples(arg, value)
                if out is not value:
                    return out
        return value
    if _is_tuple_type(annotation):
        args = typing.get_args(annotation)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_arrays_to_tuples(args[0], v) for v in value)
        if args and len(args) == len(value):
            return tuple(_arrays_to_tuples(a, v) for a, v in zip(args, value))
        return tuple(value)  # wrong length: let the tuple validator say so
    if origin is list:
        args = typing.get_args(annotation)
        if args:
            out = [_arrays_to_tuples(args[0], v) for v in value]
            return value if all(a is b for a, b in zip(out, value)) else out
    return value


class Section(BaseModel):
    """Base of the scenario section models: strict, finite, closed (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _toml_arrays(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        out = None
        for name, field in cls.model_fields.items():
            key = field.alias or name
            if key in data and isinstance(data[key], list):
                v = _arrays_to_tuples(field.annotation, data[key])
                if v is not data[key]:
                    out = dict(data) if out is None else out
                    out[key] = v
        return data if out is None else out


#: pydantic error type -> what was expected, in words (the rest keep pydantic's message).
_EXPECTED = {
    "float_type": "expected a number",
    "float_parsing": "expected a number",
    "int_type": "expected an integer",
    "int_parsing": "expected an integer",
    "int_from_float": "expected an integer",
    "bool_type": "expected true or false",
    "bool_parsing": "expected true or false",
    "string_type": "expected a string",
    "finite_number": "expected a finite number (NaN and infinity are not allowed)",
    "tuple_type": "expected an array",
    "list_type": "expected an array",
    "dict_type": "expected a table",
    "model_type": "expected a table",
    "model_attributes_type": "expected a table",
    "datetime_type": "expected a TOML date-time with a time zone, e.g. 2018-09-13T08:00:00Z",
    "extra_forbidden": "unknown key",
    "missing": "required key is missing",
    "union_tag_not_found": "required key is missing",
}


def _walk(loc: tuple, data: Any):
    """(kept parts, index of the first union branch part or None) of ``loc`` over ``data``."""
    kept = []
    branch = None
    node = data
    for i, part in enumerate(loc):
        if isinstance(part, int):
            kept.append(part)
            node = node[part] if isinstance(node, (list, tuple)) and -len(node) <= part < len(node) else None
            continue
        part = str(part)
        is_tag = isinstance(node, dict) and part not in node and part == node.get("kind")
        if is_tag or not part.isidentifier() or (node is not None and not isinstance(node, dict)):
            branch = i if branch is None else branch  # a discriminator value or a union member such as 'list[str]'
            continue
        kept.append(part)
        node = node.get(part) if isinstance(node, dict) else None
    return kept, branch


def format_loc(loc: tuple, data: Any = None) -> str:
    """``('faults', 0, 'gnss_wave', 'c1_mps')`` -> ``faults[0].c1_mps``.

    Parts that are not keys of the input (a tagged union's tag, a union member's type name)
    are left out, found by walking ``data`` (the validated input) along ``loc``.
    """
    out = ""
    for part in _walk(loc, data)[0]:
        out += f"[{part}]" if isinstance(part, int) else ("." if out else "") + part
    return out


def _words(e: dict) -> str:
    kind = e["type"]
    msg = _EXPECTED.get(kind, e["msg"])
    if kind == "value_error":  # raised by a validator: "Value error, <text>"
        msg = e["msg"].removeprefix("Value error, ")
    elif kind == "union_tag_invalid":
        ctx = e.get("ctx", {})
        msg = f"unknown value {ctx.get('tag')!r} (expected one of {ctx.get('expected_tags', '?')})"
    elif kind == "union_tag_not_found":
        msg = "required key is missing"
    elif kind == "missing" and e["loc"] and isinstance(e["loc"][-1], int):
        msg = "array too short (this item is missing)"
    elif kind not in _EXPECTED and msg.startswith("Input should be "):
        msg = "expected " + msg.removeprefix("Input should be ")
    return msg


def describe_error(err: pydantic.ValidationError, data: Any = None, prefix: str = "") -> str:
    """``key 'a.b': expected a number (got '640')`` for the first error of ``err``.

    Parameters
    ----------
    err : the pydantic error
    data : the validated input (to leave union tags out of the key)
    prefix : prepended to the key, e.g. ``"vision."`` for a section validated alone
    """
    errors = err.errors()
    first = errors[0]
    _, branch = _walk(first["loc"], data)
    if branch is not None:
        # a value that fits no member of a union: one error per member. Report the deepest
        # (the member it nearly fitted), merging the words of members that fail at the same key
        same = [e for e in errors if tuple(e["loc"][:branch]) == tuple(first["loc"][:branch])]
        depth = max(len(_walk(e["loc"], data)[0]) for e in same)
        deepest = [e for e in same if len(_walk(e["loc"], data)[0]) == depth]
        first = deepest[0]
        words = []
        for e in deepest:
            if format_loc(e["loc"], data) == format_loc(first["loc"], data) and _words(e) not in words:
                words.append(_words(e))
        msg = " or ".join([words[0]] + [w.removeprefix("expected ") for w in words[1:]])
        errors = [e for e in errors if e not in same] + [first]
    else:
        msg = _words(first)
    kind = first["type"]
    key = prefix + format_loc(first["loc"], data)
    if kind in ("union_tag_invalid", "union_tag_not_found"):  # name the tag key itself
        key += "." + str(first.get("ctx", {}).get("discriminator", "kind")).strip("'")
    key = key.strip(".") or "(top level)"
    text = f"key '{key}': {msg}"
    if kind not in ("missing", "union_tag_not_found") and "input" in first and not isinstance(first["input"], dict):
        text += f" (got {first['input']!r})"
    more = len(errors) - 1
    if more:
        text += f" [and {more} more problem{'s' if more > 1 else ''}]"
    return text
