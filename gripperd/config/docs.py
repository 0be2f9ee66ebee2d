"""Markdown tables of the keys a dataclass tree declares (``hal.keys.param``/``section``).

``gripperd.reference`` renders the configuration and the scenario format with it.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any, get_args, get_origin

from gripperd.config.text import octal_text, value_text, yaml_number


def _type_text(tp: Any) -> str:
    origin = get_origin(tp)
    if origin is typing.Literal:
        return " \\| ".join(f"`{a!r}`".replace("'", '"') for a in get_args(tp))
    if origin in (typing.Union, __import__("types").UnionType):
        parts = [_type_text(a) for a in get_args(tp) if a is not type(None)]
        return " or ".join(parts) + " or null"
    if origin in (tuple, list):
        return f"list of {_type_text(get_args(tp)[0])}"
    return {float: "number", int: "integer", bool: "boolean", str: "text"}.get(
        tp, getattr(tp, "__name__", str(tp))
    )


def _bounds_text(meta: Any) -> str:
    signs = (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))

    def number(x: float) -> str:
        return octal_text(int(x)) if meta.get("octal") else yaml_number(x)

    parts = [f"{s} {number(meta[k])}" for k, s in signs if meta.get(k) is not None]
    if meta.get("length") is not None:
        parts.append(f"{meta['length']} entries")
    if meta.get("max_length") is not None:
        parts.append(f"at most {meta['max_length']} entries")
    return ", ".join(parts)


def _default_text(f: dataclasses.Field[Any]) -> str:
    if f.default is not dataclasses.MISSING:
        value = f.default
    elif f.default_factory is not dataclasses.MISSING:
        value = f.default_factory()
    else:
        return "(required)"
    if isinstance(value, str):
        return f'`"{value}"`'
    return f"`{value_text(value, octal=bool(f.metadata.get('octal')))}`"


def _section_rows(
    cls: Any, path: str, out: list[str], sections: list[tuple[str, Any, str]]
) -> None:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        key = f"{path}.{f.name}" if path else f.name
        tp = hints[f.name]
        if f.metadata.get("section"):
            sections.append((key, tp, f.metadata.get("doc", "")))
            continue
        find = f.metadata.get("sections_of")
        if find is not None:  # other packages' backends installed here, each its section
            for name, section_cls in sorted(find().items()):
                where = f"{path}.{name}" if path else name
                sections.append((where, section_cls, f"backend {name!r} (another package)"))
            continue
        meta = f.metadata
        unit = meta.get("unit", "")
        bounds = _bounds_text(meta)
        doc = str(meta.get("doc", "")).replace("|", "\\|")
        default = _default_text(f)
        out.append(f"| `{key}` | {_type_text(tp)} | {default} | {unit} | {bounds} | {doc} |")
        if get_origin(tp) in (tuple, list):
            item = get_args(tp)[0]
            if dataclasses.is_dataclass(item):  # a list of mappings: document their keys
                sections.append((f"{key}[]", item, f"each entry of `{key}`"))


def render(root: Any, header: str) -> str:
    """``header``, then a table of keys for each section of the dataclass ``root``."""
    lines = [header]
    pending: list[tuple[str, Any, str]] = []
    top: list[str] = []
    _section_rows(root, "", top, pending)
    while pending:
        key, cls, doc = pending.pop(0)
        rows: list[str] = []
        nested: list[tuple[str, Any, str]] = []
        _section_rows(cls, key, rows, nested)
        if not rows and not nested:
            continue
        pending[0:0] = nested
        lines.append(f"## `{key}`: {doc}\n")
        cls_doc = (cls.__doc__ or "").strip().splitlines()
        if cls_doc:
            lines.append(cls_doc[0] + "\n")
        if rows:
            lines.append("| key | type | default | unit | bounds | meaning |")
            lines.append("|---|---|---|---|---|---|")
            lines.extend(rows)
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def section_rows(cls: Any, key: str) -> list[str]:
    """The table rows of the keys of ``cls`` alone (nested sections not followed)."""
    rows: list[str] = []
    _section_rows(cls, key, rows, [])
    return rows
