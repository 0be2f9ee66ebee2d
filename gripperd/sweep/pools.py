"""Where a sweep's runs execute: local worker processes, or a Dask distributed cluster.

Both pools hand each ``(tag, row)`` to a ``sink`` as its run ends; receiving a row and
handing it on are one step Ctrl-C does not cut.  On Ctrl-C the sweep calls ``cancel()``
(no run starts; it returns how many are in flight), ``drain(sink)`` (their rows) and, on
a second Ctrl-C, ``terminate()``.  The local pool is a small dispatcher over spawned
workers, one run each at a time, so that a worker that dies fails its own run alone and
the runs in flight can be waited for or stopped (the standard library's pool cannot);
its workers start with SIGINT blocked, so a terminal's Ctrl-C is the parent's alone.
The Dask pool sends the same function to ``--scheduler ADDRESS`` (the ``cluster``
extra).  Why, and the details: docs/sweep.md.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.connection
import signal
from collections.abc import Callable
from multiprocessing import resource_tracker
from typing import Any, Final, Protocol

from gripperd import __version__
from gripperd.errors import EXIT_USAGE, GripperdError
from gripperd.scenario.format import Scenario
from gripperd.schema import GripperdConfig
from gripperd.sweep import interrupts
from gripperd.sweep.task import run_one
from hal.hot_path import HOT_PATH

MAX_JOBS: Final = 256
"""Most local worker processes."""
CONNECT_TIMEOUT_S: Final = 10.0
"""How long to wait for the Dask scheduler, and for its workers' first answer [s]."""
STOP_TIMEOUT_S: Final = 5.0
"""How long an idle worker may take to exit when told to [s]."""

Task = tuple[int, GripperdConfig, Scenario]
Sink = Callable[[int, dict[str, Any]], None]


class SchedulerError(GripperdError):
    """The Dask scheduler cannot be used (not installed, unreachable, no gripperd there)."""


class SchedulerAddressError(SchedulerError):
    """``--scheduler`` is not an address (a usage error)."""

    exit_code: int = EXIT_USAGE


class Pool(Protocol):
    """What the sweep needs of a pool (a context manager)."""

    where: str  # for people: "2 local worker processes", "the Dask scheduler at ..."
    workers: str  # what the workers run ("gripperd 0.1.0, hot path ...")

    def __enter__(self) -> Pool: ...

    def __exit__(self, *exc: object) -> None: ...

    def run(self, tasks: list[Task], sink: Sink) -> None: ...

    def cancel(self) -> int: ...

    def drain(self, sink: Sink) -> None: ...

    def terminate(self) -> None: ...


def describe() -> str:
    """What this process runs: the version and the hot path (workers report theirs)."""
    return f"gripperd {__version__}, hot path {HOT_PATH.describe()}"


def _died(why: str) -> dict[str, Any]:
    return {"error": f"the worker running it failed: {why}"}


def _work(conn: multiprocessing.connection.Connection) -> None:
    """A local worker: runs each task it receives until it receives None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    while True:
        try:
            task = conn.recv()
        except EOFError:  # the parent is gone
            return
        if task is None:
            return
        tag, config, scenario = task
        conn.send((tag, run_one(config, scenario)))


class _Worker:
    """One worker process and its pipe; ``tag`` is the run it has, if any."""

    def __init__(self, ctx: Any) -> None:
        self.conn, theirs = ctx.Pipe()
        self.process = ctx.Process(target=_work, args=(theirs,), daemon=True)
        # The first spawn starts multiprocessing's resource tracker, which unblocks SIGINT
        # on its way out: started before, it leaves the block below alone.
        resource_tracker.ensure_running()
        with interrupts.held_from_children():
            self.process.start()
        theirs.close()
        self.tag: int | None = None

    def stop(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.send(None)

    def kill(self) -> None:
        self.process.terminate()
        self.process.join(STOP_TIMEOUT_S)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


class LocalPool:
    """``jobs`` spawned worker processes (this process itself for ``jobs`` 1)."""

    def __init__(self, jobs: int) -> None:
        if not 1 <= jobs <= MAX_JOBS:
            raise GripperdError(f"--jobs {jobs}: 1..{MAX_JOBS} worker processes")
        self.jobs = jobs
        self.where = "this process" if jobs == 1 else f"{jobs} local worker processes"
        self.workers = describe()
        self._ctx = multiprocessing.get_context("spawn")
        self._workers: list[_Worker] = []
        self._queue: list[Task] = []
        self._cancelled = False

    def __enter__(self) -> LocalPool:
        return self

    def __exit__(self, *exc: object) -> None:
        for w in self._workers:
            w.stop()
        for w in self._workers:
            w.process.join(STOP_TIMEOUT_S)
            w.kill()  # at once for those that exited
        self._workers = []

    def run(self, tasks: list[Task], sink: Sink) -> None:
        if self.jobs == 1:
            for tag, config, scenario in tasks:
                row = run_one(config, scenario)  # Ctrl-C: this run is not a row
                with interrupts.deferred():
                    sink(tag, row)
            return
        self._queue = list(reversed(tasks))  # popped from the end: in the given order
        while len(self._workers) < min(self.jobs, len(tasks)):
            self._workers.append(_Worker(self._ctx))
        for w in list(self._workers):  # a copy: _dispatch replaces a worker found dead
            self._dispatch(w)
        self._collect(sink)

    def _dispatch(self, w: _Worker) -> None:
        """Give ``w`` the next run; one that died while idle is replaced first."""
        if not self._queue or self._cancelled:
            return
        task = self._queue.pop()
        try:
            w.conn.send(task)
        except OSError:  # it died idle (killed from outside): a fresh one takes the run
            self._workers.remove(w)
            w.kill()
            w = _Worker(self._ctx)
            self._workers.append(w)
            w.conn.send(task)
        w.tag = task[0]

    def _collect(self, sink: Sink) -> None:
        """Rows as the busy workers finish; each finisher gets the next task."""
        while True:
            busy = [w for w in self._workers if w.tag is not None]
            if not busy:
                return
            waiting: list[Any] = [w.conn for w in busy] + [w.process.sentinel for w in busy]
            ready = set(multiprocessing.connection.wait(waiting))
            for w in busy:
                tag = w.tag
                assert tag is not None
                if w.conn in ready:
                    with interrupts.deferred():  # a row received is a row handed on
                        try:
                            got_tag, row = w.conn.recv()
                        except (EOFError, OSError):
                            got = False  # it died after all: below
                        else:
                            got = True
                            w.tag = None
                            sink(got_tag, row)
                            self._dispatch(w)
                    if got:
                        continue
                if w.process.sentinel in ready or not w.process.is_alive():
                    w.process.join()
                    code = w.process.exitcode
                    self._workers.remove(w)
                    w.kill()
                    with interrupts.deferred():
                        sink(tag, _died(f"its process ended with exit status {code}"))
                    if self._queue and not self._cancelled:
                        fresh = _Worker(self._ctx)
                        self._workers.append(fresh)
                        self._dispatch(fresh)

    def cancel(self) -> int:
        self._cancelled = True
        self._queue = []
        return sum(1 for w in self._workers if w.tag is not None)

    def drain(self, sink: Sink) -> None:
        self._collect(sink)

    def terminate(self) -> None:
        for w in self._workers:
            w.kill()
        self._workers = []


def _probe() -> str:
    """Runs on a Dask worker (sent by reference: the worker imports this module, so one
    without gripperd fails here): what it runs."""
    return describe()


def check_address(address: str) -> None:
    """``tcp://host:port`` or ``tls://host:port`` (the schemes a Dask scheduler serves
    to clients of other machines), else ``SchedulerAddressError``."""
    scheme, sep, rest = address.partition("://")
    host, colon, port = rest.rpartition(":")
    bracketed = host.startswith("[") and host.endswith("]") and len(host) > 2  # IPv6
    if (
        not sep
        or scheme not in ("tcp", "tls")
        or not colon
        or not host
        or not port.isdigit()
        or not (bracketed or ("[" not in host and "]" not in host and ":" not in host))
    ):
        raise SchedulerAddressError(
            f"--scheduler {address[:80]!r}: expected tcp://HOST:PORT (or tls://), "
            "e.g. tcp://10.0.0.5:8786"
        )
    if not 0 < int(port) < 65536:
        raise SchedulerAddressError(f"--scheduler {address[:80]}: port {port} is not 1..65535")


class DaskPool:
    """The workers of the Dask distributed scheduler at ``address`` (``tcp://host:8786``).

    Each worker must run the same gripperd as this process (``describe``): figures of
    another version would not be this sweep's.  On Ctrl-C the runs not done are
    cancelled: the cluster cannot hand back a run in flight, so it runs again on resume.
    """

    def __init__(self, address: str) -> None:
        check_address(address)
        self.address = address
        self.where = f"the Dask scheduler at {address}"
        self.workers = ""
        self._client: Any = None
        self._futures: dict[Any, int] = {}
        self._cancelled = False

    def __enter__(self) -> DaskPool:
        try:
            import distributed  # noqa: PLC0415 - the optional cluster extra
        except ImportError:
            raise SchedulerError(
                "--scheduler needs Dask distributed: pip install 'gripperd[cluster]'"
            ) from None
        try:
            self._client = distributed.Client(
                self.address, timeout=CONNECT_TIMEOUT_S, set_as_default=False
            )
        except Exception as exc:  # OSError, TimeoutError, and what the comm layer raises
            raise SchedulerError(
                f"--scheduler {self.address}: cannot reach the Dask scheduler: {exc}"
            ) from None
        try:
            self._client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S * 6)
            found = self._client.run(_probe)
        except Exception as exc:
            self._close()
            raise SchedulerError(
                f"--scheduler {self.address}: no worker could run gripperd "
                f"(is it installed there?): {type(exc).__name__}: {exc}"
            ) from None
        mine = describe()
        other = {
            addr: text for addr, text in found.items() if text.split(",")[0] != mine.split(",")[0]
        }
        if other:
            addr, text = next(iter(other.items()))
            self._close()
            raise SchedulerError(
                f"--scheduler {self.address}: worker {addr} runs {text}, this is {mine}: "
                "install the same gripperd on every worker"
            )
        self.workers = "; ".join(sorted(set(found.values())))
        return self

    def _close(self) -> None:
        if self._client is not None:
            with contextlib.suppress(Exception):
                self._client.close()
            self._client = None

    def __exit__(self, *exc: object) -> None:
        self._close()

    def run(self, tasks: list[Task], sink: Sink) -> None:
        import distributed  # noqa: PLC0415 - imported by __enter__

        client = self._client
        if not tasks:
            return
        scenario = client.scatter(tasks[0][2], broadcast=True)  # one scenario per sweep
        for tag, config, _ in tasks:
            self._futures[client.submit(run_one, config, scenario, pure=False)] = tag
        try:
            for future in distributed.as_completed(list(self._futures), loop=client.loop):
                tag = self._futures.pop(future)
                if future.cancelled():
                    if self._cancelled:
                        continue
                    raise SchedulerError(
                        f"--scheduler {self.address}: the cluster dropped the sweep's runs "
                        "(the scheduler went away?); the runs that ended are kept, the same "
                        "command again runs the others"
                    )
                with interrupts.deferred():
                    try:
                        row = future.result()
                    except Exception as exc:  # the worker died, or the cluster lost it
                        row = _died(f"{type(exc).__name__}: {exc}")
                    future.release()
                    sink(tag, row)
        except (OSError, TimeoutError) as exc:  # CommClosedError is an OSError
            raise SchedulerError(
                f"--scheduler {self.address}: lost the scheduler ({exc}); the runs that "
                "ended are kept, the same command again runs the others"
            ) from None

    def cancel(self) -> int:
        self._cancelled = True
        if self._client is not None and self._futures:
            with contextlib.suppress(Exception):
                self._client.cancel(list(self._futures))
        self._futures = {}
        return 0

    def drain(self, sink: Sink) -> None:
        pass  # cancel() dropped the runs in flight: a cluster cannot hand them back

    def terminate(self) -> None:
        self.cancel()
