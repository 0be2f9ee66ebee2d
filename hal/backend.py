"""The HAL seam: the interface every backend implements, and the behaviour they share.

A backend implements ``_open``, ``_read``, ``_write`` and ``_close``.  The base class owns
the rest, as python-can's ``BusABC`` does: read timeouts, an idempotent ``close`` that
first commands every coil off, the context manager, and a warning when a backend that was
opened is garbage-collected without being closed.

Per tick the loop calls ``read(measurement)`` and ``write(command)`` on objects it
allocated once; backends fill and read them in place, so a tick allocates nothing here.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import Any, ClassVar, TypeAlias

from mypy_extensions import mypyc_attr

from hal.errors import HalError, HalTimeoutError
from hal.model.params import FingerParams
from hal.types import CoilCommand, Measurement

Diagnostics: TypeAlias = Mapping[str, int | float | str | bool]
"""A backend's diagnostics: flat and JSON-ready (finite numbers, no nesting, no null)."""


@dataclass(frozen=True, slots=True)
class BackendContext:
    """What a backend is told besides its own section (``hal.<name>:``)."""

    rate_hz: float  # the control loop's rate: a tick-driven plant advances 1 / rate_hz
    finger: FingerParams  # the fingers' common physics and their LVDTs' scale
    read_timeout_s: float  # a read that brings no measurement within this fails
    #: Each finger's configured parameters (``fingers:`` over ``finger:``); () = ``finger``.
    fingers: tuple[FingerParams, ...] = ()

    def finger_params(self, finger: int) -> FingerParams:
        """Finger ``finger``'s configured parameters."""
        return self.fingers[finger] if self.fingers else self.finger

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


# Backends are added by subclassing, in plain Python too: a plugin's or a test's class may
# derive from the compiled one (docs/hot-path.md).
@mypyc_attr(allow_interpreted_subclasses=True)
class Backend(ABC):
    """A source of LVDT measurements and a sink of coil commands."""

    #: The name under which ``hal.registry`` finds this backend.
    name: ClassVar[str] = ""
    #: The frozen dataclass of its section ``hal.<name>:`` (None: it takes none); the
    #: configuration loader validates it like every other section.
    config_class: ClassVar[type[Any] | None] = None

    def __init__(self, read_timeout_s: float) -> None:
        if not read_timeout_s > 0.0:
            raise ValueError(f"read_timeout_s must be > 0, got {read_timeout_s}")
        self.read_timeout_s = read_timeout_s
        self._is_open = False
        self._off = CoilCommand()

    @classmethod
    @abstractmethod
    def create(cls, section: Any, context: BackendContext) -> Backend:
        """Build the backend (not opened yet) from its own section (an instance of
        ``config_class``, or None when it has none) and the context."""

    # -- lifecycle -------------------------------------------------------------------------
    @property
    def is_open(self) -> bool:
        return self._is_open

    def open(self) -> None:
        """Bring the link up.  Opening an open backend does nothing."""
        if self._is_open:
            return
        self._open()
        self._is_open = True

    def close(self) -> None:
        """Command every coil off, then release the link.  Safe to call more than once."""
        if not self._is_open:
            return
        try:
            self._write(self._off)
        except Exception:
            pass
        finally:
            self._is_open = False
            self._close()

    def __enter__(self) -> Backend:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_is_open", False):
            warnings.warn(
                f"{type(self).__name__} was not closed; call close() or use 'with'",
                ResourceWarning,
                stacklevel=2,
            )

    # -- per tick ----------------------------------------------------------------------------
    def read(self, out: Measurement, timeout_s: float | None = None) -> None:
        """Fill ``out`` with the next measurement or raise ``HalTimeoutError``."""
        if not self._is_open:
            raise HalError(f"{type(self).__name__} is not open")
        timeout = self.read_timeout_s if timeout_s is None else timeout_s
        if not self._read(out, timeout):
            raise HalTimeoutError(f"no measurement within {timeout * 1e3:.1f} ms")

    def write(self, command: CoilCommand) -> None:
        """Send one coil command (one coil or none per finger)."""
        if not self._is_open:
            raise HalError(f"{type(self).__name__} is not open")
        self._write(command)

    # -- emergency stop, for hardware with its own latch --------------------------------------
    def estop(self) -> bool:
        """Tell the hardware to stop on its own as well (the daemon already drops the coils).

        A backend whose electronics latch an emergency stop (``can``: ESTOP to the node)
        overrides this; the default has nothing to tell.  Returns whether it was sent.
        """
        return True

    def clear_estop(self) -> bool:
        """The operator's reset edge for the hardware's own latch (``can``: ESTOP CLEAR)."""
        return True

    def report_fault(self, fault: str | None, *, estop: bool = False) -> None:  # noqa: B027 - an optional hook
        """The daemon's latched fault changed: its code, or None once reset (healthy).

        Defence in depth for hardware with its own safety: the ``can`` backend carries it
        in gripperd's heartbeat (FAULT, or ESTOP for an e-stop), so the node drops its
        coils while its host is faulted, whoever else sends it commands.  Called on events
        only (a latch, a reset), never per tick; the default has nobody to tell.
        """

    # -- diagnostics, at the status cadence ----------------------------------------------------
    def diagnostics(self) -> Diagnostics:
        """What the backend counts and knows of its hardware, for ``status``.

        Read a few times a second by the daemon's loop, never per tick: it may allocate.
        It must not raise.  docs/control-protocol.md lists each backend's keys; the
        default has nothing to report.
        """
        return {}

    # -- what a backend implements -------------------------------------------------------------
    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _read(self, out: Measurement, timeout_s: float) -> bool:
        """Fill ``out``; return False if nothing arrived within ``timeout_s``."""

    @abstractmethod
    def _write(self, command: CoilCommand) -> None: ...

    @abstractmethod
    def _close(self) -> None: ...
