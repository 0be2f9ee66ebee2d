"""The generated parts of docs/control-protocol.md: the command table and the reply fields.

``render_doc(text)`` returns the document with every region between a ``BEGIN`` and an
``END`` marker rendered again from ``gripperd.protocol``; ``python -m gripperd.reference
protocol docs/control-protocol.md`` rewrites it, and a test fails when it is out of date.
"""

from __future__ import annotations

import dataclasses
import re
import typing
from collections.abc import Callable, Iterator
from typing import Any, Final

from gripperd.protocol.commands import COMMANDS
from gripperd.protocol.replies import ErrorReply, describe

BEGIN: Final = "<!-- BEGIN generated {name}: `python -m gripperd.reference protocol` -->"
END: Final = "<!-- END generated -->"


def command_table() -> str:
    """Every command: what it does, its arguments with their types, its reply."""
    rows = ["| command | what it does | arguments | reply |", "|---|---|---|---|"]
    for c in COMMANDS:
        args = "; ".join(_argument(a.name, a.type, a.doc, a.required) for a in c.arguments)
        rows.append(f"| `{c.name}` | {c.doc} | {args or 'none'} | {_reply_link(c.reply)} |")
    return "\n".join(rows)


def _argument(name: str, tp: type, doc: str, required: bool) -> str:
    kind = describe(tp).removeprefix("a ").removeprefix("an ")
    return f"`{name}` {kind}{'' if required else ', optional'} ({doc})"


def reply_fields() -> str:
    """One table per reply: every field, nested ones by their path, type and meaning."""
    parts: list[str] = []
    for cls, commands in _replies():
        parts += [f"### {_reply_title(commands)}", ""]
        parts += ["| field | type | meaning |", "|---|---|---|"]
        parts += [f"| `{p}` | {t} | {d} |" for p, t, d in _fields(cls, "")]
        parts.append("")
    return "\n".join(parts).rstrip("\n")


def _replies() -> list[tuple[type, list[str]]]:
    by_class: dict[type, list[str]] = {}
    for c in COMMANDS:
        by_class.setdefault(c.reply, []).append(c.name)
    return [*by_class.items(), (ErrorReply, [])]


def _reply_title(commands: list[str]) -> str:
    if not commands:
        return "A refusal (any command)"
    return "The reply of " + ", ".join(f"`{n}`" for n in commands)


def _reply_link(cls: type) -> str:
    for reply, commands in _replies():
        if reply is cls:
            title = _reply_title(commands)
            anchor = re.sub(r"[^a-z0-9 -]", "", title.lower()).replace(" ", "-")
            return f"[fields](#{anchor})"
    raise ValueError(f"{cls.__name__} is no command's reply")  # pragma: no cover


def _fields(cls: type, path: str) -> Iterator[tuple[str, str, str]]:
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        name = f"{path}{f.name}"
        tp = hints[f.name]
        absent = "; may be absent" if f.default is not dataclasses.MISSING else ""
        yield name, describe(tp), f"{f.metadata.get('doc', '')}{absent}"
        inner = _nested(tp)
        if inner is not None:
            cls_inner, suffix = inner
            yield from _fields(cls_inner, f"{name}{suffix}.")


def _nested(tp: Any) -> tuple[type, str] | None:
    """The dataclass inside ``tp`` (``X``, ``X | None``, ``tuple[X, ...]``) and the path's
    suffix (``[]`` for a list), else None."""
    args = [a for a in typing.get_args(tp) if a is not type(None)] or [tp]
    inner = args[0] if len(args) == 1 else tp
    suffix = ""
    if typing.get_origin(inner) is tuple:
        inner, suffix = typing.get_args(inner)[0], "[]"
    if isinstance(inner, type) and dataclasses.is_dataclass(inner):
        return inner, suffix
    return None


REGIONS: Final[dict[str, Callable[[], str]]] = {
    "commands": command_table,
    "replies": reply_fields,
}


def render_doc(text: str) -> str:
    """``text`` with every generated region rendered again (an unknown one is an error)."""
    pattern = re.compile(
        re.escape(BEGIN).replace(r"\{name\}", r"(?P<name>[a-z]+)") + r"\n.*?" + re.escape(END),
        re.S,
    )

    def region(match: re.Match[str]) -> str:
        name = match["name"]
        if name not in REGIONS:
            raise ValueError(f"unknown generated region {name!r}")
        return f"{BEGIN.format(name=name)}\n{REGIONS[name]()}\n{END}"

    rendered, found = pattern.subn(region, text)
    if found != len(REGIONS):
        raise ValueError(f"expected {len(REGIONS)} generated regions, found {found}")
    return rendered
