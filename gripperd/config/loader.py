"""Load YAML into the typed configuration schema, with errors that say where.

The loader walks the YAML node tree (``gripperd.config.yaml_source``: limits, tags, YAML 1.2
numbers), not constructed Python objects, so that every value keeps its line.  It checks
types, bounds (from each field's ``param()`` metadata), choices (``Literal``), list
lengths, unknown keys (with a did-you-mean), duplicate keys, text lengths and the form of
permission bits, then runs each section's ``validate()`` for rules that involve several
keys.  All problems are reported at once in a single ``ConfigError``; no input gives
anything else.  The rules are documented in config/README.md (``gripperd.config.docs``).
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import operator
import types
import typing
from pathlib import Path
from typing import Any, Final, Literal, TypeVar, get_args, get_origin

from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from gripperd.config.text import octal_text, shorten, value_text, yaml_number
from gripperd.config.yaml_source import (
    INT,
    NULL,
    ScalarError,
    check_tag,
    compose,
    int_form,
    parse_int,
    read_text,
    scalar_value,
)
from gripperd.errors import ConfigError, ConfigProblem

T = TypeVar("T")

#: Longest text value [characters] (PATH_MAX is 4096 bytes).
MAX_TEXT_CHARS: Final = 4096
#: Most values the walk checks (aliases can repeat a value without making the file larger).
MAX_VISITS: Final = 50_000
#: Most problems reported; the rest are counted.
MAX_PROBLEMS: Final = 50
#: Most problems collected before the walk stops.
MAX_COLLECTED: Final = 1000

_NONE_TYPE = type(None)


class _StopError(Exception):
    """The walk stops: too many values or problems to be a configuration."""

    def __init__(self, line: int | None, message: str) -> None:
        super().__init__(message)
        self.line = line
        self.message = message


class _Context:
    """Where values come from, and the problems found so far."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.problems: list[ConfigProblem] = []
        self.lines: dict[str, int] = {}
        self.invalid: set[str] = set()
        self.visits = 0

    def problem(self, line: int | None, key_path: str, message: str) -> None:
        self.problems.append(ConfigProblem(self.source, line, key_path, message))
        self.invalid.add(key_path)
        if len(self.problems) >= MAX_COLLECTED:
            raise _StopError(line, f"stopped checking after {MAX_COLLECTED} problems")

    def visit(self, node: Node) -> None:
        self.visits += 1
        if self.visits > MAX_VISITS:
            raise _StopError(
                _line(node),
                f"more than {MAX_VISITS} values to check (aliases repeat values without "
                "making the file larger): refused",
            )


def _line(node: Node) -> int:
    return int(node.start_mark.line) + 1


def _kind(node: Node) -> str:
    return "a list" if isinstance(node, SequenceNode) else "a mapping"


def _describe(value: Any, node: Node) -> str:
    if isinstance(node, (SequenceNode, MappingNode)):
        return _kind(node)
    if isinstance(value, str):
        return repr(shorten(value))
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return str(value)
    return shorten(str(node.value).strip())


def _join(path: str, key: str) -> str:
    if not key:
        return path
    return f"{path}.{key}" if path else key


def _bound_text(bound: float, meta: dict[str, Any]) -> str:
    return octal_text(int(bound)) if meta.get("octal") else yaml_number(bound)


def _check_bounds(meta: dict[str, Any], value: float, text: str) -> str | None:
    checks = (
        ("gt", operator.gt, ">"),
        ("ge", operator.ge, ">="),
        ("lt", operator.lt, "<"),
        ("le", operator.le, "<="),
    )
    for key, ok, sign in checks:
        bound = meta.get(key)
        if bound is not None and not ok(value, bound):
            return f"must be {sign} {_bound_text(bound, meta)}, got {text}"
    return None


def _scalar(ctx: _Context, node: ScalarNode, path: str) -> Any:
    """The value of ``node``, or ``_INVALID`` with the problem recorded."""
    try:
        return scalar_value(node)
    except ScalarError as exc:
        ctx.problem(_line(node), path, str(exc))
        return _INVALID


def _is_null(node: Node | None) -> bool:
    return node is None or (isinstance(node, ScalarNode) and node.tag == NULL)


def _convert(ctx: _Context, tp: Any, node: Node, path: str, meta: dict[str, Any]) -> Any:
    """Convert ``node`` to type ``tp``; on a problem, record it and return ``_INVALID``."""
    ctx.visit(node)
    try:
        check_tag(node)
    except ScalarError as exc:
        ctx.problem(_line(node), path, str(exc))
        return _INVALID
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in get_args(tp) if a is not _NONE_TYPE]
        if _is_null(node) and _NONE_TYPE in get_args(tp):
            return None
        return _convert(ctx, options[0], node, path, meta)
    if origin is Literal:
        return _convert_choice(ctx, get_args(tp), node, path)
    if origin in (tuple, list):
        return _convert_sequence(ctx, tp, node, path, meta)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return _build(ctx, tp, node, path)
    if not isinstance(node, ScalarNode):
        ctx.problem(_line(node), path, f"must be {_type_name(tp)}, got {_kind(node)}")
        return _INVALID
    value = _scalar(ctx, node, path)
    if value is _INVALID:
        return _INVALID
    return _convert_scalar(ctx, tp, value, node, path, meta)


def _convert_choice(ctx: _Context, choices: tuple[Any, ...], node: Node, path: str) -> Any:
    value = _scalar(ctx, node, path) if isinstance(node, ScalarNode) else None
    if value is _INVALID:
        return _INVALID
    # By type too: True == 1, but `finger: true` is not finger 1.
    if not any(type(value) is type(c) and value == c for c in choices):
        valid = ", ".join(repr(c) for c in choices)
        ctx.problem(_line(node), path, f"must be one of {valid}, got {_describe(value, node)}")
        return _INVALID
    return value


def _convert_scalar(
    ctx: _Context, tp: Any, value: Any, node: ScalarNode, path: str, meta: dict[str, Any]
) -> Any:
    line = _line(node)
    if tp is bool:
        if not isinstance(value, bool):
            ctx.problem(line, path, f"must be true or false, got {_describe(value, node)}")
            return _INVALID
        return value
    if tp is int:
        return _convert_int(ctx, value, node, path, meta)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            ctx.problem(line, path, f"must be a number, got {_describe(value, node)}")
            return _INVALID
        if isinstance(value, int) and not _unambiguous_int(ctx, value, node, path):
            return _INVALID
        if not math.isfinite(value):
            ctx.problem(line, path, f"must be a finite number, got {_describe(value, node)}")
            return _INVALID
        message = _check_bounds(meta, value, _describe(value, node))
        if message:
            ctx.problem(line, path, message)
            return _INVALID
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            ctx.problem(line, path, f"must be text, got {_describe(value, node)}")
            return _INVALID
        if len(value) > MAX_TEXT_CHARS:
            ctx.problem(
                line,
                path,
                f"text of {len(value)} characters is longer than the {MAX_TEXT_CHARS} allowed",
            )
            return _INVALID
        return value
    raise TypeError(f"unsupported configuration type {tp!r} at {path}")


def _unambiguous_int(ctx: _Context, value: int, node: ScalarNode, path: str) -> bool:
    """Whether an integer means the same in YAML 1.1 and 1.2 (``010``: 8 or 10?)."""
    if node.tag != INT or int_form(node.value) != "zero":
        return True
    decimal = parse_int(node.value, leading_zero_base=10)
    if decimal == value:
        return True
    ctx.problem(
        _line(node),
        path,
        f"{shorten(node.value.strip())} has a leading zero: YAML 1.1 reads it as octal "
        f"({value}), YAML 1.2 as {decimal}; write {decimal} (or 0o{value:o} for the octal)",
    )
    return False


def _convert_int(
    ctx: _Context, value: Any, node: ScalarNode, path: str, meta: dict[str, Any]
) -> Any:
    """A whole number; integral floats (``1e6``) too, except for permission bits."""
    line, text = _line(node), _describe(value, node)
    octal = bool(meta.get("octal"))
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        ctx.problem(line, path, f"must be a whole number, got {text}")
        return _INVALID
    if isinstance(value, float):
        if octal:
            ctx.problem(line, path, f"permission bits are an octal integer (e.g. 0660), got {text}")
            return _INVALID
        if not (math.isfinite(value) and value.is_integer()):
            ctx.problem(line, path, f"must be a whole number, got {text}")
            return _INVALID
        value = int(value)
    elif not octal and not _unambiguous_int(ctx, value, node, path):
        return _INVALID
    if octal and value > 0o777:
        ctx.problem(line, path, _mode_above_0777(value, node))
        return _INVALID
    message = _check_bounds(meta, value, text)
    if message:
        ctx.problem(line, path, message)
        return _INVALID
    return value


def _mode_above_0777(value: int, node: ScalarNode) -> str:
    text = node.value.strip()
    if node.tag == INT and int_form(text) == "decimal" and set(text.lstrip("+")) <= set("01234567"):
        return (
            f"{shorten(text)} is a decimal number, 0o{value:o} in octal, which sets special "
            f"bits; permission bits are octal: write 0{text.lstrip('+')}"
        )
    return (
        f"0o{value:o} sets the setuid, setgid or sticky bit (or more): permission bits are "
        "at most 0777"
    )


def _convert_sequence(ctx: _Context, tp: Any, node: Node, path: str, meta: dict[str, Any]) -> Any:
    if not isinstance(node, SequenceNode):
        value = _scalar(ctx, node, path) if isinstance(node, ScalarNode) else None
        if value is not _INVALID:
            ctx.problem(_line(node), path, f"must be a list, got {_describe(value, node)}")
        return _INVALID
    args = get_args(tp)
    item_tp = args[0]
    length, max_length = meta.get("length"), meta.get("max_length")
    if length is not None and len(node.value) != length:
        ctx.problem(_line(node), path, f"must have {length} entries, got {len(node.value)}")
        return _INVALID
    if max_length is not None and len(node.value) > max_length:
        ctx.problem(
            _line(node), path, f"must have at most {max_length} entries, got {len(node.value)}"
        )
        return _INVALID
    inner_meta = {k: v for k, v in meta.items() if k not in ("length", "max_length")}
    if get_origin(item_tp) in (tuple, list):
        inner_meta = {**inner_meta, "length": meta.get("inner_length")}
    items = [
        _convert(ctx, item_tp, item, f"{path}[{i}]", inner_meta)
        for i, item in enumerate(node.value)
    ]
    if any(item is _INVALID for item in items):
        return _INVALID
    return tuple(items)


def _type_name(tp: Any) -> str:
    names = {float: "a number", int: "a whole number", bool: "true or false", str: "text"}
    return names.get(tp, getattr(tp, "__name__", str(tp)))


class _Invalid:
    def __repr__(self) -> str:
        return "<invalid>"


_INVALID: Any = _Invalid()


def _key_name(ctx: _Context, key_node: Node, path: str) -> str | None:
    """The name of a mapping key, or ``None`` with the problem recorded."""
    ctx.visit(key_node)
    if not isinstance(key_node, ScalarNode):
        ctx.problem(_line(key_node), path, f"keys are names, got {_kind(key_node)} as a key")
        return None
    try:
        check_tag(key_node)
    except ScalarError as exc:
        ctx.problem(_line(key_node), path, str(exc))
        return None
    name = str(key_node.value)
    if name == "<<" and key_node.style is None:
        ctx.problem(
            _line(key_node),
            path,
            "merge keys (<<) are not supported: write the keys out (an alias can still "
            "repeat a whole value)",
        )
        return None
    return name


def _build(ctx: _Context, cls: type[T], node: Node | None, path: str) -> T:
    """Build dataclass ``cls`` from a mapping node (``None``: all defaults)."""
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    section_line: int | None = None
    if node is not None and not _is_null(node):
        section_line = _line(node)
        ctx.lines.setdefault(path, section_line)
        if not isinstance(node, MappingNode):
            value = _scalar(ctx, node, path) if isinstance(node, ScalarNode) else None
            if value is not _INVALID:
                message = f"must be a mapping of keys, got {_describe(value, node)}"
                ctx.problem(section_line, path, message)
            return cls()
        _build_keys(ctx, node, path, fields, hints, values)
    # Sections not given in the file are still built, so their nested defaults validate.
    for name, f in fields.items():
        tp = hints[name]
        if name not in values and dataclasses.is_dataclass(tp) and f.metadata.get("section"):
            values[name] = _build(ctx, tp, None, _join(path, name))  # type: ignore[arg-type]
        find = f.metadata.get("sections_of")
        if find is not None:  # further sections (other packages' backends), by name
            given = values.setdefault(name, {})
            for key, section_cls in find().items():
                if key not in given:
                    given[key] = _build(ctx, section_cls, None, _join(path, key))
    try:
        obj = cls(**values)
    except (TypeError, ValueError) as exc:
        ctx.problem(section_line, path, str(exc))
        return cls()
    _run_validate(ctx, obj, path)
    return obj


def _build_keys(
    ctx: _Context,
    node: MappingNode,
    path: str,
    fields: dict[str, dataclasses.Field[Any]],
    hints: dict[str, Any],
    values: dict[str, Any],
) -> None:
    seen: set[str] = set()
    further = _further_sections(fields)
    holders = _holders(fields)
    for key_node, value_node in node.value:
        key = _key_name(ctx, key_node, path)
        if key is None:
            continue
        key_path = _join(path, shorten(key))
        if key in holders:
            key = f"{key} "  # the holding field is no key of the file: unknown below
        if key not in fields and key in further:
            holder, section_cls = further[key]
            if key in seen:
                ctx.problem(_line(key_node), key_path, "duplicate key")
                continue
            seen.add(key)
            ctx.lines[key_path] = _line(key_node)
            values.setdefault(holder, {})[key] = _build(ctx, section_cls, value_node, key_path)
            continue
        if key not in fields:
            hint = difflib.get_close_matches(key, list(fields), n=1) if len(key) < 100 else []
            near = f"; did you mean {hint[0]!r}?" if hint else ""
            valid = ", ".join(sorted(set(fields) - set(_holders(fields)) | set(further)))
            ctx.problem(_line(key_node), key_path, f"unknown key{near} (valid keys: {valid})")
            continue
        if key in seen:
            ctx.problem(_line(key_node), key_path, "duplicate key")
            continue
        seen.add(key)
        ctx.lines[key_path] = _line(key_node)
        converted = _convert(ctx, hints[key], value_node, key_path, dict(fields[key].metadata))
        if converted is not _INVALID:
            values[key] = converted


def _holders(fields: dict[str, dataclasses.Field[Any]]) -> list[str]:
    """The fields that hold further sections (``hal.keys.sections_of``)."""
    return [name for name, f in fields.items() if f.metadata.get("sections_of") is not None]


def _further_sections(fields: dict[str, dataclasses.Field[Any]]) -> dict[str, tuple[str, type]]:
    """``{key: (holding field, section class)}`` of the further sections a class takes."""
    found: dict[str, tuple[str, type]] = {}
    for name in _holders(fields):
        for key, section_cls in fields[name].metadata["sections_of"]().items():
            if key not in fields:
                found[key] = (name, section_cls)
    return found


def _default_text(obj: Any, key: str) -> str | None:
    """The value of ``key`` (dotted, relative to ``obj``) as YAML; ``""`` for a section."""
    target, octal = obj, False
    for part in key.split("."):
        if not dataclasses.is_dataclass(target):
            return None
        field = {f.name: f for f in dataclasses.fields(target)}.get(part)
        if field is None:
            return None
        octal = bool(field.metadata.get("octal"))
        target = getattr(target, part)
    if dataclasses.is_dataclass(target):
        return ""
    return value_text(target, octal=octal)


def _run_validate(ctx: _Context, obj: Any, path: str) -> None:
    validate = getattr(obj, "validate", None)
    if validate is None:
        return
    for key, message in validate():
        key_path = _join(path, key)
        if key_path in ctx.invalid:
            continue  # already reported: its default stood in for the bad value
        line = ctx.lines.get(key_path)
        if line is not None:
            ctx.problem(line, key_path, message)
            continue
        # Not in the file: no line to point at; say that its default is the value.
        default = _default_text(obj, key) if key else ""
        ctx.problems.append(ConfigProblem(ctx.source, None, key_path, message, default=default))


def _report(ctx: _Context) -> list[ConfigProblem]:
    problems = sorted(ctx.problems, key=lambda p: (p.line is None, p.line or 0))
    if len(problems) <= MAX_PROBLEMS:
        return problems
    rest = len(problems) - MAX_PROBLEMS
    more = ConfigProblem(ctx.source, None, "", f"{rest} more problems not shown")
    return [*problems[:MAX_PROBLEMS], more]


def load_text(cls: type[T], text: str, source: str) -> T:
    """Validate YAML ``text`` (named ``source`` in errors) into ``cls`` or raise ``ConfigError``."""
    node = compose(text, source)
    ctx = _Context(source)
    try:
        obj = _build(ctx, cls, node, "")
    except _StopError as exc:
        last = ConfigProblem(source, exc.line, "", exc.message)
        raise ConfigError([*_report(ctx)[:MAX_PROBLEMS], last]) from None
    if ctx.problems:
        raise ConfigError(_report(ctx))
    return obj


def load_file(cls: type[T], path: str | Path) -> T:
    """Read and validate a YAML file; unreadable, huge or special files are a ``ConfigError``."""
    return load_text(cls, read_text(path), str(path))


def load_file_section(cls: type[T], path: str | Path, key: str) -> T | None:
    """Only section ``key`` of a YAML file, validated as ``cls`` (the rest of the file is
    not looked at); None when the file has no such section.

    For a reader that needs one setting and none of the rest's imports (gripperctl wants
    ``control_socket.path``, not numpy and the controller that the whole schema pulls in).
    """
    source = str(path)
    node = compose(read_text(path), source)
    if not isinstance(node, MappingNode):
        return None
    ctx = _Context(source)
    for key_node, value_node in node.value:
        if isinstance(key_node, ScalarNode) and key_node.value == key:
            try:
                obj = _build(ctx, cls, value_node, key)
            except _StopError as exc:
                raise ConfigError([ConfigProblem(source, exc.line, "", exc.message)]) from None
            if ctx.problems:
                raise ConfigError(_report(ctx))
            return obj
    return None
