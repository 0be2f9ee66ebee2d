"""Progress of long work on stderr: ``gripperd latency-test``, ``simulate``, ``sweep``,
``gripperctl record``.

On a terminal, one line rewritten in place (at most every ``TTY_EVERY_S``): what is done
of the total, the share, and the time left.  Anywhere else (systemd's journal, a log file,
a pipe) a plain line now and then: when another 10 % is done, but at most one line per
``LOG_MIN_GAP_S`` and at least one per ``LOG_MAX_GAP_S``, so that a 30-minute run says
every minute that it is alive and work shorter than ``LOG_MIN_GAP_S`` prints nothing.
The clock is injectable (tests); numpy-free (gripperctl imports it).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import Final, TextIO

TTY_EVERY_S: Final = 0.25
"""Shortest time between two redraws of the line on a terminal [s]."""
LOG_MIN_GAP_S: Final = 5.0
"""Shortest time between two plain lines (and before the first) [s]."""
LOG_MAX_GAP_S: Final = 60.0
"""Longest time without a plain line while the work goes on [s]."""
LOG_STEP: Final = 0.1
"""A plain line when another tenth of the work is done (within the two gaps above)."""
BAR_CHARS: Final = 24
"""Width of the bar drawn for work counted in items (``unit``)."""


def duration_text(seconds: float) -> str:
    """``42 s``, ``3 min 05 s``, ``1 h 02 min``: a time left, to the second."""
    if not math.isfinite(seconds):
        return "?"
    s = max(0, round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class Progress:
    """Reports ``done`` of ``total`` seconds of work (simulated, measured, recorded), or
    of ``total`` items with ``unit`` (``runs``: a bar, the count and the rate).

    ``label`` starts every line (``latency-test``); ``update(done, note)`` reports, and
    decides by itself whether to write; ``close()`` clears the terminal line so that the
    command's own output starts on a clean line.  ``enabled=False`` (``--quiet``) writes
    nothing.  The time left is the elapsed time scaled by the work left (the rate so far).
    """

    def __init__(
        self,
        label: str,
        total_s: float,
        *,
        stream: TextIO | None = None,
        enabled: bool = True,
        tty: bool | None = None,
        clock: Callable[[], float] = time.monotonic,
        unit: str = "s",
    ) -> None:
        self.label = label
        self.unit = unit
        self.total_s = total_s
        self.stream: TextIO = sys.stderr if stream is None else stream
        self.enabled = enabled
        self.tty = isatty(self.stream) if tty is None else tty
        self._clock = clock
        self._t0 = self._last_write = 0.0
        self._base = 0.0  # work done before the clock started (a resumed sweep's rows)
        self.restart()
        self._last_step = 0
        self._drawn = False
        self.lines = 0
        """Lines written (terminal redraws count one each)."""

    def restart(self, done_s: float = 0.0) -> None:
        """Count the time from now (the work proper starts after some preparation), with
        ``done_s`` already done: the rate and the time left count only what follows."""
        self._base = done_s
        self._t0 = self._clock()
        self._last_write = self._t0 if not self.tty else -math.inf

    def text(self, done_s: float, note: str = "") -> str:
        """The line for ``done_s`` seconds of work done (without writing it)."""
        total = self.total_s
        share = min(1.0, done_s / total) if total > 0 else 1.0
        elapsed = self._clock() - self._t0
        now_done = done_s - self._base
        left = elapsed * (total - done_s) / now_done if now_done > 0 else math.inf
        extra = f", {note}" if note else ""
        if self.unit != "s":
            filled = round(BAR_CHARS * share)
            rate = f"{now_done / elapsed:.3g}" if elapsed > 0 and now_done > 0 else "-"
            return (
                f"{self.label}: [{'#' * filled}{'.' * (BAR_CHARS - filled)}] "
                f"{done_s:.0f} / {total:.0f} {self.unit} ({100 * share:.0f} %){extra}, "
                f"{rate} {self.unit}/s, {duration_text(left)} left"
            )
        return (
            f"{self.label}: {done_s:.1f} / {total:.1f} s ({100 * share:.0f} %){extra}, "
            f"{duration_text(left)} left"
        )

    def update(self, done_s: float, note: str = "") -> None:
        """Report ``done_s``; writes only when the rules of this module say so."""
        if not self.enabled:
            return
        now = self._clock()
        if self.tty:
            if now - self._last_write < TTY_EVERY_S:
                return
            self._write(f"\r{self.text(done_s, note)}\x1b[K")
            self._drawn = True
        else:
            step = int(done_s / self.total_s / LOG_STEP) if self.total_s > 0 else 0
            gap = now - self._last_write
            if not ((step > self._last_step and gap >= LOG_MIN_GAP_S) or gap >= LOG_MAX_GAP_S):
                return
            self._last_step = max(step, self._last_step)
            self._write(self.text(done_s, note) + "\n")
        self._last_write = now

    def close(self) -> None:
        """Clear the terminal line (idempotent); nothing to do for plain lines."""
        if self._drawn:
            self._drawn = False
            self._write("\r\x1b[K")
            self.lines -= 1

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed stderr: progress is not worth failing for
            self.enabled = False
            return
        self.lines += 1


def isatty(stream: TextIO) -> bool:
    """Whether ``stream`` is a terminal (False for a closed or odd one)."""
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False
