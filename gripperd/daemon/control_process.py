"""The control process: the control socket, status, recordings, away from the loop.

Forked by ``gripperd run`` first thing, it serves the operators' clients so that nothing
they do takes the loop's time (``status`` carries the backend's diagnostics, which the
loop sends a few times a second), and talks to the loop only through
``gripperd.daemon.shared`` and the channel's pipes.  docs/daemon.md.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import ctypes.util
import grp
import math
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, NoReturn

import structlog

from gripperd.daemon import shared as sh
from gripperd.daemon.channel import ChannelEnd, channel_pair
from gripperd.daemon.commands import Reply, Request, error_reply, protocol_table, state_reply
from gripperd.daemon.control_socket import ControlServer
from gripperd.daemon.recorder import (
    RecordBuffer,
    check_name,
    default_name,
    write_header,
    write_rows,
)
from gripperd.daemon.signals import (
    ESTOP_SIGNALS,
    IGNORED_SIGNALS,
    STOP_SIGNALS,
    SUSPEND_SIGNALS,
)
from gripperd.daemon.states import DaemonState, no_commands
from gripperd.daemon.status import StatusBuilder
from gripperd.display import notable
from gripperd.errors import GripperdError
from gripperd.fileio import PendingFile
from hal.types import N_FINGERS

if TYPE_CHECKING:
    from gripperd.daemon.config import DaemonSetup

#: The control process's niceness: the scheduler prefers the loop when they share a CPU.
CONTROL_NICENESS: Final = 5
#: How long the loop has to start answering once the control process listens [s].
STARTUP_TIMEOUT_S: Final = 30.0
#: How long the parent waits for the control process to finish (a recording to write) [s].
SHUTDOWN_TIMEOUT_S: Final = 20.0
#: Beyond a command's deadline, how long its reply may take to cross the pipe [s].
_REPLY_GRACE_S: Final = 0.25
#: How long a reply to a command the loop has taken may take (a stalled loop) [s].
_TAKEN_WAIT_S: Final = 5.0
#: Commands waiting for the loop at once, at most (beyond: "busy").
_MAX_IN_FLIGHT: Final = 32
#: Command log lines a second, at most (the journal is shared with the loop).
_LOGS_PER_S: Final = 50
#: How far behind the loop the writer streams a recording, and how often [s].
_STREAM_LAG_S: Final = 0.05
_STREAM_EVERY_S: Final = 0.1
#: How often the control process looks at the e-stop acknowledgement and the state [s].
_POLL_S: Final = 0.001
_PR_SET_PDEATHSIG: Final = 1
#: Every signal the loop handles, and the terminal's: the loop's to act on.  The control
#: process ignores them (a Ctrl-C, a hang-up, `systemctl kill` reach every process).
_CHILD_IGNORES: Final = frozenset(
    {*STOP_SIGNALS, *ESTOP_SIGNALS, *SUSPEND_SIGNALS, *IGNORED_SIGNALS} - {signal.SIGTERM}
)


def socket_gid(setup: DaemonSetup) -> int:
    """The operators' group id (the control socket's), or -1."""
    group = setup.control_socket.group
    if group is None:
        return -1
    try:
        return grp.getgrnam(group).gr_gid
    except KeyError:
        return -1  # the socket's bind() refuses and says so


# ----------------------------------------------------------------------------- parent side


class ControlProcess:
    """The loop's handle on the control process: its pid and the loop's channel end."""

    def __init__(self, pid: int, channel: ChannelEnd) -> None:
        self.pid = pid
        self.channel = channel
        self.exit_status: int | None = None

    @classmethod
    def spawn(cls, setup: DaemonSetup, shared: sh.SharedRegion) -> ControlProcess:
        """Fork the control process and wait until its socket listens.

        A problem with the socket (its group, its directory, a process already listening)
        is a ``GripperdError`` with the control process's own words, before any hardware
        is touched.
        """
        loop_end, control_end = channel_pair()
        parent = os.getpid()
        # No signal may run the loop's handlers in the child: block them across the fork,
        # let the child set its own, then unblock (a signal sent meanwhile is not lost).
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, _CHILD_IGNORES)
        try:
            pid = os.fork()
            if pid == 0:  # the control process
                for sig in _CHILD_IGNORES:
                    signal.signal(sig, signal.SIG_IGN)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)  # until its event loop's
                signal.pthread_sigmask(signal.SIG_SETMASK, previous)
                loop_end.close()
                _child_main(setup, shared, control_end, parent)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)
        control_end.close()
        process = cls(pid, loop_end)
        try:
            process._wait_listening()
        except BaseException:
            process.kill()
            raise
        return process

    def _wait_listening(self) -> None:
        import select  # noqa: PLC0415 - start-up only

        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        channel = self.channel
        while time.monotonic() < deadline:
            select.select([channel.read_fd], [], [], max(0.0, deadline - time.monotonic()))
            alive = channel.poll()
            while channel.inbox:
                message = channel.inbox.popleft()
                if message.get("event") == "listening":
                    return
                if message.get("event") == "failed":
                    raise GripperdError(str(message.get("error")))
            if not alive:
                raise GripperdError("the control process exited during start-up")
        raise GripperdError(f"the control socket did not come up within {STARTUP_TIMEOUT_S} s")

    def wait(self, timeout_s: float) -> int | None:
        """Wait up to ``timeout_s`` for the process to exit; its exit status, or None."""
        deadline = time.monotonic() + timeout_s
        while True:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.exit_status = os.waitstatus_to_exitcode(status)
                return self.exit_status
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.01)

    def finish(self, timeout_s: float = SHUTDOWN_TIMEOUT_S) -> None:
        """After the loop's ``shutdown`` message: let it write what is left, then reap it."""
        if self.exit_status is not None:
            return
        self.channel.flush()
        if self.wait(timeout_s) is None:
            self.kill()
        self.channel.close()

    def kill(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, signal.SIGKILL)
        with contextlib.suppress(ChildProcessError):
            _, status = os.waitpid(self.pid, 0)
            self.exit_status = os.waitstatus_to_exitcode(status)
        self.channel.close()


# ----------------------------------------------------------------------------- child side


def _child_main(
    setup: DaemonSetup,
    shared: sh.SharedRegion,
    channel: ChannelEnd,
    parent: int,
) -> NoReturn:
    code = 1
    try:
        _die_with(parent)
        # Second to the loop wherever they share a CPU (without SCHED_FIFO on the loop).
        with contextlib.suppress(OSError):
            os.nice(CONTROL_NICENESS)
        router = ControlRouter(setup, shared, channel, parent=parent)
        server = ControlServer(setup.control_socket, router.handle)
        try:
            server.bind()
        except GripperdError as exc:
            channel.send({"event": "failed", "error": str(exc)})
            channel.flush()
            code = 2
        else:
            channel.send({"event": "listening"})
            asyncio.run(router.run(server))
            code = 0
    except BaseException as exc:  # nothing may escape into the parent's code
        with contextlib.suppress(Exception):
            structlog.get_logger("gripperd.control").exception(
                "control_process_failed", error=repr(exc)
            )
    finally:
        with contextlib.suppress(Exception):
            sys.stderr.flush()
        os._exit(code)


def _die_with(parent: int) -> None:
    """SIGTERM when the parent dies (Linux), and at once if it already has."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGTERM)


class _Recording:
    """A recording asked for: its file (opened at once), its length, its progress.

    The writer thread streams the rows to the file while the loop records (a little
    behind it), so at the end only the last few remain to be written: a long recording
    never makes a stop wait.
    """

    def __init__(self, pending: PendingFile, seconds: float, ticks: int) -> None:
        self.pending = pending
        self.seconds = seconds
        self.ticks = ticks
        self.request_id = 0
        self.taken = False  # the loop took the record command
        self.final_ticks: int | None = None  # set when the loop is done with it
        self.done = threading.Event()
        self.written = 0  # ticks written so far
        self.cut_short = False

    def finish(self, ticks: int, cut_short: bool) -> None:
        """The loop is done: ``ticks`` were recorded (event loop thread)."""
        if self.final_ticks is None:
            self.final_ticks = ticks
            self.cut_short = cut_short
            self.done.set()


class ControlRouter:
    """Answers the control socket's requests; see the module's docstring."""

    def __init__(
        self,
        setup: DaemonSetup,
        shared: sh.SharedRegion,
        channel: ChannelEnd,
        *,
        parent: int | None = None,
        clock: Any = time.monotonic,
    ) -> None:
        self.setup = setup
        self._shared = shared
        self._ints = shared.ints
        self._channel = channel
        self._parent = parent
        self._clock = clock
        self._log = structlog.get_logger("gripperd.control")
        self.table = protocol_table()
        self.status = StatusBuilder(
            shared,
            backend=setup.backend_name,
            hot_path=setup.hot_path,
            rate_hz=setup.rate_hz,
            settled_tolerance_deg=setup.daemon.settled_tolerance_deg,
            clock=clock,
        )
        self._period_s = setup.period_s
        self._record_dir = Path(setup.record.directory)
        self._gid = socket_gid(setup)
        self._pending: dict[int, asyncio.Future[Reply]] = {}
        self._next_id = 1
        self._recording: _Recording | None = None
        self._last_recording: dict[str, Any] | None = None
        #: The backend's diagnostics, as the loop last sent them (a few times a second).
        self._diagnostics: dict[str, Any] = {}
        self._writer: asyncio.Task[None] | None = None
        self._stop: asyncio.Event | None = None
        self._loop_gone = False
        self._writing_pipe = False
        self._logged_this_second = 0
        self._log_second = 0.0
        self._not_logged = 0

    # -- running --------------------------------------------------------------------------
    async def run(self, server: ControlServer) -> None:
        """Serve until the loop says ``shutdown`` or is gone; then finish the recording."""
        loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        loop.add_reader(self._channel.read_fd, self._from_loop)
        loop.add_signal_handler(signal.SIGTERM, self._terminated)
        serving = loop.create_task(server.serve())
        beating = loop.create_task(self._beat())
        reporting = loop.create_task(self._report())
        try:
            await self._stop.wait()
        finally:
            loop.remove_reader(self._channel.read_fd)
            if self._writing_pipe:
                loop.remove_writer(self._channel.write_fd)
            reporting.cancel()
            await server.close()
            serving.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await serving
            await self._finish_recording()
            beating.cancel()

    def _terminated(self) -> None:
        """SIGTERM: the parent coordinates the stop; alone (parent gone), stop now."""
        if self._parent is None or os.getppid() != self._parent:
            self._loop_gone = True
            self._stopping()

    def _stopping(self) -> None:
        if self._stop is not None:
            self._stop.set()

    async def _beat(self) -> None:
        """Tell the loop this process runs: a hung one would lose the socket's e-stop."""
        ints = self._ints
        while True:
            ints[sh.CONTROL_BEAT] += 1
            await asyncio.sleep(sh.CONTROL_BEAT_S)

    async def _report(self) -> None:
        """The periodic ``status`` event, with the loop's percentiles (computed here)."""
        interval = self.setup.status_interval_s
        if interval <= 0:
            return
        while True:
            await asyncio.sleep(interval)
            values, _ = await self._snapshot()
            self._log.info(
                "status",
                state=str(self.status.state()),
                **self.status.loop_figures(values),
                diagnostics=notable(self._diagnostics),
            )

    async def _snapshot(self) -> tuple[list[float], str]:
        """The status snapshot under the lock, waiting for it without blocking the event
        loop (a loop that died holding it: read anyway after ``LOCK_WAIT_S``)."""
        lock = self._shared.lock
        deadline = self._clock() + sh.LOCK_WAIT_S
        while not lock.acquire(False):
            if self._clock() >= deadline:
                return self._shared.snapshot(locked=False)
            await asyncio.sleep(_POLL_S)
        try:
            return self._shared.snapshot(locked=False)
        finally:
            lock.release()

    # -- the pipes ------------------------------------------------------------------------------
    def _send(self, message: dict[str, Any]) -> bool:
        """Send to the loop; what the pipe cannot take now is flushed when it can."""
        channel = self._channel
        if not channel.send(message):
            return False
        if channel.pending and not self._writing_pipe:
            asyncio.get_running_loop().add_writer(channel.write_fd, self._flush_pipe)
            self._writing_pipe = True
        return True

    def _flush_pipe(self) -> None:
        channel = self._channel
        channel.flush()
        if not channel.pending or channel.closed:
            asyncio.get_running_loop().remove_writer(channel.write_fd)
            self._writing_pipe = False

    def _from_loop(self) -> None:
        channel = self._channel
        alive = channel.poll()
        inbox = channel.inbox
        while inbox:
            message = inbox.popleft()
            event = message.get("event")
            if event == "recorded":
                self._recorded(
                    int(message.get("id", 0)),
                    int(message.get("ticks", 0)),
                    bool(message.get("cut_short")),
                )
            elif event == "diagnostics":
                values = message.get("values")
                if isinstance(values, dict):
                    self._diagnostics = values
            elif event == "shutdown":
                self._stopping()
            elif "id" in message:
                rid = message["id"]
                future = self._pending.pop(rid, None)
                reply = message.get("reply")
                if future is not None and not future.done():
                    future.set_result(reply if isinstance(reply, dict) else {"ok": False})
                else:
                    self._log.warning("command_answered_late", id=rid, reply=reply)
        if not alive:
            self._loop_gone = True
            self._stopping()

    # -- requests -----------------------------------------------------------------------------
    async def handle(self, request: Request) -> Reply:
        """Check a request, answer it or hand it to the loop; log every command."""
        error = self.table.check(request)
        if error is not None:
            return error
        cmd = request["cmd"]
        if cmd == "status":
            values, text = await self._snapshot()
            reply = self.status.build(
                self._recording_status(), values, text, diagnostics=self._diagnostics
            )
            store = self.setup.calibration
            reply["calibration"] = store.status() if store is not None else None
            return reply
        state = self.status.state()
        refusal = no_commands(state)
        if cmd == "estop":  # in any state: a loop that is starting latches it first thing
            reply = state_reply(state) if state is DaemonState.SHUTDOWN else await self._estop()
        elif refusal is not None:
            reply = error_reply(refusal.text())
        elif cmd == "record":
            reply = await self._record(request)
        elif cmd == "calibrate":
            reply = await self._calibrate(request)
        else:
            wait_s = self.setup.daemon.reset_timeout_s if cmd == "reset" else 0.0
            reply = await self._forward(request, wait_s)
        return self._logged(request, reply)

    def _logged(self, request: Request, reply: Reply) -> Reply:
        """Log the command, at most ``_LOGS_PER_S`` a second (the journal is shared with
        the loop: a client flooding commands must not flood it)."""
        now = self._clock()
        if now - self._log_second >= 1.0:
            if self._not_logged:
                self._log.warning("commands_not_logged", count=self._not_logged)
            self._log_second, self._logged_this_second, self._not_logged = now, 0, 0
        if self._logged_this_second >= _LOGS_PER_S and request["cmd"] != "estop":
            self._not_logged += 1
            return reply
        self._logged_this_second += 1
        args = {k: v for k, v in request.items() if k != "cmd"}
        if reply.get("ok") is True:
            if "state" in reply:
                args["state"] = reply["state"]
            self._log.info("command", cmd=request["cmd"], **args)
        else:
            self._log.warning(
                "command_refused", cmd=request["cmd"], **args, error=reply.get("error")
            )
        return reply

    async def _estop(self) -> Reply:
        """Bump the shared e-stop counter; the loop latches it at its next tick."""
        ints = self._ints
        target = ints[sh.ESTOP_REQUESTS] + 1
        ints[sh.ESTOP_REQUESTS] = target
        timeout = self.setup.daemon.command_timeout_s
        deadline = self._clock() + timeout
        while ints[sh.ESTOP_ACKS] < target:
            if self._clock() >= deadline:
                return error_reply(
                    f"e-stop requested, but the control loop has not run for {timeout:g} s to "
                    "confirm it (it latches the e-stop first thing when it runs; on can the "
                    "node drops the coils on its own when commands stop)"
                )
            await asyncio.sleep(_POLL_S)
        return state_reply(DaemonState.FAULT)

    async def _forward(self, request: Request, extra_wait_s: float = 0.0) -> Reply:
        """Hand ``request`` to the loop and wait for its reply.

        The loop takes it under the shared lock, or not at all once it is cancelled (here,
        on a timeout, under the same lock): "not applied" is always the truth.
        """
        if len(self._pending) >= _MAX_IN_FLIGHT:
            return error_reply("busy: too many commands waiting for the control loop")
        rid = self._next_id
        self._next_id += 1
        timeout = self.setup.daemon.command_timeout_s
        future: asyncio.Future[Reply] = asyncio.get_running_loop().create_future()
        self._pending[rid] = future
        message = {
            **request,
            "id": rid,
            "deadline": self._clock() + timeout,
            "sent": self._clock(),
            "estops": int(self._ints[sh.ESTOP_REQUESTS]),
        }
        if not self._send(message):
            self._pending.pop(rid, None)
            return error_reply("busy: the control loop is not taking commands")
        self._ints[sh.REQUEST_HINT] += 1
        try:
            async with asyncio.timeout(timeout + _REPLY_GRACE_S):
                return await asyncio.shield(future)
        except TimeoutError:
            pass
        if future.done():
            self._pending.pop(rid, None)
            return future.result()
        if not await self._cancel(rid):  # taken: its reply comes within the loop's tick
            try:
                async with asyncio.timeout(extra_wait_s + _TAKEN_WAIT_S):
                    return await future
            except TimeoutError:
                self._pending.pop(rid, None)
                return error_reply(
                    "timeout: the control loop took the request but has not answered "
                    f"within {_TAKEN_WAIT_S:g} s (it is stalled?); see status"
                )
        self._pending.pop(rid, None)
        return error_reply(
            f"timeout: the control loop did not take the request within {timeout:g} s "
            "(daemon.command_timeout_s); it was not applied"
        )

    async def _cancel(self, rid: int) -> bool:
        """Cancel request ``rid`` unless the loop has taken it; True if cancelled."""
        lock = self._shared.lock
        deadline = self._clock() + sh.LOCK_WAIT_S
        while not lock.acquire(False):
            if self._clock() >= deadline:  # a loop that died holding it takes nothing
                break
            await asyncio.sleep(_POLL_S)
        else:
            try:
                return self._cancel_locked(rid)
            finally:
                lock.release()
        return self._cancel_locked(rid)

    def _cancel_locked(self, rid: int) -> bool:
        ints = self._ints
        if ints[sh.TAKEN_ID] >= rid:
            return False
        ints[sh.CANCELLED_ID] = max(int(ints[sh.CANCELLED_ID]), rid)
        return True

    # -- calibration ---------------------------------------------------------------------------
    async def _calibrate(self, request: Request) -> Reply:
        """Merge a commissioning step into the calibration file (docs/commissioning.md)."""
        store = self.setup.calibration
        if store is None:
            return error_reply("calibrate: this gripperd has no calibration file")
        step, fingers = request["step"], request["fingers"]
        if step not in ("zero", "wiring", "identify"):
            return error_reply(f"calibrate: step must be zero, wiring or identify, got {step!r}")
        if len(fingers) > N_FINGERS or not all(f is None or isinstance(f, dict) for f in fingers):
            return error_reply(
                f"calibrate: fingers must be at most {N_FINGERS} objects or nulls, one per finger"
            )
        try:
            message = await asyncio.to_thread(store.store, step, fingers, request["summary"])
        except ValueError as exc:
            return error_reply(f"calibrate: {exc}")
        except OSError as exc:
            return error_reply(f"calibrate: cannot write {store.path}: {exc.strerror or exc}")
        return {"ok": True, "file": str(store.path), "message": message}

    # -- recordings ---------------------------------------------------------------------------
    async def _record(self, request: Request) -> Reply:
        if self._recording is not None:
            recording = self._recording
            what = "writing" if recording.final_ticks is not None else "recording to"
            return error_reply(f"busy: {what} {recording.pending.path}")
        try:
            recording = await asyncio.to_thread(self._prepare, request)  # a slow mount
        except GripperdError as exc:
            return error_reply(str(exc))
        if self._recording is not None:  # another request won while this one was checked
            recording.pending.discard()
            return error_reply(f"busy: recording to {self._recording.pending.path}")
        self._recording = recording  # busy from now on
        recording.request_id = self._next_id
        reply = await self._forward({"cmd": "record", "ticks": recording.ticks})
        if reply.get("ok") is not True:
            if self._recording is recording:
                self._recording = None
            recording.pending.discard()
            return reply
        recording.taken = True
        self._writer = asyncio.get_running_loop().create_task(self._write(recording))
        return {"ok": True, "path": str(recording.pending.path), "seconds": recording.seconds}

    def _prepare(self, request: Request) -> _Recording:
        """Check a ``record`` request and open its file, before anything is recorded
        (in a thread: the directory may be on a slow mount)."""
        seconds = float(request["seconds"])
        limit = self.setup.record.max_seconds
        if not (math.isfinite(seconds) and 0.0 < seconds <= limit):
            raise GripperdError(
                f"record: seconds must be > 0 and <= {limit:g} (record.max_seconds), "
                f"got {seconds:g}"
            )
        try:
            name = check_name(request.get("name") or default_name())
        except ValueError as exc:
            raise GripperdError(f"record: {exc}") from None
        directory = self._record_dir
        try:
            directory.mkdir(parents=True, exist_ok=True)
            path = directory.resolve() / name
            if path.exists():
                raise GripperdError(
                    f"record: {path} exists already: give another name (a recording is "
                    "never replaced)"
                )
            pending = PendingFile(
                path, mode=self.setup.record.file_mode, gid=self._gid, replace=False
            )
        except OSError as exc:
            raise GripperdError(
                f"record: cannot write in {directory}: {exc.strerror or exc} (record.directory)"
            ) from None
        ticks = max(1, math.ceil(seconds / self._period_s - 1e-9))
        return _Recording(pending, seconds, min(ticks, self._shared.record_ticks))

    def _recorded(self, rid: int, ticks: int, cut_short: bool) -> None:
        """The loop has filled the buffer (or stopped): the writer writes the rest."""
        recording = self._recording
        if recording is not None and recording.request_id == rid:
            recording.finish(ticks, cut_short)

    async def _write(self, recording: _Recording) -> None:
        path = recording.pending.path
        error: str | None = None
        try:
            rows = await asyncio.to_thread(self._stream, recording)
        except FileExistsError:
            rows = 0
            error = (
                f"{path} appeared meanwhile; the recording is kept as {recording.pending.temporary}"
            )
            self._log.error("record_failed", path=str(path), error=error)
        except Exception as exc:  # a full disk must not take the daemon down
            rows = 0
            error = f"{type(exc).__name__}: {exc}"
            recording.pending.discard()
            self._log.error("record_failed", path=str(path), error=error)
        else:
            self._log.info(
                "recorded",
                path=str(path),
                rows=rows,
                seconds=recording.seconds,
                cut_short=recording.cut_short,
            )
        self._last_recording = {
            "active": False,
            "path": str(path),
            "seconds": recording.seconds,
            "rows": rows,
            "error": error,
        }
        self._recording = None

    def _stream(self, recording: _Recording) -> int:
        """The writer thread: rows a little behind the loop, then the rest, then commit."""
        buffer = RecordBuffer(self._shared.record_ticks, self._shared.record)
        ints = self._ints
        out = recording.pending.file
        write_header(out)
        lag = max(2, math.ceil(_STREAM_LAG_S / self._period_s))
        t0: float | None = None
        while True:
            final = recording.final_ticks if recording.done.wait(_STREAM_EVERY_S) else None
            upto = final if final is not None else int(ints[sh.RECORD_TICKS]) - lag
            if upto > recording.written:
                values = buffer.values(upto)
                if t0 is None:
                    t0 = float(values[0, 0])
                write_rows(values[recording.written : upto], t0, out)
                recording.written = upto
            if final is not None:
                break
        recording.pending.commit()
        return recording.written * N_FINGERS

    async def _finish_recording(self) -> None:
        """At the end: write what the loop recorded, even if it is gone without a word;
        remove the file of a recording the loop never took."""
        recording = self._recording
        if recording is not None:
            if not recording.taken:
                recording.pending.discard()
                self._recording = None
            elif self._loop_gone:
                recording.finish(int(self._ints[sh.RECORD_TICKS]), True)
        if self._writer is not None:
            await self._writer

    def _recording_status(self) -> dict[str, Any] | None:
        recording = self._recording
        if recording is not None:
            final = recording.final_ticks
            done = final if final is not None else int(self._ints[sh.RECORD_TICKS])
            return {
                "active": True,
                "path": str(recording.pending.path),
                "seconds": recording.seconds,
                "elapsed_s": round(done * self._period_s, 3),
            }
        return self._last_recording
