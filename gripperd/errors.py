"""gripperd's error tree: one base class, specific subclasses (the cantools pattern).

Each error class carries the exit status ``gripperd`` ends with when it reaches the
command line (README.md, "Exit status"): 2 for a usage error, 78 (``EX_CONFIG`` of
sysexits.h) for a configuration or scenario file that cannot run, so that systemd does
not restart a daemon whose file is wrong (``RestartPreventExitStatus=78``).
"""

from __future__ import annotations

from typing import Final

#: A usage error: a bad option or argument on the command line (argparse's status).
EXIT_USAGE: Final = 2
#: A configuration (or scenario) file that cannot run: sysexits.h's EX_CONFIG.
EXIT_CONFIG: Final = 78


class GripperdError(Exception):
    """Base of every error gripperd reports to a user without a traceback."""

    exit_code: int = EXIT_USAGE


class ConfigError(GripperdError):
    """One or more invalid configuration values, each with its file, line and key path."""

    exit_code: int = EXIT_CONFIG

    def __init__(self, problems: list[ConfigProblem]) -> None:
        self.problems = problems
        super().__init__("\n".join(str(p) for p in problems))


class ConfigProblem:
    """A single bad value: ``config/sim.yaml:14: control.rate_hz: must be > 0, got -5``."""

    __slots__ = ("key_path", "line", "message", "source")

    def __init__(self, source: str, line: int, key_path: str, message: str) -> None:
        self.source = source
        self.line = line
        self.key_path = key_path
        self.message = message

    def __str__(self) -> str:
        where = f"{self.source}:{self.line}"
        return (
            f"{where}: {self.key_path}: {self.message}"
            if self.key_path
            else f"{where}: {self.message}"
        )

    def __repr__(self) -> str:
        return f"ConfigProblem({str(self)!r})"


class ScenarioError(GripperdError):
    """An invalid scenario file."""

    exit_code: int = EXIT_CONFIG
