"""Ctrl-C around the sweep's few steps that must not be cut in two (docs/sweep.md).

``deferred()``: a SIGINT during the block takes effect at its end, so that a row is in
the file and in memory, or in neither, and a run handed to a worker is known to be
there.  A signal mask would not do: the kernel may hand the signal to another thread
(numpy's), and Python raises it in the main thread all the same; a handler that notes
it does (in the main thread, where Python runs handlers).  ``held_from_children()``:
SIGINT blocked while worker processes start, which inherit the mask (an ignored
disposition would be inherited too, but would lose a Ctrl-C of the parent meanwhile).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """A Ctrl-C during the block is raised at its end."""
    if not _main_thread():
        yield
        return
    caught: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, _frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught and callable(previous):
        previous(signal.SIGINT, None)  # the default handler raises KeyboardInterrupt here


@contextlib.contextmanager
def held_from_children() -> Iterator[None]:
    """SIGINT blocked in this thread during the block: a process started in it keeps the
    signal mask through its exec, so it never takes SIGINT (a worker then ignores it
    for good).  Here the signal is not lost: it waits for the end of the block, or
    another thread takes it and Python raises it in the main thread as always."""
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
