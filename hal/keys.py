"""Declaring configuration keys: one ``param()`` per key, with its doc, unit and bounds.

Every configuration section is a frozen dataclass whose fields are declared with
``param()``.  The loader (``gripperd.config.loader``) reads the bounds from the field's
metadata and the documentation generator its text, so a key's
validation and its documentation can never disagree.  Every numeric key has a lower and
an upper bound (``tests/test_config_bounds.py`` walks the schema to make sure).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any


def param(
    default: Any = dataclasses.MISSING,
    *,
    doc: str,
    unit: str = "",
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    length: int | None = None,
    inner_length: int | None = None,
    max_length: int | None = None,
    octal: bool = False,
    default_factory: Any = dataclasses.MISSING,
) -> Any:
    """A configuration key: ``default``, a one-line ``doc``, its ``unit`` and numeric bounds.

    ``length`` fixes the length of a list value, ``inner_length`` that of each inner
    list, ``max_length`` bounds a list of any length.  Bounds apply to numbers and to
    every number inside a list value.  ``octal``: permission bits, written in octal
    (``0660`` or ``0o660``; see ``gripperd.config.modes``).
    """
    metadata = {
        "doc": doc,
        "unit": unit,
        "gt": gt,
        "ge": ge,
        "lt": lt,
        "le": le,
        "length": length,
        "inner_length": inner_length,
        "max_length": max_length,
        "octal": octal,
    }
    if default_factory is not dataclasses.MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def section(cls: Any, *, doc: str) -> Any:
    """A nested section with defaults for every key."""
    return dataclasses.field(default_factory=cls, metadata={"doc": doc, "section": True})


def sections_of(find: Callable[[], Mapping[str, type]], *, doc: str) -> Any:
    """Further sections, one per name ``find()`` returns (the backends other packages
    register): each is built and validated like any section, given in the file or not,
    and the field holds them by name."""
    return dataclasses.field(default_factory=dict, metadata={"doc": doc, "sections_of": find})


def optional_like(cls: Any, name: str, *, doc: str) -> Any:
    """A key that may be null, with the unit and bounds of ``cls``'s key ``name`` (an
    override, or a value a calibration may or may not have measured)."""
    meta = {f.name: f for f in dataclasses.fields(cls)}[name].metadata
    bounds = ("unit", "gt", "ge", "lt", "le", "length", "inner_length", "max_length")
    return param(None, doc=doc, **{k: meta[k] for k in bounds})
