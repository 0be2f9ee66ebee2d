"""What each signal does to ``gripperd run``: every one ends with the coils off.

A handler only sets flags (or raises during start-up); the loop acts on them and logs the
signal once.  Each signal and its exit status: docs/daemon.md, *Signals*.
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from typing import TYPE_CHECKING, Final

if TYPE_CHECKING:
    from types import FrameType

    from gripperd.daemon.service import Daemon
    from gripperd.loop.fixed_rate import FixedRateLoop


def _existing(*names: str) -> tuple[signal.Signals, ...]:
    return tuple(getattr(signal, n) for n in names if hasattr(signal, n))


def _realtime() -> Iterator[signal.Signals]:
    for n in range(signal.SIGRTMIN, signal.SIGRTMAX + 1):
        try:
            yield signal.Signals(n)
        except ValueError:
            continue


STOP_SIGNALS: Final = (
    *_existing(
        "SIGTERM",
        "SIGINT",
        "SIGHUP",
        "SIGQUIT",
        "SIGPWR",
        "SIGALRM",
        "SIGVTALRM",
        "SIGPROF",
        "SIGXCPU",
        "SIGIO",
    ),
    *_realtime(),
)
ESTOP_SIGNALS: Final = _existing("SIGUSR1", "SIGUSR2")
SUSPEND_SIGNALS: Final = _existing("SIGTSTP")
IGNORED_SIGNALS: Final = _existing("SIGTTIN", "SIGTTOU")


class StopRequested(BaseException):
    """A stop signal arrived during start-up: abandon it (coils off on the way out)."""

    def __init__(self, signal_name: str) -> None:
        super().__init__(f"stopped by {signal_name} during start-up")
        self.signal_name = signal_name


class SignalPolicy:
    """The handlers of ``gripperd run``; see the module's docstring.

    ``install()`` once, in the main thread, before anything else starts; ``attach`` the
    daemon and its loop once they exist; ``running()`` just before the loop runs and
    ``stopping()`` once it has returned (further stop signals are then ignored: the stop
    is under way).  ``restore()`` puts the previous handlers back.
    """

    def __init__(self) -> None:
        self.phase = "starting"
        #: The first stop signal's name (None: none came).
        self.stop_signal: str | None = None
        self._daemon: Daemon | None = None
        self._loop: FixedRateLoop | None = None
        self._early_estop: str | None = None
        self._previous: dict[signal.Signals, object] = {}

    def install(self) -> None:
        for sig in (*STOP_SIGNALS, *ESTOP_SIGNALS, *SUSPEND_SIGNALS):
            self._previous[sig] = signal.signal(sig, self._handle)
        for sig in IGNORED_SIGNALS:
            self._previous[sig] = signal.signal(sig, signal.SIG_IGN)

    def ignore_from_now(self) -> None:
        """Every signal of the policy ignored by the kernel, for the process's last steps.

        The interpreter's finalisation puts SIG_DFL back for every Python handler (not for
        SIG_IGN), so a stop signal in those last milliseconds would otherwise kill the
        process (exit -15) after it had stopped cleanly.
        """
        for sig in (*STOP_SIGNALS, *ESTOP_SIGNALS, *SUSPEND_SIGNALS):
            signal.signal(sig, signal.SIG_IGN)

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)  # type: ignore[arg-type]  # what signal() returned
        self._previous.clear()

    def attach(self, daemon: Daemon, loop: FixedRateLoop) -> None:
        self._daemon = daemon
        self._loop = loop
        if self._early_estop is not None:  # latched at the first tick
            daemon.signal_estop = self._early_estop

    def running(self) -> None:
        self.phase = "running"
        if self.stop_signal is not None and self._loop is not None:
            self._loop.request_stop()

    def stopping(self) -> None:
        self.phase = "stopping"

    def _handle(self, signum: int, frame: FrameType | None) -> None:  # noqa: ARG002
        name = signal.Signals(signum).name
        if signum in ESTOP_SIGNALS:
            if self._daemon is not None:
                self._daemon.signal_estop = name
            else:
                self._early_estop = name
            return
        if signum in SUSPEND_SIGNALS:
            if self._daemon is not None and self.phase == "running":
                self._daemon.suspend_requested = True
            return
        if self.phase == "stopping":
            return
        if self.stop_signal is None:
            self.stop_signal = name
        if self.phase == "starting":
            raise StopRequested(name)
        if self._loop is not None:
            self._loop.request_stop()
