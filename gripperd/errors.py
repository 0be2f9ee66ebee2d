"""gripperd's error tree: one base class, specific subclasses (the cantools pattern).

Each error class carries the exit status ``gripperd`` ends with when it reaches the
command line (README.md, "Exit status"): 2 for a usage error, 78 (``EX_CONFIG`` of
sysexits.h) for a configuration or scenario file that cannot run, so that systemd does
not restart a daemon whose file is wrong (``RestartPreventExitStatus=78``).  The
subcommands return the other statuses, 0 when done and 1 for a failure while running.
"""

from __future__ import annotations

from typing import Final

from hal.errors import GripperdError

__all__ = [
    "EXIT_CONFIG",
    "EXIT_FAILURE",
    "EXIT_OK",
    "EXIT_USAGE",
    "ConfigError",
    "ConfigProblem",
    "GripperdError",
]

#: Done (``run``: stopped by a signal with the coils off).
EXIT_OK: Final = 0
#: Failed while running (e.g. the backend or the bus).
EXIT_FAILURE: Final = 1
#: A usage error: a bad option or argument on the command line (argparse's status).
EXIT_USAGE: Final = 2
#: A configuration (or scenario) file that cannot run: sysexits.h's EX_CONFIG.
EXIT_CONFIG: Final = 78


class ConfigError(GripperdError):
    """One or more invalid configuration values, each with its file, line and key path."""

    exit_code: int = EXIT_CONFIG

    def __init__(self, problems: list[ConfigProblem]) -> None:
        self.problems = problems
        super().__init__("\n".join(str(p) for p in problems))


class ConfigProblem:
    """A single bad value: ``config/sim.yaml:14: control.rate_hz: must be > 0, got -5``.

    ``line`` is ``None`` for a problem of the whole file, or of a key the file does not
    set; ``default`` is then that key's default value as YAML text (``30``), or ``""``
    for a whole section left at its defaults.
    """

    __slots__ = ("default", "key_path", "line", "message", "source")

    def __init__(
        self,
        source: str,
        line: int | None,
        key_path: str,
        message: str,
        *,
        default: str | None = None,
    ) -> None:
        self.source = source
        self.line = line
        self.key_path = key_path
        self.message = message
        self.default = default

    def __str__(self) -> str:
        where = self.source if self.line is None else f"{self.source}:{self.line}"
        key = self.key_path
        if self.default is not None:
            key += (
                f" (not in the file: default {self.default})"
                if self.default
                else (" (not in the file: its defaults)")
            )
        return f"{where}: {key}: {self.message}" if key else f"{where}: {self.message}"

    def __repr__(self) -> str:
        return f"ConfigProblem({str(self)!r})"
