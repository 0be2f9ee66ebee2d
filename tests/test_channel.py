"""The pipes between the control process and the loop: framing, and never blocking."""

from __future__ import annotations

import os

import pytest

from gripperd.daemon import channel as ch
from gripperd.daemon.channel import ChannelEnd, channel_pair


def _pair() -> tuple[ChannelEnd, ChannelEnd]:
    return channel_pair()


def test_messages_cross_in_order_whatever_the_chunks() -> None:
    loop, control = _pair()
    for i in range(50):
        assert control.send({"id": i, "cmd": "jog", "pad": "x" * (i * 37)})
    received: list[ch.Message] = []
    while len(received) < 50:
        assert loop.poll()
        while loop.inbox:
            received.append(loop.inbox.popleft())
    assert [m["id"] for m in received] == list(range(50))
    loop.close()
    control.close()


def test_partial_lines_wait_and_garbage_is_counted_not_raised() -> None:
    r, w = os.pipe()
    end = ChannelEnd(r, os.dup(w))
    os.write(w, b'{"id": 1}\n{"id"')
    assert end.poll()
    assert [m["id"] for m in end.inbox] == [1]
    end.inbox.clear()
    os.write(w, b": 2}\nnot json\n[1, 2]\n")
    assert end.poll()
    assert [m["id"] for m in end.inbox] == [2]
    assert end.garbage == 2
    os.close(w)
    end.close()


def test_a_message_that_is_not_json_is_dropped_not_raised() -> None:
    loop, control = _pair()
    assert not loop.send({"reply": {"alpha_deg": float("nan")}})  # JSON has no NaN
    assert not loop.send({"reply": {1, 2}})
    assert loop.garbage == 2
    loop.close()
    control.close()


def test_a_peer_that_does_not_read_never_blocks_the_sender(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    loop, control = _pair()
    monkeypatch.setattr(ch, "MAX_PENDING_BYTES", 200_000)
    sent = 0
    while loop.send({"pad": "x" * 1000}):  # never waits: fills the pipe, then its buffer
        sent += 1
    assert loop.pending
    assert loop.dropped == 1
    assert sent > 64  # the pipe took its 64 KiB, the buffer the rest
    while True:  # the peer reads again: what was buffered follows
        control.poll()
        loop.flush()
        if not loop.pending:
            break
    control.poll()
    assert len(control.inbox) == sent
    loop.close()
    control.close()


def test_end_of_file_and_a_broken_pipe_mean_the_peer_is_gone() -> None:
    loop, control = _pair()
    control.close()
    assert not loop.poll()
    assert loop.closed
    assert not loop.send({"event": "shutdown"})  # EPIPE, not a SIGPIPE or an exception
    loop.close()
