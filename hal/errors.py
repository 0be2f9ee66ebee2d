"""The project's one error tree, rooted here in the lowest layer (the cantools pattern).

``GripperdError`` is the base of every error gripperd reports to a person without a
traceback; the HAL's own errors are its subclasses, and ``gripperd.errors`` adds the
configuration's.  Exit statuses: README.md, "Exit status".
"""

from __future__ import annotations


class GripperdError(Exception):
    """Base of every error gripperd reports to a user without a traceback; ``exit_code``
    is the status the command line ends with (2: usage; subclasses say otherwise)."""

    exit_code: int = 2


class HalError(GripperdError):
    """Base of the HAL's errors."""


class HalTimeoutError(HalError, TimeoutError):
    """No fresh measurement arrived within the read timeout."""


class HalFaultError(HalError):
    """The backend or the hardware behind it reports a fault (bus-off, node fault, ...)."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message
