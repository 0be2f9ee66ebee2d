"""Backends by name, imported lazily (python-can's ``BACKENDS`` pattern).

``hal.backend: sim`` in the YAML selects ``hal.sim.backend:SimBackend``.  Other packages
register theirs under the entry-point group ``gripperd.backends``; a backend's
``config_class`` is its section ``hal.<name>:``, validated by the same loader as every
other section (``plugin_sections``).  Finding the built-in backends' sections imports
only their config modules (not python-can).
"""

from __future__ import annotations

import functools
import importlib
from importlib.metadata import entry_points
from typing import Any, Final

from hal.backend import Backend, BackendContext
from hal.errors import HalError

#: Built-in backends: name -> "module:Class".
BACKENDS: Final[dict[str, str]] = {
    "sim": "hal.sim.backend:SimBackend",
    "can": "hal.can.backend:CanBackend",
}

ENTRY_POINT_GROUP: Final = "gripperd.backends"


@functools.cache
def _registered() -> tuple[tuple[str, str], ...]:
    """The entry points of the group, read once per process: reading them scans every
    installed distribution (most of a configuration load's time, which a sweep repeats
    per grid point), and a process does not see packages installed after its start."""
    return tuple((ep.name, ep.value) for ep in entry_points(group=ENTRY_POINT_GROUP))


def available_backends() -> dict[str, str]:
    """Built-in backends plus those registered by installed distributions."""
    found = dict(BACKENDS)
    for name, value in _registered():
        found.setdefault(name, value)
    return found


def backend_class(name: str) -> type[Backend]:
    """The backend class registered as ``name``; the error lists the valid names."""
    table = available_backends()
    try:
        target = table[name]
    except KeyError:
        valid = ", ".join(sorted(table))
        raise HalError(f"unknown backend {name!r}; valid backends: {valid}") from None
    module_name, _, class_name = target.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise HalError(f"backend {name!r} ({target}) cannot be imported: {exc}") from exc
    cls = getattr(module, class_name, None)
    if not (isinstance(cls, type) and issubclass(cls, Backend)):
        raise HalError(f"backend {name!r} ({target}) is not a hal.backend.Backend")
    return cls


def plugin_sections() -> dict[str, type]:
    """``{name: config_class}`` of the backends other packages register (the built-in
    ones have sections of their own in the schema); one that cannot be imported has none,
    and selecting it says why."""
    sections: dict[str, type] = {}
    for name in available_backends():
        if name in BACKENDS:
            continue
        try:
            config_class = backend_class(name).config_class
        except HalError:
            continue
        if config_class is not None:
            sections[name] = config_class
    return sections


def create_backend(name: str, section: Any, context: BackendContext) -> Backend:
    """Instantiate (not open) the backend ``name`` with its section and the context."""
    return backend_class(name).create(section, context)
