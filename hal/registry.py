"""Backends by name, imported lazily (python-can's ``BACKENDS`` pattern).

``hal.backend: sim`` in the YAML selects ``hal.sim.backend:SimBackend``.  Third-party
backends register under the entry-point group ``gripperd.backends``.
"""

from __future__ import annotations

import importlib
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Final

from hal.backend import Backend
from hal.errors import HalError

if TYPE_CHECKING:
    from gripperd.config.schema import GripperdConfig

#: Built-in backends: name -> "module:Class".
BACKENDS: Final[dict[str, str]] = {
    "sim": "hal.sim.backend:SimBackend",
    "can": "hal.can.backend:CanBackend",
}

ENTRY_POINT_GROUP: Final = "gripperd.backends"


def available_backends() -> dict[str, str]:
    """Built-in backends plus those registered by installed distributions."""
    found = dict(BACKENDS)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep.value)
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
    cls = getattr(module, class_name)
    if not (isinstance(cls, type) and issubclass(cls, Backend)):
        raise HalError(f"backend {name!r} ({target}) is not a hal.Backend")
    return cls


def create_backend(config: GripperdConfig) -> Backend:
    """Instantiate (not open) the backend that ``config.hal.backend`` names."""
    return backend_class(config.hal.backend).from_config(config)
