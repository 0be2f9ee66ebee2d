"""How configuration values are written back to users: in messages and in config/README.md.

Numbers are written in a form the loader reads back as the same number (``2e6``, never
``2e+06``), and text from a file is shortened before it is echoed, so that a huge value
never floods a terminal or the journal.
"""

from __future__ import annotations

import math
from typing import Any

#: Longest piece of a file's text echoed in a message [characters].
ECHO_CHARS = 60


def yaml_number(x: float) -> str:
    """``x`` as YAML that reads back as ``x``: ``2e6``, ``5e-6``, ``0.0005``, ``.inf``."""
    if isinstance(x, int):
        return str(x)
    if not math.isfinite(x):
        return ".nan" if math.isnan(x) else (".inf" if x > 0 else "-.inf")
    text = f"{x:g}"
    if float(text) != x:
        text = repr(x)
    mantissa, e, exponent = text.partition("e")
    return f"{mantissa}e{int(exponent)}" if e else text


def shorten(text: str, limit: int = ECHO_CHARS) -> str:
    """``text`` cut to ``limit`` characters, saying how long it was."""
    if len(text) <= limit:
        return text
    return f"{text[:limit]}... ({len(text)} characters)"


def octal_text(value: int) -> str:
    """Permission bits as written in YAML: ``0660`` (and ``0``)."""
    return f"0{value:o}" if value else "0"


def value_text(value: Any, *, octal: bool = False) -> str:
    """A value as it would be written in YAML (``true``, ``null``, ``2e6``, ``0660``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, int) and octal:
        return octal_text(value)
    if isinstance(value, (int, float)):
        return yaml_number(value)
    if isinstance(value, str):
        return '"' + shorten(value) + '"'
    if isinstance(value, tuple):
        return "[" + ", ".join(value_text(v) for v in value) + "]"
    return shorten(str(value))
