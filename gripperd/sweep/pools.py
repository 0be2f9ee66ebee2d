"""Where a sweep's runs execute: local worker processes, or a Dask distributed cluster.

Both pools take ``(tag, config, scenario)`` tasks and yield ``(tag, row)`` as runs end,
in the order they end; a run whose worker died is a row with the error.  ``cancel()``
(Ctrl-C) drops the runs not started.  The local pool is the standard library's process
pool (spawned workers that leave Ctrl-C to the parent); the Dask pool submits the same
function to the scheduler at ``--scheduler ADDRESS`` (the optional ``cluster`` extra:
``pip install 'gripperd[cluster]'``).  docs/sweep.md.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
from collections.abc import Iterator
from typing import Any, Final, Protocol

from gripperd.errors import GripperdError
from gripperd.scenario.format import Scenario
from gripperd.schema import GripperdConfig
from gripperd.sweep.task import ignore_interrupts, run_one

MAX_JOBS: Final = 256
"""Most local worker processes."""
CONNECT_TIMEOUT_S: Final = 10.0
"""How long to wait for the Dask scheduler [s]."""

Task = tuple[int, GripperdConfig, Scenario]


class SchedulerError(GripperdError):
    """The Dask scheduler cannot be used (not installed, unreachable, no gripperd there)."""


class Pool(Protocol):
    """What the sweep needs of a pool (a context manager)."""

    where: str  # for people: "2 local processes", "the Dask scheduler at ..."

    def __enter__(self) -> Pool: ...

    def __exit__(self, *exc: object) -> None: ...

    def results(self, tasks: list[Task]) -> Iterator[tuple[int, dict[str, Any]]]: ...

    def cancel(self) -> None: ...


def _died(exc: BaseException) -> dict[str, Any]:
    return {"error": f"the worker running it failed: {type(exc).__name__}: {exc}"}


class LocalPool:
    """``jobs`` spawned worker processes (this process itself for ``jobs`` 1)."""

    def __init__(self, jobs: int) -> None:
        if not 1 <= jobs <= MAX_JOBS:
            raise GripperdError(f"--jobs {jobs}: 1..{MAX_JOBS} worker processes")
        self.jobs = jobs
        self.where = "this process" if jobs == 1 else f"{jobs} local worker processes"
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None
        self._cancelled = False

    def __enter__(self) -> LocalPool:
        if self.jobs > 1:
            self._pool = concurrent.futures.ProcessPoolExecutor(
                self.jobs,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=ignore_interrupts,
            )
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def results(self, tasks: list[Task]) -> Iterator[tuple[int, dict[str, Any]]]:
        if self._pool is None:
            for tag, config, scenario in tasks:
                if self._cancelled:
                    return
                yield tag, run_one(config, scenario)
            return
        futures = {self._pool.submit(run_one, c, s): tag for tag, c, s in tasks}
        for future in concurrent.futures.as_completed(futures):
            if future.cancelled():
                continue
            exc = future.exception()
            yield futures[future], (_died(exc) if exc is not None else future.result())

    def cancel(self) -> None:
        self._cancelled = True
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)


def _probe() -> str:
    """Runs on a Dask worker: its gripperd and hot path."""
    from gripperd import __version__  # noqa: PLC0415 - on the worker
    from hal.hot_path import HOT_PATH  # noqa: PLC0415

    return f"gripperd {__version__}, hot path {HOT_PATH.describe()}"


class DaskPool:
    """The workers of the Dask distributed scheduler at ``address`` (``tcp://host:8786``)."""

    def __init__(self, address: str) -> None:
        self.address = address
        self.where = f"the Dask scheduler at {address}"
        self.workers = ""  # what the first worker runs, once connected
        self._client: Any = None
        self._futures: list[Any] = []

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
        except (OSError, TimeoutError, ValueError) as exc:
            raise SchedulerError(
                f"--scheduler {self.address}: cannot reach the Dask scheduler: {exc}"
            ) from None
        try:
            self.workers = self._client.submit(_probe, pure=False).result(
                timeout=CONNECT_TIMEOUT_S * 6
            )
        except Exception as exc:
            self._client.close()
            raise SchedulerError(
                f"--scheduler {self.address}: a worker could not run gripperd "
                f"(is it installed there?): {type(exc).__name__}: {exc}"
            ) from None
        return self

    def __exit__(self, *exc: object) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def results(self, tasks: list[Task]) -> Iterator[tuple[int, dict[str, Any]]]:
        import distributed  # noqa: PLC0415 - imported by __enter__

        client = self._client
        by_key: dict[str, int] = {}
        for tag, config, scenario in tasks:
            future = client.submit(run_one, config, scenario, pure=False)
            by_key[future.key] = tag
            self._futures.append(future)
        try:
            for future in distributed.as_completed(self._futures, loop=client.loop):
                if future.cancelled():
                    continue
                tag = by_key[future.key]
                try:
                    row = future.result()
                except Exception as exc:  # the worker died, or the cluster lost the task
                    row = _died(exc)
                yield tag, row
        except (OSError, TimeoutError) as exc:  # CommClosedError is an OSError
            raise SchedulerError(
                f"--scheduler {self.address}: lost the scheduler ({exc}); the runs that "
                "ended are kept, the same command again runs the others"
            ) from None

    def cancel(self) -> None:
        if self._client is not None and self._futures:
            self._client.cancel(self._futures)
