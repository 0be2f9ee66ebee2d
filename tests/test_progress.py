"""``gripperd.progress``: when it writes, what, on a terminal and in a log (injected clock)."""

from __future__ import annotations

import io

from gripperd.progress import LOG_MAX_GAP_S, LOG_MIN_GAP_S, Progress, duration_text


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_duration_text() -> None:
    assert duration_text(0.4) == "0 s"
    assert duration_text(42.4) == "42 s"
    assert duration_text(185) == "3 min 05 s"
    assert duration_text(3725) == "1 h 02 min"
    assert duration_text(float("inf")) == "?"


def test_terminal_line_is_redrawn_in_place_and_cleared() -> None:
    clock, out = Clock(), io.StringIO()
    p = Progress("simulate", 60.0, stream=out, tty=True, clock=clock)
    p.update(0.0)  # the first report is drawn at once
    assert out.getvalue() == "\rsimulate: 0.0 / 60.0 s (0 %), ? left\x1b[K"
    clock.t += 0.1
    p.update(3.0)  # within 0.25 s of the last draw: not drawn
    clock.t += 0.2
    p.update(6.0, "1000 Hz")
    assert out.getvalue().endswith("\rsimulate: 6.0 / 60.0 s (10 %), 1000 Hz, 3 s left\x1b[K")
    assert p.lines == 2
    p.close()
    assert out.getvalue().endswith("\r\x1b[K")  # the command's own output starts clean
    p.close()
    assert out.getvalue().count("\r\x1b[K") == 1


def test_log_lines_every_tenth_within_the_gaps() -> None:
    clock, out = Clock(), io.StringIO()
    p = Progress("latency-test", 1800.0, stream=out, tty=False, clock=clock)

    def at(t: float, done: float) -> None:
        clock.t = 100.0 + t
        p.update(done, "1000 Hz")

    at(0.0, 0.0)
    at(LOG_MIN_GAP_S - 0.1, 200.0)  # a tenth is done, but too soon after the start
    assert out.getvalue() == ""
    at(LOG_MIN_GAP_S, 200.0)
    assert out.getvalue() == "latency-test: 200.0 / 1800.0 s (11 %), 1000 Hz, 40 s left\n"
    at(LOG_MIN_GAP_S + 1, 210.0)  # the same tenth: nothing
    at(LOG_MIN_GAP_S + 30, 300.0)  # nothing new at 16 %, 30 s after: nothing
    assert p.lines == 1
    at(LOG_MIN_GAP_S + LOG_MAX_GAP_S, 310.0)  # no new tenth, but a minute went by
    assert p.lines == 2
    at(LOG_MIN_GAP_S + LOG_MAX_GAP_S + 6, 400.0)  # 22 %: a new tenth, 6 s after
    assert p.lines == 3
    assert all(line.startswith("latency-test: ") for line in out.getvalue().splitlines())
    assert "\r" not in out.getvalue()
    p.close()  # nothing to clear in a log
    assert p.lines == 3


def test_short_work_in_a_log_prints_nothing_and_quiet_never() -> None:
    clock, out = Clock(), io.StringIO()
    p = Progress("record", 2.0, stream=out, tty=False, clock=clock)
    for i in range(11):
        clock.t = 100.0 + 0.2 * i
        p.update(0.2 * i)
    q = Progress("record", 2.0, stream=out, tty=True, clock=clock, enabled=False)
    q.update(1.0)
    q.close()
    assert out.getvalue() == ""


def test_restart_counts_the_time_left_from_the_work_proper() -> None:
    clock, out = Clock(), io.StringIO()
    p = Progress("latency-test", 10.0, stream=out, tty=True, clock=clock)
    clock.t += 50.0  # preparing for 50 s
    p.restart()
    clock.t += 2.0
    p.update(2.0)
    assert "8 s left" in out.getvalue()


def test_a_closed_stream_turns_it_off() -> None:
    out = io.StringIO()
    out.close()
    p = Progress("simulate", 1.0, stream=out, tty=True, clock=Clock())
    p.update(0.5)  # no ValueError
    assert not p.enabled
