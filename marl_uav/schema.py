"""Strict loading of typed, frozen config dataclasses from YAML/dicts, and `--set` overrides.

Dataclasses are the schema; YAML holds values only. Unknown keys, wrong types and missing
required fields are errors that name the dotted path of the offending field. This module knows
nothing about the scenario: `marl_uav.config` and the trainer's config use it.
"""

from __future__ import annotations

import ast
import copy
import dataclasses
import difflib
import inspect
import json
import math
import re
import textwrap
import types
import typing
from collections.abc import Hashable, Mapping
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

import yaml

from marl_uav.files import write_text_atomic

T = TypeVar("T")
_FIELD_PREFIX = re.compile(r"^[a-z_][a-z0-9_.\[\]]*: ")


class ConfigError(ValueError):
    """A config value or key is wrong; the message names the field and what was expected."""


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Convert a YAML value to type `tp`, or raise ConfigError naming `where`."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin is typing.Union or origin is types.UnionType:
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(value, arg, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"{where}: {value!r} matches none of {_type_name(tp)} ({'; '.join(errors)})")
    if origin is typing.Literal:
        allowed = get_args(tp)
        if value not in allowed:
            raise ConfigError(f"{where}: {value!r} is not one of {list(allowed)}")
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping for {tp.__name__}, got {value!r}")
        return from_dict(tp, value, where)
    if origin is dict:
        key_tp, value_tp = get_args(tp) or (str, Any)
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        bad = [k for k in value if not isinstance(k, str)]
        if key_tp is str and bad:
            raise ConfigError(f"{where}: keys must be strings, got {bad[0]!r}")
        return {k: _convert(v, value_tp, f"{where}.{k}") for k, v in value.items()}
    if origin in (tuple,):
        args = get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}: {value!r}")
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{where}: expected true/false, got {value!r}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str):
            # YAML 1.1 reads `1e-3` (no dot) as a string; a float field takes it as the number.
            try:
                number = float(value)
            except ValueError:
                raise ConfigError(f"{where}: expected a number, got {value!r}") from None
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        else:
            number = float(value)
        if not math.isfinite(number):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
        return number
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise ConfigError(f"{where}: cannot read {value!r} as {_type_name(tp)}")


def _with_section(where: str, msg: str) -> str:
    """`msg` ("flight.speed_mps: …" or "seed: …") with the part of the dotted path `where`
    ("scenario.flight") that it does not already start with."""
    parts = where.split(".")
    for i in range(len(parts)):
        tail = ".".join(parts[i:])
        if msg.startswith(f"{tail}.") or msg.startswith(f"{tail}:"):
            return ".".join([*parts[:i], msg]) if i else msg
    return f"{where}.{msg}"


def unknown_keys_message(owner: str, unknown: list[str], accepted: list[str], where: str = "") -> str:
    """The one-line error for unknown keys: each with its nearest accepted key ("did you mean")
    when one is close, else the accepted keys listed."""
    prefix = f"{where}." if where else ""
    near = {k: difflib.get_close_matches(k, accepted, n=1, cutoff=0.6) for k in unknown}
    named = ", ".join(prefix + k + (f" (did you mean {prefix}{near[k][0]}?)" if near[k] else "") for k in unknown)
    if all(near.values()):
        return f"unknown config key(s) {named}"
    return f"unknown config key(s) {named}; {owner} accepts: {', '.join(accepted)}"


def from_dict(cls: type[T], data: Mapping[str, Any], where: str = "") -> T:
    """Build dataclass `cls` from `data`; unknown keys are errors naming them."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    hints = get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields), key=str)
    if unknown:
        raise ConfigError(unknown_keys_message(cls.__name__, [str(k) for k in unknown], sorted(fields), where))
    kwargs = {}
    for name, value in data.items():
        path = f"{where}.{name}" if where else name
        kwargs[name] = _convert(value, hints[name], path)
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        # A section's own check names its fields relative to it (`seed: …`): add the section's path.
        msg = str(exc)
        if where and _FIELD_PREFIX.match(msg):
            full = _with_section(where, msg)
            if full != msg:
                raise ConfigError(full) from None
        raise
    except TypeError as exc:
        raise ConfigError(f"{where or cls.__name__}: {exc}") from exc


def check_finite(obj: Any, where: str = "") -> None:
    """The one finiteness rule of the schema: every float of dataclass `obj` (nested dataclasses
    and tuples included) is finite, else ConfigError naming the field. `_convert` applies it to
    every value read from YAML or `--set`; the top-level configs call it in `__post_init__` so a
    config built in Python obeys it too."""
    for f in dataclasses.fields(obj):
        _check_finite_value(getattr(obj, f.name), f"{where}.{f.name}" if where else f.name)


def _check_finite_value(value: Any, where: str) -> None:
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"{where}: expected a finite number, got {value!r}")
    elif isinstance(value, (tuple, list)):
        for i, v in enumerate(value):
            _check_finite_value(v, f"{where}[{i}]")
    elif dataclasses.is_dataclass(value) and not isinstance(value, type):
        check_finite(value, where)


def to_dict(obj: Any) -> Any:
    """A dataclass as plain YAML/JSON-friendly values (tuples become lists)."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init}
    if isinstance(obj, (tuple, list)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def parse_override(text: str) -> tuple[list[str], Any]:
    """`a.b.c=value` -> (['a','b','c'], yaml-parsed value)."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.key=value")
    key, raw = text.split("=", 1)
    parts = key.strip().split(".")
    if not key.strip():
        raise ConfigError(f"--set {text!r}: empty key")
    if not all(p.strip() for p in parts):
        raise ConfigError(f"--set {text!r}: an empty part in the key {key.strip()!r}; expected section.key=value")
    parts = [p.strip() for p in parts]
    if not raw.strip():
        return parts, ""
    try:
        return parts, safe_yaml(raw)
    except yaml.YAMLError as exc:
        shown = text if len(text) <= 120 else text[:100] + f"… ({len(text)} characters)"
        raise ConfigError(f"--set {shown!r}: the value is not valid YAML ({_yaml_problem(exc)})") from None


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply `--set a.b=v` overrides to a nested dict (copied, not mutated)."""
    out = copy.deepcopy(data)
    for text in overrides:
        parts, value = parse_override(text)
        node = out
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"--set {text!r}: {part} is a value, not a section")
            node = child
        node[parts[-1]] = value
    return out


class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader, but a key given twice in one mapping is an error (PyYAML keeps the
    last one silently)."""


MAX_YAML_DEPTH = 100
"""The deepest nesting of lists / mappings a config may have (PyYAML's parser recurses per level;
a config is a few levels deep)."""


def safe_yaml(text: str) -> Any:
    """`text` parsed by the strict safe loader. Nesting deeper than `MAX_YAML_DEPTH` is a
    YAMLError (counted on the token stream first, so the recursive parser never overflows the
    stack); a key that is a list or a mapping is a YAMLError (not a TypeError)."""
    depth = 0
    for token in yaml.scan(text, Loader=yaml.SafeLoader):
        if isinstance(
            token,
            (
                yaml.FlowSequenceStartToken,
                yaml.FlowMappingStartToken,
                yaml.BlockMappingStartToken,
                yaml.BlockSequenceStartToken,
            ),
        ):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise yaml.constructor.ConstructorError(
                    None, None, f"nested more than {MAX_YAML_DEPTH} levels deep", token.start_mark
                )
        elif isinstance(token, (yaml.FlowSequenceEndToken, yaml.FlowMappingEndToken, yaml.BlockEndToken)):
            depth -= 1
    return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass


def _no_duplicate_keys(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if not isinstance(key, Hashable) or isinstance(key, (list, dict, set)):
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"a key must be a plain value (a name or a number), got a {type(key).__name__}",
                key_node.start_mark,
            )
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"key {key!r} is given twice", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _no_duplicate_keys)


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML error as one line: what and where (PyYAML's own message spans several lines)."""
    problem = getattr(exc, "problem", None) or getattr(exc, "context", None) or type(exc).__name__
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"{problem}{where}"


def read_yaml(path: str | Path) -> dict[str, Any]:
    """A YAML mapping from `path`; a missing file, bytes that are not UTF-8, malformed YAML, a
    key given twice or a non-mapping top level is a ConfigError naming the file."""
    path = Path(path)
    if not path.is_file():
        what = "is not a file" if path.exists() else "does not exist"
        raise ConfigError(f"config file {path} {what}")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {path}: not UTF-8 text (byte {exc.start})") from None
    try:
        data = safe_yaml(text) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"config file {path}: not valid YAML ({_yaml_problem(exc)})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: expected a mapping at the top level")
    return data


def read_json(path: str | Path, what: str = "JSON file") -> dict[str, Any]:
    """A JSON object from `path`; bytes that are not UTF-8, malformed JSON or a top level that is
    not an object is a ConfigError naming the file and `what` it should have been."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a {what}: not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not a {what}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: not a {what}: expected a JSON object at the top level")
    return data


def load(cls: type[T], path: str | Path | None = None, overrides: list[str] | None = None) -> T:
    """Load `cls` from a YAML file (or defaults) with `--set` overrides applied."""
    data = read_yaml(path) if path is not None else {}
    data = apply_overrides(data, overrides or [])
    return from_dict(cls, data)


def dump_yaml(obj: Any, path: str | Path) -> None:
    """Write a config as YAML, atomically (a crash never leaves half a file)."""
    write_text_atomic(path, yaml.safe_dump(to_dict(obj), sort_keys=False))


# -- documentation of the schema -----------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class FieldDoc:
    """One config key: dotted path, type, default (None for a section) and its docstring."""

    key: str
    type: str
    default: Any
    doc: str
    section: bool


def field_docstrings(cls: type) -> dict[str, str]:
    """The attribute docstrings (the string literal right after each field) of a dataclass and
    its dataclass bases, by field name."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):  # no source (e.g. a frozen install): no docstrings
            continue
        body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
        for node, nxt in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(nxt, ast.Expr)
                and isinstance(nxt.value, ast.Constant)
                and isinstance(nxt.value.value, str)
            ):
                out[node.target.id] = inspect.cleandoc(nxt.value.value)
    return out


def describe_type(tp: Any) -> str:
    """A field type as a user reads it: `int`, `one of a | b`, `list of float`, `X or null`."""
    origin = get_origin(tp)
    if origin is typing.Literal:
        return "one of " + " | ".join(str(a) for a in get_args(tp))
    if origin is typing.Union or origin is types.UnionType:
        members = [a for a in get_args(tp) if a is not type(None)]
        text = " or ".join(describe_type(a) for a in members)
        return f"{text} or null" if len(members) < len(get_args(tp)) else text
    if origin is tuple:
        items = get_args(tp)
        if len(items) == 2 and items[1] is Ellipsis:
            return f"list of {describe_type(items[0])}"
        return "list [" + ", ".join(describe_type(a) for a in items) + "]"
    if dataclasses.is_dataclass(tp):
        return "section"
    if origin is dict:
        return "mapping"
    return _type_name(tp)


def describe_fields(cls: type, prefix: str = "") -> list[FieldDoc]:
    """Every key of the dataclass schema `cls`, depth first (a section, then its keys)."""
    hints = get_type_hints(cls)
    docs = field_docstrings(cls)
    default_obj: Any = None
    try:
        default_obj = cls()
    except TypeError:  # required fields: no default instance
        pass
    out: list[FieldDoc] = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        key = f"{prefix}{f.name}"
        tp = hints[f.name]
        doc = docs.get(f.name, "")
        if dataclasses.is_dataclass(tp) and isinstance(tp, type):
            out.append(FieldDoc(key, "section", None, doc or (inspect.getdoc(tp) or ""), True))
            out.extend(describe_fields(tp, f"{key}."))
            continue
        default = getattr(default_obj, f.name) if default_obj is not None else dataclasses.MISSING
        out.append(FieldDoc(key, describe_type(tp), to_dict(default), doc, False))
    return out
