"""YAML text to a node tree with limits, and scalars to values without PyYAML's constructor.

What the loader needs from YAML is the node tree (every value keeps its line) and plain
values: numbers, text, booleans and null.  So nothing here constructs Python objects
from tags: a tag other than the core ones (``!!python/name``, ``!hz``, ``!!binary``, ...)
is a problem of its own, and no YAML input can make the loader run code or build large
objects.  The limits, each a ``ConfigProblem`` with file and line:

* a file is read only if it is a regular file (a device such as ``/dev/zero``, a pipe
  or a directory has no size known in advance) of at most ``MAX_FILE_BYTES``;
* control characters (NUL, ``\\x01``, ...) are refused before YAML sees them;
* at most ``MAX_NODES`` values (aliases included) and ``MAX_DEPTH`` levels of nesting are
  composed; aliases are not copied, so an alias bomb stays small here, and the loader
  bounds its walk of what they repeat;
* numbers of more than ``MAX_DIGITS`` digits are refused before Python converts them
  (the int-string limit, floats that overflow).

Numbers follow YAML 1.2 (``1e6``, ``5e-6``, ``2e+06`` and ``.5`` are floats, where PyYAML's
YAML 1.1 reads them as text), with ``0o660`` for octal; an integer with a leading zero
(``0660``) is octal as in YAML 1.1, which the loader accepts only for permission bits.
Booleans keep YAML 1.1's ``yes``/``no``/``on``/``off``; timestamps and sexagesimal numbers
(``1:30``) are text.
"""

from __future__ import annotations

import copy
import os
import re
import stat
from pathlib import Path
from typing import Any, Final

import yaml
from yaml.composer import Composer, ComposerError
from yaml.events import AliasEvent
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import BaseResolver
from yaml.scanner import Scanner

from gripperd.config.text import shorten
from gripperd.errors import ConfigError, ConfigProblem, GripperdError

#: Largest configuration file read [bytes]; a configuration is a few kB.
MAX_FILE_BYTES: Final = 1 << 20
#: Most nodes (scalars, lists, mappings) composed from one file.
MAX_NODES: Final = 10_000
#: Deepest nesting of lists and mappings.
MAX_DEPTH: Final = 32
#: Most digits of an integer (a 64-bit one has 20).
MAX_DIGITS: Final = 30

TAG = "tag:yaml.org,2002:"
STR, INT, FLOAT, BOOL, NULL = (TAG + t for t in ("str", "int", "float", "bool", "null"))
SEQ, MAP = TAG + "seq", TAG + "map"
_SCALAR_TAGS = frozenset({STR, INT, FLOAT, BOOL, NULL})

_TRUE = frozenset({"yes", "true", "on"})
_FALSE = frozenset({"no", "false", "off"})


class _Resolver(BaseResolver):
    """Implicit tags: YAML 1.2 numbers (plus ``_`` separators), YAML 1.1 booleans, null."""


_Resolver.add_implicit_resolver(
    BOOL,
    re.compile(r"^(?:yes|Yes|YES|no|No|NO|true|True|TRUE|false|False|FALSE|on|On|ON|off|Off|OFF)$"),
    list("yYnNtTfFoO"),
)
_Resolver.add_implicit_resolver(NULL, re.compile(r"^(?:~|null|Null|NULL|)$"), ["~", "n", "N", ""])
_Resolver.add_implicit_resolver(
    INT,
    re.compile(r"^[-+]?(?:0b[01_]+|0o[0-7_]+|0x[0-9a-fA-F_]+|[0-9][0-9_]*)$"),
    list("-+0123456789"),
)
_Resolver.add_implicit_resolver(
    FLOAT,
    re.compile(
        r"^(?:[-+]?(?:\.[0-9][0-9_]*|[0-9][0-9_]*(?:\.[0-9_]*)?)(?:[eE][-+]?[0-9]+)?"
        r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
    ),
    list("-+0123456789."),
)


class _LimitedComposer(Composer):
    """PyYAML's composer with a bound on the nodes composed and on their nesting.

    (A mixin of ``_Loader``: ``check_event`` and ``peek_event`` are the parser's.)
    """

    def __init__(self) -> None:
        super().__init__()
        self._nodes = 0
        self._depth = 0

    def compose_node(self, parent: Node | None, index: int) -> Node | None:
        self._nodes += 1  # aliases too: each is a value the walk visits
        if self._nodes > MAX_NODES:
            mark = self.peek_event().start_mark  # type: ignore[attr-defined]
            raise ComposerError(None, None, f"more than {MAX_NODES} values", mark)
        if self.check_event(AliasEvent):  # type: ignore[attr-defined]
            alias_mark = self.peek_event().start_mark  # type: ignore[attr-defined]
            # The same value where the alias is written: errors name the alias's line.
            # Shallow: the copy shares the anchored node's children, nothing is expanded.
            alias = copy.copy(super().compose_node(parent, index))
            if alias is not None:
                alias.start_mark = alias_mark
            return alias
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                mark = self.peek_event().start_mark  # type: ignore[attr-defined]
                raise ComposerError(None, None, f"nested deeper than {MAX_DEPTH} levels", mark)
            node: Node | None = super().compose_node(parent, index)
            return node
        finally:
            self._depth -= 1


class _Loader(Reader, Scanner, Parser, _LimitedComposer, _Resolver):
    """Reader to node tree; there is no constructor (see ``scalar_value``)."""

    def __init__(self, text: str) -> None:
        Reader.__init__(self, text)
        Scanner.__init__(self)
        Parser.__init__(self)
        _LimitedComposer.__init__(self)
        _Resolver.__init__(self)


def _problem(source: str, line: int | None, message: str) -> ConfigError:
    return ConfigError([ConfigProblem(source, line, "", message)])


def _kind(mode: int) -> str:
    kinds = (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a pipe"),
        (stat.S_ISSOCK, "a socket"),
    )
    return next((name for test, name in kinds if test(mode)), "not a regular file")


def read_text(path: str | Path) -> str:
    """The text of the regular file ``path`` (at most ``MAX_FILE_BYTES``), or ``ConfigError``."""
    source = str(path)
    not_regular = (
        "{kind}: a configuration is read only from a regular file, whose size is known "
        "(a device or a pipe can be endless)"
    )
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):  # refused before open(): opening a device can act
            raise _problem(source, None, not_regular.format(kind=_kind(st.st_mode)))
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except OSError as exc:
        raise _problem(source, None, f"cannot read: {exc.strerror or exc}") from None
    too_large = f"larger than {MAX_FILE_BYTES >> 20} MiB: not a configuration file"
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):  # replaced between stat() and open()
            raise _problem(source, None, not_regular.format(kind=_kind(st.st_mode)))
        if st.st_size > MAX_FILE_BYTES:
            raise _problem(source, None, too_large)
        chunks: list[bytes] = []
        size = 0
        while chunk := os.read(fd, MAX_FILE_BYTES + 1 - size):
            chunks.append(chunk)
            size += len(chunk)
            if size > MAX_FILE_BYTES:  # grew since fstat(), or a file that lies (/proc)
                raise _problem(source, None, too_large)
    except OSError as exc:
        raise _problem(source, None, f"cannot read: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise _problem(source, line, f"not UTF-8 text: {exc.reason}") from None


def compose(text: str, source: str) -> Node | None:
    """The node tree of the one YAML document in ``text`` (``None``: empty); or ``ConfigError``."""
    bad = Reader.NON_PRINTABLE.search(text)
    if bad is not None:
        line = text.count("\n", 0, bad.start()) + 1
        column = bad.start() - (text.rfind("\n", 0, bad.start()) + 1) + 1
        raise _problem(
            source,
            line,
            f"control character U+{ord(bad.group()):04X} at column {column}: YAML text allows "
            "none (tab, newline and carriage return aside); is this a binary file?",
        )
    loader = _Loader(text)
    try:
        node: Node | None = loader.get_single_node()
        return node
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        at: int | None = int(mark.line) + 1 if mark is not None else None
        raise _problem(source, at, f"not valid YAML: {shorten(str(exc.problem), 200)}") from None
    except yaml.YAMLError as exc:
        raise _problem(source, None, f"not valid YAML: {shorten(str(exc), 200)}") from None
    finally:
        loader.dispose()


class ScalarError(GripperdError, ValueError):
    """A scalar that is no value gripperd reads (a tag, a malformed or huge number)."""


def tag_text(tag: str) -> str:
    """A tag as written in YAML: ``!!python/name:os.system``, ``!hz``."""
    return shorten("!!" + tag[len(TAG) :] if tag.startswith(TAG) else tag, 40)


def check_tag(node: Node) -> None:
    """``ScalarError`` unless ``node`` has a core tag (implicit or explicit) of its kind."""
    allowed = {ScalarNode: _SCALAR_TAGS, SequenceNode: {SEQ}, MappingNode: {MAP}}[type(node)]
    if node.tag not in allowed:
        raise ScalarError(
            f"the YAML tag {tag_text(node.tag)} is not supported: gripperd reads plain values "
            "(numbers, text, true/false, null, lists and mappings)"
        )


def int_form(text: str) -> str:
    """How an integer is written: ``decimal``, ``zero`` (``0660``), ``0o``, ``0x`` or ``0b``.

    (Only the form: ``text`` need not be a valid integer.)
    """
    digits = text.replace("_", "").lstrip("+-")
    if digits[:2].lower() in ("0o", "0x", "0b"):
        return digits[:2].lower()
    return "zero" if len(digits) > 1 and digits[0] == "0" else "decimal"


def parse_int(text: str, *, leading_zero_base: int = 8) -> int:
    """The integer ``text`` in any of its forms; a leading zero means ``leading_zero_base``."""
    t = text.strip().replace("_", "")
    sign = -1 if t.startswith("-") else 1
    t = t.lstrip("+-")
    base = {"0o": 8, "0x": 16, "0b": 2, "zero": leading_zero_base, "decimal": 10}[int_form(t)]
    digits = t[2:] if base in (2, 16) or t[:2].lower() == "0o" else t
    if len(digits) > MAX_DIGITS:
        raise ScalarError(f"a number of {len(digits)} digits is too large")
    try:
        return sign * int(digits, base)
    except ValueError:
        pass
    if base == 8 and digits.isdigit():  # 09: octal in YAML 1.1, which has no digit 9
        raise ScalarError(
            f"{shorten(text.strip())} has a leading zero, which makes it octal (YAML 1.1), and "
            f"octal digits are 0-7; for the decimal {int(digits)} write it without the zero"
        )
    raise ScalarError(f"not a valid integer: {shorten(text)!r}")


def parse_float(text: str) -> float:
    """The float ``text`` (YAML 1.2: ``1e6``, ``.5``, ``.inf``, ``.nan``)."""
    t = text.strip().replace("_", "")
    special = {".inf": "inf", "+.inf": "inf", "-.inf": "-inf", ".nan": "nan"}
    t = special.get(t.lower(), t)
    try:  # a float has no digit limit: too large is inf, which the loader refuses
        return float(t)
    except ValueError:
        raise ScalarError(f"not a valid number: {shorten(text)!r}") from None


def scalar_value(node: ScalarNode) -> Any:
    """The value of a scalar node: ``None``, ``bool``, ``int``, ``float`` or ``str``."""
    check_tag(node)
    text = node.value
    if node.tag == STR:
        return text
    if node.tag == NULL:
        return None
    if node.tag == BOOL:
        word = text.strip().lower()
        if word in _TRUE or word in _FALSE:
            return word in _TRUE
        raise ScalarError(f"not a boolean: {shorten(text)!r}")
    if node.tag == INT:
        return parse_int(text)
    if re.fullmatch(r"[-+]?[0-9_]+", text.strip()):  # !!float 5
        return float(parse_int(text, leading_zero_base=10))
    return parse_float(text)
