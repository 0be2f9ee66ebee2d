"""What each signal does to gripperd run's loop process (the handlers, not the process)."""

from __future__ import annotations

import signal
from types import SimpleNamespace
from typing import Any, cast

import pytest

from gripperd.daemon.signals import (
    ESTOP_SIGNALS,
    STOP_SIGNALS,
    SignalPolicy,
    StopRequested,
)


class _Loop:
    def __init__(self) -> None:
        self.stopped = False

    def request_stop(self) -> None:
        self.stopped = True


def _policy() -> tuple[SignalPolicy, Any, _Loop]:
    policy = SignalPolicy()
    daemon = SimpleNamespace(signal_estop=None, suspend_requested=False)
    loop = _Loop()
    return policy, daemon, loop


def test_every_killer_is_a_clean_stop_and_usr1_an_estop() -> None:
    names = {s.name for s in STOP_SIGNALS}
    assert {"SIGTERM", "SIGINT", "SIGHUP", "SIGQUIT", "SIGALRM", "SIGPWR", "SIGRTMIN"} <= names
    assert {s.name for s in ESTOP_SIGNALS} == {"SIGUSR1", "SIGUSR2"}
    assert "SIGKILL" not in names  # it cannot be caught: the node's timeout answers for it


def test_a_stop_during_start_up_abandons_it() -> None:
    policy, _, _ = _policy()
    with pytest.raises(StopRequested, match="SIGHUP"):
        policy._handle(signal.SIGHUP, None)
    assert policy.stop_signal == "SIGHUP"


@pytest.mark.process
def test_a_stop_while_running_ends_the_loop_at_its_next_tick() -> None:
    policy, daemon, loop = _policy()
    policy.attach(cast(Any, daemon), cast(Any, loop))
    policy.running()
    policy._handle(signal.SIGQUIT, None)
    assert loop.stopped
    assert policy.stop_signal == "SIGQUIT"
    policy.stopping()
    policy._handle(signal.SIGTERM, None)  # the stop is under way: nothing more
    assert policy.stop_signal == "SIGQUIT"


@pytest.mark.process
def test_an_estop_signal_before_the_daemon_exists_is_kept_for_its_first_tick() -> None:
    policy, daemon, loop = _policy()
    policy._handle(signal.SIGUSR1, None)  # during start-up: no exception, no stop
    assert policy.stop_signal is None
    policy.attach(cast(Any, daemon), cast(Any, loop))
    assert daemon.signal_estop == "SIGUSR1"
    policy.running()
    policy._handle(signal.SIGUSR2, None)
    assert daemon.signal_estop == "SIGUSR2"
    assert not loop.stopped


@pytest.mark.process
def test_ctrl_z_asks_the_loop_to_drop_the_coils_first() -> None:
    policy, daemon, loop = _policy()
    policy.attach(cast(Any, daemon), cast(Any, loop))
    policy._handle(signal.SIGTSTP, None)  # starting: the coils are off anyway
    assert not daemon.suspend_requested
    policy.running()
    policy._handle(signal.SIGTSTP, None)
    assert daemon.suspend_requested


def test_on_the_way_out_every_signal_of_the_policy_is_ignored_by_the_kernel() -> None:
    """The interpreter's finalisation resets Python handlers to SIG_DFL, not SIG_IGN: a
    second gripperd stopped while it finished its exit died of SIGTERM (exit -15)."""
    policy, _, _ = _policy()
    policy.install()
    try:
        policy.ignore_from_now()
        for sig in (*STOP_SIGNALS, *ESTOP_SIGNALS, signal.SIGTSTP):
            assert signal.getsignal(sig) is signal.SIG_IGN, sig.name
    finally:
        policy.restore()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL
