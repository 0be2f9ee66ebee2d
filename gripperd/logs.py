"""structlog set-up: JSON lines for journald, a readable console on a terminal.

Configured once at start-up by the CLI; modules take ``structlog.get_logger(NAME)`` and
every line carries that name as ``component`` (``gripperd.daemon``, ``gripperd.control``,
``hal.node``, ...).  Events are state changes, faults, overruns and commands, never
one per tick.

Under systemd, stderr is a stream to the journal (``$JOURNAL_STREAM`` names it); each
line then starts with the syslog priority ``<N>`` of its level, which journald takes as
the entry's priority and strips (``SyslogLevelPrefix=``, on by default), so
``journalctl -p warning -u gripperd`` shows the faults.  Elsewhere lines are unprefixed.
"""

from __future__ import annotations

import logging
import os
import sys
from dataclasses import dataclass
from typing import Any, Final, Literal, TextIO

import structlog
from structlog.typing import EventDict, WrappedLogger

from hal.keys import param


@dataclass(frozen=True, slots=True)
class LogConfig:
    """Logging (structlog): events, never one per tick."""

    level: Literal["debug", "info", "warning", "error"] = param("info", doc="Lowest level logged")
    format: Literal["auto", "json", "console"] = param(
        "auto", doc="'auto': JSON lines when stdout is not a terminal (journald), else console"
    )
    status_interval_s: float = param(
        5.0,
        doc="Period of the loop-figures status event in the foreground run (0: never)",
        unit="s",
        ge=0,
        le=3600,
    )


#: syslog priorities (sd-daemon(3)) of structlog's levels.
PRIORITIES: Final = {
    "critical": 2,
    "exception": 3,
    "error": 3,
    "warning": 4,
    "warn": 4,
    "info": 6,
    "debug": 7,
}


class _LineLogger:
    """Writes each rendered line with ONE write call, and knows its component's name.

    Both of gripperd's processes share stderr, and under systemd it is unbuffered
    (``PYTHONUNBUFFERED=1``): ``print`` would write the line and its newline separately,
    and the other process's line could land between them.  A single write of less than a
    pipe's buffer (4 KiB) is never split.
    """

    __slots__ = ("_file", "name")

    def __init__(self, file: TextIO, name: str) -> None:
        self._file = file
        self.name = name

    def msg(self, message: str) -> None:
        self._file.write(message + "\n")
        self._file.flush()

    log = debug = info = warn = warning = error = critical = exception = fatal = failure = msg


class _LineLoggerFactory:
    def __init__(self, file: TextIO) -> None:
        self._file = file

    def __call__(self, *args: Any) -> _LineLogger:
        name = args[0] if args and isinstance(args[0], str) else "gripperd"
        return _LineLogger(self._file, name)


def _add_component(logger: WrappedLogger, _method: str, event: EventDict) -> EventDict:
    event.setdefault("component", getattr(logger, "name", "gripperd"))
    return event


def to_journal(stream: TextIO, environ: dict[str, str] | None = None) -> bool:
    """Whether ``stream`` is the journal stream systemd connected (``$JOURNAL_STREAM``)."""
    value = (os.environ if environ is None else environ).get("JOURNAL_STREAM", "")
    dev, _, ino = value.partition(":")
    try:
        st = os.fstat(stream.fileno())
        return (st.st_dev, st.st_ino) == (int(dev), int(ino))
    except (OSError, ValueError, AttributeError):
        return False


class _PriorityPrefix:
    """The last step: ``<N>`` before the rendered line, N the level's priority."""

    def __init__(self, renderer: Any) -> None:
        self._renderer = renderer

    def __call__(self, logger: WrappedLogger, method: str, event: EventDict) -> str:
        priority = PRIORITIES.get(str(event.get("level", method)), 6)
        return f"<{priority}>{self._renderer(logger, method, event)}"


def configure_logging(
    level: str = "info", fmt: Literal["auto", "json", "console"] = "auto"
) -> None:
    """Route structlog to stderr at ``level``, as JSON or for a console."""
    stream = sys.stderr
    use_json = fmt == "json" or (fmt == "auto" and not stream.isatty())
    renderer: Any = (
        structlog.processors.JSONRenderer()
        if use_json
        else structlog.dev.ConsoleRenderer(colors=stream.isatty())
    )
    if to_journal(stream):
        renderer = _PriorityPrefix(renderer)
    structlog.configure(
        processors=[
            structlog.contextvars.merge_contextvars,
            structlog.processors.add_log_level,
            _add_component,
            structlog.processors.TimeStamper(fmt="iso", utc=True),
            structlog.processors.format_exc_info,
            renderer,
        ],
        wrapper_class=structlog.make_filtering_bound_logger(
            logging.getLevelNamesMapping()[level.upper()]
        ),
        logger_factory=_LineLoggerFactory(stream),
        cache_logger_on_first_use=True,
    )
