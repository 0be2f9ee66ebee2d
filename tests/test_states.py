"""The daemon's state machine: its table pair by pair, the diagrams against it, its use.

The expected table is written out here, independently of ``gripperd.daemon.states``; the
README's and docs/control-protocol.md's diagrams are parsed and must hold exactly the
table's changes of state; and the loop's ``Daemon``, in this process on the simulated
gripper, moves as the table says and refuses with its reasons.
"""

from __future__ import annotations

import itertools
import re
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from gripperd.commands.run import _daemon
from gripperd.daemon import shared as sh
from gripperd.daemon.sdnotify import Notifier
from gripperd.daemon.service import Daemon
from gripperd.daemon.states import (
    COMMAND_STATES,
    STATES,
    TABLE,
    DaemonState,
    Event,
    Refusal,
    no_commands,
    transition,
)
from gripperd.protocol.replies import JogReply, StateReply, parse_reply
from gripperd.schema import GripperdConfig

ROOT = Path(__file__).resolve().parents[1]

S, E = DaemonState, Event
NO_START = "gripperd has started already"
_SAME = object()  # the expected outcome "stays in its state"

# One row per state, one column per event, in this order:
COLUMNS = (
    *(E.STARTED, E.STARTED_ENABLED, E.ENABLE, E.DISABLE, E.JOG),
    *(E.RECORD, E.RESET, E.FAULT, E.ESTOP, E.STOP),
)
EXPECTED: dict[DaemonState, tuple[object, ...]] = {
    S.STARTING: (
        *(S.DISABLED, S.ENABLED, "gripperd is starting: no commands now"),
        *("gripperd is starting: no commands now",) * 4,
        *(S.FAULT, S.FAULT, S.SHUTDOWN),
    ),
    S.DISABLED: (
        *(NO_START, NO_START, S.ENABLED, _SAME, "gripper is disabled: enable it first"),
        *(_SAME, _SAME, S.FAULT, S.FAULT, S.SHUTDOWN),
    ),
    S.ENABLED: (
        *(NO_START, NO_START, _SAME, S.DISABLED, _SAME),
        *(_SAME, _SAME, S.FAULT, S.FAULT, S.SHUTDOWN),
    ),
    S.FAULT: (
        *(_SAME, _SAME, "in fault ({fault}): reset first", _SAME),
        "in fault ({fault}): reset, then enable",
        *(_SAME, S.DISABLED, _SAME, _SAME, S.SHUTDOWN),
    ),
    S.SHUTDOWN: (
        *(NO_START, NO_START),
        *("gripperd is shutdown: no commands now",) * 5,
        *(_SAME, _SAME, _SAME),
    ),
}


def _expected(state: DaemonState, event: Event) -> DaemonState | Refusal:
    want = EXPECTED[state][COLUMNS.index(event)]
    if want is _SAME:
        return state
    if isinstance(want, str) and not isinstance(want, DaemonState):
        return Refusal(want)
    assert isinstance(want, DaemonState)
    return want


def test_the_expectation_covers_every_pair() -> None:
    assert set(COLUMNS) == set(Event)
    assert len(COLUMNS) == len(Event)
    assert set(EXPECTED) == set(DaemonState)
    assert all(len(row) == len(COLUMNS) for row in EXPECTED.values())
    assert set(TABLE) == set(DaemonState)
    assert all(set(row) == set(Event) for row in TABLE.values())


@pytest.mark.parametrize(("state", "event"), list(itertools.product(DaemonState, Event)))
def test_every_pair_of_the_table(state: DaemonState, event: Event) -> None:
    assert transition(state, event) == _expected(state, event)


def test_what_the_table_promises() -> None:
    """Read off the table: the rules docs/control-protocol.md states in words."""
    left_fault = {e for e in Event if transition(S.FAULT, e) not in (S.FAULT, S.SHUTDOWN)}
    assert {e for e in left_fault if isinstance(transition(S.FAULT, e), DaemonState)} == {E.RESET}
    assert transition(S.FAULT, E.RESET) is S.DISABLED  # always back to disabled
    assert all(
        transition(S.SHUTDOWN, e) in (S.SHUTDOWN, no_commands(S.SHUTDOWN))
        or e
        in (
            E.STARTED,
            E.STARTED_ENABLED,
        )
        for e in Event
    )
    for state in (S.STARTING, S.DISABLED, S.ENABLED):  # a fault is never refused
        assert transition(state, E.FAULT) is S.FAULT
        assert transition(state, E.ESTOP) is S.FAULT
    assert [s for s in DaemonState if transition(s, E.JOG) is s] == [S.ENABLED]


def test_states_that_take_no_commands_refuse_every_one() -> None:
    assert set(DaemonState) - COMMAND_STATES == {S.STARTING, S.SHUTDOWN}
    for state in DaemonState:
        refusal = no_commands(state)
        assert (refusal is None) == (state in COMMAND_STATES)
        if refusal is not None:
            assert refusal.text() == f"gripperd is {state}: no commands now"


def test_a_refusal_names_the_fault() -> None:
    refusal = transition(S.FAULT, E.ENABLE)
    assert isinstance(refusal, Refusal)
    assert refusal.text("estop: {x} by SIGUSR1") == "in fault (estop: {x} by SIGUSR1): reset first"


def test_the_published_order_of_the_states() -> None:
    """``shared.STATE`` holds an index into ``STATES``: its order is part of the seam."""
    assert [str(s) for s in STATES] == ["starting", "disabled", "enabled", "fault", "shutdown"]


# ----------------------------------------------------------------------------- the diagrams

_ARROW = re.compile(r"\s*--\s*(.+?)\s*-->\s*")


def diagram_edges(text: str) -> set[tuple[str, str, str]]:
    """The (state, event, state) edges of the first indented block drawn with ``-->``.

    ``a, b --e1, e2--> c --e3--> d`` says a and b go to c on e1 and on e2, c to d on e3;
    ``any state`` is every state; ``(...)`` is a comment; a loop onto itself is dropped.
    """
    lines: list[str] = []
    for line in text.splitlines():
        if line.startswith("    ") and "-->" in line:
            lines.append(line)
        elif lines:
            break
    assert lines, "no state diagram found"
    edges: set[tuple[str, str, str]] = set()
    for line in lines:
        parts = _ARROW.split(re.sub(r"\([^)]*\)", "", line).strip())
        assert len(parts) % 2 == 1, line
        assert len(parts) >= 3, line
        for i in range(0, len(parts) - 2, 2):
            sources, events, targets = (
                _names(parts[i]),
                _names(parts[i + 1]),
                _names(parts[i + 2]),
            )
            edges |= {
                (a, e, b) for a, e, b in itertools.product(sources, events, targets) if a != b
            }
    return edges


def _names(text: str) -> list[str]:
    names: list[str] = []
    for name in (n.strip() for n in text.split(",")):
        names += [str(s) for s in DaemonState] if name == "any state" else [name]
    return names


def table_edges() -> set[tuple[str, str, str]]:
    return {
        (str(state), str(event), str(outcome))
        for state, row in TABLE.items()
        for event, outcome in row.items()
        if isinstance(outcome, DaemonState) and outcome is not state
    }


@pytest.mark.parametrize("doc", ["README.md", "docs/control-protocol.md"])
def test_the_diagram_is_the_table(doc: str) -> None:
    drawn = diagram_edges((ROOT / doc).read_text(encoding="utf-8"))
    table = table_edges()
    assert drawn - table == set(), f"{doc} draws edges the table does not have"
    assert table - drawn == set(), f"{doc} misses edges of the table"


def test_the_diagram_parser_sees_a_wrong_edge() -> None:
    right = "    starting --started--> disabled\n"
    assert diagram_edges(right) == {("starting", "started", "disabled")}
    wrong = "text\n\n    a, any state --e (why)--> b --f, g--> a\n\nmore -->\n"
    names = [str(s) for s in DaemonState]
    assert diagram_edges(wrong) == (
        {("a", "e", "b")} | {(s, "e", "b") for s in names} | {("b", "f", "a"), ("b", "g", "a")}
    )
    assert table_edges() - diagram_edges(right)  # a diagram missing edges is seen


# ----------------------------------------------------------------------------- the daemon


@contextmanager
def in_process(config: GripperdConfig) -> Iterator[tuple[Daemon, sh.SharedRegion]]:
    """The loop's ``Daemon`` on the simulated gripper, ticked by the test, no processes."""
    shared = sh.SharedRegion(config.loop.stats_window, 0)
    daemon = _daemon(config, None, None, Notifier(None), shared, None)
    with daemon.tick.backend:
        daemon.tick.start()
        daemon.started()
        yield daemon, shared
        daemon.stopped()


def state(daemon: Daemon) -> DaemonState:
    return daemon.state


def apply(daemon: Daemon, request: dict[str, Any]) -> dict[str, Any]:
    reply = daemon.apply(request)
    assert reply is not None
    return reply


def _ticks(daemon: Daemon, n: int = 1) -> None:
    for _ in range(n):
        k = daemon.executed
        assert daemon(k, time.monotonic())


def test_the_daemon_moves_as_the_table_says(sim_config: GripperdConfig) -> None:
    with in_process(sim_config) as (d, shared):
        assert state(d) is S.DISABLED
        assert not d.tick.enabled
        jog = {"cmd": "jog", "finger": 0, "alpha_deg": 12.0, "phi_deg": 0.0}
        assert apply(d, jog) == {"ok": False, "error": "gripper is disabled: enable it first"}
        assert apply(d, {"cmd": "disable"}) == {"ok": True, "state": "disabled"}
        assert apply(d, {"cmd": "reset"}) == {"ok": True, "state": "disabled"}  # nothing done
        assert apply(d, {"cmd": "enable"}) == {"ok": True, "state": "enabled"}
        assert d.tick.enabled
        jogged = parse_reply(
            JogReply, apply(d, jog)
        )  # the protocol's reply, as gripperctl reads it
        assert (jogged.finger, jogged.target_alpha_deg) == (0, pytest.approx(12.0))
        _ticks(d, 5)
        shared.ints[sh.ESTOP_REQUESTS] += 1  # the control process's e-stop
        _ticks(d)
        assert state(d) is S.FAULT
        assert not d.tick.enabled
        refused = apply(d, {"cmd": "enable"})
        assert refused["ok"] is False
        assert refused["error"].startswith("in fault (estop: e-stop from the control socket")
        assert refused["error"].endswith("): reset first")
        assert apply(d, {"cmd": "disable"}) == {"ok": True, "state": "fault"}
        assert apply(d, jog)["error"].endswith("): reset, then enable")
        reset = parse_reply(StateReply, apply(d, {"cmd": "reset"}))
        assert reset.state is S.DISABLED
        assert state(d) is S.DISABLED
    assert state(d) is S.SHUTDOWN


def test_a_fault_latched_in_this_tick_meets_the_commands_of_this_tick(
    sim_config: GripperdConfig,
) -> None:
    """Before the tick's end makes it the state, a latched fault already refuses an
    enable and a jog, a disable leaves it a fault, and its reset lands in disabled."""
    with in_process(sim_config) as (d, _):
        assert apply(d, {"cmd": "enable"})["state"] == "enabled"
        d.tick.supervisor.trip("a test's fault")
        assert state(d) is S.ENABLED  # not yet: the tick logs it after its write
        assert "in fault (external: a test's fault)" in apply(d, {"cmd": "enable"})["error"]
        jog = {"cmd": "jog", "finger": 1, "dx_deg": 1.0, "dy_deg": 0.0}
        assert "reset, then enable" in apply(d, jog)["error"]
        assert apply(d, {"cmd": "disable"}) == {"ok": True, "state": "fault"}
        d.tick.supervisor.cause_gone()
        assert apply(d, {"cmd": "reset"}) == {"ok": True, "state": "disabled"}
        _ticks(d)
        assert state(d) is S.DISABLED


def test_started_enabled_and_a_second_start_is_a_bug(sim_config: GripperdConfig) -> None:
    shared = sh.SharedRegion(sim_config.loop.stats_window, 0)
    d = _daemon(sim_config, None, None, Notifier(None), shared, None)
    d = Daemon(d.setup, d.tick, Notifier(None), shared, start_enabled=True)
    with d.tick.backend:
        d.tick.start()
        d.started()
        assert state(d) is S.ENABLED
        assert d.tick.enabled
        with pytest.raises(RuntimeError, match="started already"):
            d.started()
        d.stopped()
        d.stopped()  # stopping twice is no change
    assert state(d) is S.SHUTDOWN


def test_an_estop_is_acknowledged_with_the_status_that_shows_it(
    sim_config: GripperdConfig,
) -> None:
    """The control process answers ``estop`` once the loop acknowledges it; a ``status``
    right after must show the fault (beside another make test, it once showed the state
    from before: the acknowledgement went out a tick before the status)."""
    with in_process(sim_config) as (d, shared):
        assert apply(d, {"cmd": "enable"})["state"] == "enabled"
        _ticks(d, 3)
        fault_index = float(STATES.index(S.FAULT))
        target = shared.ints[sh.ESTOP_REQUESTS] + 1
        shared.ints[sh.ESTOP_REQUESTS] = target
        assert shared.lock.acquire(False)  # the control process reads a status meanwhile
        try:
            _ticks(d)
            assert state(d) is S.FAULT  # latched, coils off
            assert d.tick.written == [0, 0, 0]
            assert shared.ints[sh.ESTOP_ACKS] < target  # not published: not acknowledged
            assert shared.status[sh.STATE] != fault_index
        finally:
            shared.lock.release()
        _ticks(d)
        assert shared.ints[sh.ESTOP_ACKS] == target
        assert shared.status[sh.STATE] == fault_index
