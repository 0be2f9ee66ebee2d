"""A small ``sd_notify`` client and the watchdog gate the control loop pings through.

``Notifier`` never raises nor blocks (without ``$NOTIFY_SOCKET`` it does nothing);
``WatchdogGate`` pings only from the loop's own ticks, with no thread or timer, so a loop
that stalls is restarted.  docs/daemon.md, *The real-time set-up and systemd's watchdog*.
"""

from __future__ import annotations

import math
import os
import socket
import time
from collections.abc import Callable, MutableMapping
from typing import Final

__all__ = [
    "Notifier",
    "WatchdogGate",
    "format_status",
    "parse_notify_address",
    "parse_watchdog_usec",
]

_READY: Final = b"READY=1"
_WATCHDOG: Final = b"WATCHDOG=1"
_STOPPING: Final = b"STOPPING=1"
_ENV_KEYS: Final = ("NOTIFY_SOCKET", "WATCHDOG_USEC", "WATCHDOG_PID")


def parse_notify_address(value: str | None) -> str | None:
    """The ``socket.sendto`` address of ``$NOTIFY_SOCKET``, or None when there is none.

    A path must be absolute; ``@name`` is the abstract name ``\\0name``.  Anything else
    (empty, relative, the ``vsock:`` addresses of newer systemd) gives None: not ours to
    talk to.
    """
    if not value:
        return None
    if value.startswith("@") and len(value) > 1:
        return "\0" + value[1:]
    if value.startswith("/"):
        return value
    return None


def parse_watchdog_usec(
    usec: str | None, watchdog_pid: str | None = None, pid: int | None = None
) -> float | None:
    """The watchdog interval [s] from ``$WATCHDOG_USEC``/``$WATCHDOG_PID``, or None (off).

    As ``sd_watchdog_enabled(3)``: ``usec`` must be a positive integer; when
    ``watchdog_pid`` is set it must be this process's id (``pid``, default ``os.getpid()``),
    otherwise the watchdog is meant for another process and is off here.
    """
    if usec is None:
        return None
    try:
        value = int(usec.strip(), 10)
    except ValueError:
        return None
    if value <= 0:
        return None
    if watchdog_pid is not None and watchdog_pid.strip():
        try:
            target = int(watchdog_pid.strip(), 10)
        except ValueError:
            return None
        if target != (os.getpid() if pid is None else pid):
            return None
    return value / 1e6


def format_status(state: str, **figures: object) -> str:
    """A one-line ``STATUS=`` text: ``"running rate_hz=500 overruns=0"``.

    Floats are printed with 4 significant digits; figures keep the order given.
    """
    parts = [state]
    for key, value in figures.items():
        text = f"{value:.4g}" if isinstance(value, float) else str(value)
        parts.append(f"{key}={text}")
    return " ".join(parts)


class Notifier:
    """Sends ``sd_notify`` datagrams to one address; a no-op when ``address`` is None.

    ``sent`` and ``errors`` count datagrams delivered to the socket and those dropped;
    ``last_errno`` is the errno of the last failure (None when there has been none).
    """

    __slots__ = ("_address", "_sock", "_watchdog_s", "errors", "last_errno", "sent")

    def __init__(self, address: str | None, *, watchdog_s: float | None = None) -> None:
        """A notifier for the ``sendto`` address ``address`` (see ``parse_notify_address``).

        ``watchdog_s`` is the watchdog interval [s] systemd enforces (None: no watchdog).
        Creating the socket can fail (``RestrictAddressFamilies=`` without ``AF_UNIX``, no
        file descriptors left): that is counted as an error and the notifier stays mute.
        """
        self._address = address
        self._watchdog_s = watchdog_s
        self._sock: socket.socket | None = None
        self.sent = 0
        self.errors = 0
        self.last_errno: int | None = None
        if address is not None:
            try:
                sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                sock.setblocking(False)
            except OSError as exc:
                self._fail(exc)
            else:
                self._sock = sock

    @classmethod
    def from_environment(
        cls,
        environ: MutableMapping[str, str] | None = None,
        *,
        unset_environment: bool = False,
        pid: int | None = None,
    ) -> Notifier:
        """The notifier systemd asked for in ``environ`` (default ``os.environ``).

        No ``$NOTIFY_SOCKET``: a notifier that does nothing.  ``unset_environment`` removes
        ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID`` from ``environ`` so that
        child processes do not inherit them (as ``sd_notify(unset_environment=1)``).
        ``pid`` replaces ``os.getpid()`` in the ``$WATCHDOG_PID`` check.
        """
        env: MutableMapping[str, str] = os.environ if environ is None else environ
        address = parse_notify_address(env.get("NOTIFY_SOCKET"))
        watchdog_s = parse_watchdog_usec(env.get("WATCHDOG_USEC"), env.get("WATCHDOG_PID"), pid)
        if unset_environment:
            for key in _ENV_KEYS:
                env.pop(key, None)
        return cls(address, watchdog_s=watchdog_s if address is not None else None)

    @property
    def enabled(self) -> bool:
        """Whether datagrams are sent at all (a socket address and a socket)."""
        return self._sock is not None

    def watchdog_interval_s(self) -> float | None:
        """The watchdog interval [s] systemd enforces, or None when it enforces none.

        Ping at least every half of it (``WatchdogGate`` does, by default).
        """
        return self._watchdog_s

    def send(self, state: str | bytes) -> bool:
        """Send one datagram of ``KEY=VALUE`` lines; False when it was not delivered."""
        sock, address = self._sock, self._address
        if sock is None or address is None:
            return False
        data = state.encode("utf-8") if isinstance(state, str) else state
        try:
            sock.sendto(data, address)
        except OSError as exc:
            self._fail(exc)
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        """``READY=1`` (with ``STATUS=`` when given): start-up is complete."""
        if status is None:
            return self.send(_READY)
        return self.send("READY=1\nSTATUS=" + _one_line(status))

    def status(self, text: str) -> bool:
        """``STATUS=text``: the free-form line ``systemctl status`` shows."""
        return self.send("STATUS=" + _one_line(text))

    def watchdog(self) -> bool:
        """``WATCHDOG=1``: the keep-alive ping.  Call it through ``WatchdogGate``."""
        return self.send(_WATCHDOG)

    def stopping(self, status: str | None = None) -> bool:
        """``STOPPING=1`` (with ``STATUS=`` when given): shutdown has begun."""
        if status is None:
            return self.send(_STOPPING)
        return self.send("STOPPING=1\nSTATUS=" + _one_line(status))

    def extend_timeout(self, seconds: float) -> bool:
        """``EXTEND_TIMEOUT_USEC=``: ask for ``seconds`` more of start-up (or stop) time."""
        if not (seconds > 0.0 and math.isfinite(seconds)):
            return False
        return self.send(f"EXTEND_TIMEOUT_USEC={round(seconds * 1e6)}")

    def close(self) -> None:
        """Close the socket; later calls are no-ops."""
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()

    def _fail(self, exc: OSError) -> None:
        self.errors += 1
        self.last_errno = exc.errno


def _one_line(text: str) -> str:
    # A newline would start a new assignment: a STATUS text could otherwise inject one.
    return text.replace("\r", " ").replace("\n", " ")


class WatchdogGate:
    """Passes the loop's progress on to systemd as ``WATCHDOG=1``, at most once a period.

    Call ``tick(healthy)`` from the loop, once per tick, on the loop's own thread.  It
    pings when ``healthy`` is true and at least ``period_s`` has passed since the last
    ping (the first healthy call pings at once), and does nothing otherwise: the cost of a
    tick without a ping is a clock read (none when ``now`` is passed) and a comparison.

    There is no thread and no timer here, and there must be none elsewhere: the ping has
    to come from the loop's own progress, so that a stalled loop stops the pings and
    systemd restarts the service.  While ``healthy`` is false no ping is sent however long
    it lasts, so a loop that keeps ticking but overruns or runs on stale positions is
    restarted as well (after ``WatchdogSec``).  ``withheld`` counts the ticks on which a
    ping was due but withheld for health.
    """

    __slots__ = ("_clock", "_last", "_period", "_ping", "pings", "withheld")

    def __init__(
        self,
        notifier: Notifier | Callable[[], object],
        period_s: float | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """A gate pinging through ``notifier`` every ``period_s`` [s] at most.

        ``notifier`` is a ``Notifier`` or any callable that sends the ping.  ``period_s``
        defaults to half the notifier's watchdog interval; with neither (no watchdog
        asked for) the gate is disabled and ``tick`` returns False at once.  ``clock`` is
        the monotonic time source [s] used when ``tick`` is not given ``now``.
        """
        if isinstance(notifier, Notifier):
            ping: Callable[[], object] = notifier.watchdog
            if period_s is None:
                interval = notifier.watchdog_interval_s()
                period_s = None if interval is None or not notifier.enabled else interval / 2
        else:
            ping = notifier
        if period_s is not None and not (period_s > 0.0 and math.isfinite(period_s)):
            raise ValueError(f"ping period must be positive and finite, got {period_s!r}")
        self._ping = ping
        self._period = period_s
        self._clock = clock
        self._last = -math.inf
        self.pings = 0
        self.withheld = 0

    @property
    def enabled(self) -> bool:
        """Whether the gate pings at all (a watchdog was asked for)."""
        return self._period is not None

    @property
    def period_s(self) -> float | None:
        """The minimum time between pings [s], or None when disabled."""
        return self._period

    def tick(self, healthy: bool, now: float | None = None) -> bool:
        """One loop tick: ping if ``healthy`` and a ping is due; True when it pinged.

        ``now`` [s] is the current time on the gate's clock, when the loop has it already.
        """
        period = self._period
        if period is None:
            return False
        if now is None:
            now = self._clock()
        if now - self._last < period:
            return False
        if not healthy:
            self.withheld += 1
            return False
        self._last = now
        self.pings += 1
        self._ping()
        return True
