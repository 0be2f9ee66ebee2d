"""The control process: the control socket, status, recordings, away from the loop.

``gripperd run`` forks it first thing, while it is still a single thread, so that nothing
an operator's client does (connections, floods, a slow reader, a 60 s recording written
to disk) takes the loop's interpreter or its time.  It talks to the loop only through
``gripperd.daemon.shared`` (status, e-stop counter, recording buffer) and the channel's
pipes (docs/daemon.md):

- ``status`` is built here from the published snapshot;
- ``estop`` bumps the shared e-stop counter, which the loop reads at the top of every
  tick, and waits for its acknowledgement (never queued behind other commands);
- ``record`` is checked here (name, directory, an existing file), its file is opened at
  once, the loop fills the shared buffer, and this process writes the CSV;
- every other command goes to the loop through the pipe, with a deadline after which the
  loop will not apply it.

The process ignores the terminal's signals (Ctrl-C, Ctrl-Z, a hang-up reach the whole
process group; the loop decides) and stops when the loop says so, or when the loop is
gone (end of file on its pipe, or the parent-death signal), writing whatever was recorded.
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
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, NoReturn

import structlog

from gripperd.daemon import shared as sh
from gripperd.daemon.channel import ChannelEnd, channel_pair
from gripperd.daemon.commands import CommandTable, Reply, Request, error_reply
from gripperd.daemon.control_socket import ControlServer
from gripperd.daemon.recorder import RecordBuffer, check_name, default_name, write_csv
from gripperd.daemon.service import DaemonState
from gripperd.daemon.status import StatusBuilder
from gripperd.errors import GripperdError
from gripperd.fileio import PendingFile

if TYPE_CHECKING:
    from gripperd.config.schema import GripperdConfig

#: The commands of the control socket, with their arguments (docs/control-protocol.md).
COMMANDS: Final[dict[str, tuple[dict[str, Any], dict[str, Any]]]] = {
    "status": ({}, {}),
    "enable": ({}, {}),
    "disable": ({}, {}),
    "estop": ({}, {}),
    "reset": ({}, {}),
    "jog": (
        {"finger": int},
        {"alpha_deg": float, "phi_deg": float, "dx_deg": float, "dy_deg": float},
    ),
    "record": ({"seconds": float}, {"name": str}),
}

#: The control process's niceness: the scheduler prefers the loop when they share a CPU.
CONTROL_NICENESS: Final = 10
#: How long the loop has to start answering once the control process listens [s].
STARTUP_TIMEOUT_S: Final = 30.0
#: How long the parent waits for the control process to finish (a recording to write) [s].
SHUTDOWN_TIMEOUT_S: Final = 20.0
#: Beyond a command's deadline, how long its reply may take to cross the pipe [s].
_REPLY_GRACE_S: Final = 0.25
#: How often the control process looks at the e-stop acknowledgement and the state [s].
_POLL_S: Final = 0.001
_PR_SET_PDEATHSIG: Final = 1
#: Signals the whole process group gets from a terminal: the loop's to handle.
_IGNORED: Final = (
    signal.SIGINT,
    signal.SIGHUP,
    signal.SIGQUIT,
    signal.SIGUSR1,
    signal.SIGUSR2,
    signal.SIGTSTP,
    signal.SIGTTIN,
    signal.SIGTTOU,
)


def command_table() -> CommandTable:
    """The table that checks every request's command and arguments."""
    table = CommandTable()
    for name, (required, optional) in COMMANDS.items():
        table.add(name, required=required, optional=optional)
    return table


def socket_gid(config: GripperdConfig) -> int:
    """The operators' group id (the control socket's), or -1."""
    group = config.control_socket.group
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
    def spawn(cls, config: GripperdConfig, shared: sh.SharedRegion) -> ControlProcess:
        """Fork the control process and wait until its socket listens.

        A problem with the socket (its group, its directory, a process already listening)
        is a ``GripperdError`` with the control process's own words, before any hardware
        is touched.
        """
        loop_end, control_end = channel_pair()
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # the control process
            loop_end.close()
            _child_main(config, shared, control_end, parent)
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
    config: GripperdConfig,
    shared: sh.SharedRegion,
    channel: ChannelEnd,
    parent: int,
) -> NoReturn:
    code = 1
    try:
        for sig in _IGNORED:
            signal.signal(sig, signal.SIG_IGN)
        _die_with(parent)
        # Second to the loop wherever they share a CPU (without SCHED_FIFO on the loop).
        with contextlib.suppress(OSError):
            os.nice(CONTROL_NICENESS)
        router = ControlRouter(config, shared, channel, parent=parent)
        server = ControlServer(config.control_socket, router.handle)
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
    """A recording asked for: its file (opened at once), its length, its progress."""

    def __init__(self, pending: PendingFile, seconds: float, ticks: int) -> None:
        self.pending = pending
        self.seconds = seconds
        self.ticks = ticks
        self.writing = False


class ControlRouter:
    """Answers the control socket's requests; see the module's docstring."""

    def __init__(
        self,
        config: GripperdConfig,
        shared: sh.SharedRegion,
        channel: ChannelEnd,
        *,
        parent: int | None = None,
        clock: Any = time.monotonic,
    ) -> None:
        self.config = config
        self._shared = shared
        self._ints = shared.ints
        self._channel = channel
        self._parent = parent
        self._clock = clock
        self._log = structlog.get_logger("gripperd.control")
        self.table = command_table()
        self.status = StatusBuilder(
            shared,
            backend=config.hal.backend,
            rate_hz=config.control.rate_hz,
            settled_tolerance_deg=config.daemon.settled_tolerance_deg,
            clock=clock,
        )
        self._period_s = config.control.period_s
        self._record_dir = Path(config.record.directory)
        self._gid = socket_gid(config)
        self._pending: dict[int, asyncio.Future[Reply]] = {}
        self._next_id = 1
        self._recording: _Recording | None = None
        self._last_recording: dict[str, Any] | None = None
        self._writer: asyncio.Task[None] | None = None
        self._stop: asyncio.Event | None = None
        self._loop_gone = False

    # -- running --------------------------------------------------------------------------
    async def run(self, server: ControlServer) -> None:
        """Serve until the loop says ``shutdown`` or is gone; then finish the recording."""
        loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        loop.add_reader(self._channel.read_fd, self._from_loop)
        loop.add_signal_handler(signal.SIGTERM, self._terminated)
        serving = loop.create_task(server.serve())
        reporting = loop.create_task(self._report())
        try:
            await self._stop.wait()
        finally:
            loop.remove_reader(self._channel.read_fd)
            reporting.cancel()
            await server.close()
            serving.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await serving
            await self._finish_recording()

    def _terminated(self) -> None:
        """SIGTERM: the parent coordinates the stop; alone (parent gone), stop now."""
        if self._parent is None or os.getppid() != self._parent:
            self._loop_gone = True
            self._stopping()

    def _stopping(self) -> None:
        if self._stop is not None:
            self._stop.set()

    async def _report(self) -> None:
        """The periodic ``status`` event, with the loop's percentiles (computed here)."""
        interval = self.config.log.status_interval_s
        if interval <= 0:
            return
        while True:
            await asyncio.sleep(interval)
            values, _ = self._shared.snapshot()
            self._log.info(
                "status", state=str(self.status.state()), **self.status.loop_figures(values)
            )

    # -- messages from the loop -------------------------------------------------------------
    def _from_loop(self) -> None:
        channel = self._channel
        alive = channel.poll()
        inbox = channel.inbox
        while inbox:
            message = inbox.popleft()
            rid = message.get("id")
            if rid is not None:
                future = self._pending.pop(rid, None)
                reply = message.get("reply")
                if future is not None and not future.done():
                    future.set_result(reply if isinstance(reply, dict) else {"ok": False})
                else:
                    self._log.warning("command_answered_late", id=rid, reply=reply)
            elif message.get("event") == "recorded":
                self._recorded(int(message.get("ticks", 0)), bool(message.get("cut_short")))
            elif message.get("event") == "shutdown":
                self._stopping()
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
            return self.status.build(self._recording_status())
        state = self.status.state()
        if cmd == "estop":  # in any state: a loop that is starting latches it first thing
            reply = (
                {"ok": True, "state": str(state)}
                if state is DaemonState.SHUTDOWN
                else await self._estop()
            )
        elif state is DaemonState.STARTING or state is DaemonState.SHUTDOWN:
            reply = error_reply(f"gripperd is {state}: no commands now")
        elif cmd == "record":
            reply = await self._record(request)
        else:
            wait_s = self.config.daemon.reset_timeout_s if cmd == "reset" else 0.0
            reply = await self._forward(request, wait_s)
        return self._logged(request, reply)

    def _logged(self, request: Request, reply: Reply) -> Reply:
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
        timeout = self.config.daemon.command_timeout_s
        deadline = self._clock() + timeout
        while ints[sh.ESTOP_ACKS] < target:
            if self._clock() >= deadline:
                return error_reply(
                    f"e-stop requested, but the control loop has not run for {timeout:g} s to "
                    "confirm it (it latches the e-stop first thing when it runs; on can the "
                    "node drops the coils on its own when commands stop)"
                )
            await asyncio.sleep(_POLL_S)
        return {"ok": True, "state": str(DaemonState.FAULT)}

    async def _forward(self, request: Request, extra_wait_s: float = 0.0) -> Reply:
        """Hand ``request`` to the loop and wait for its reply."""
        rid = self._next_id
        self._next_id += 1
        timeout = self.config.daemon.command_timeout_s
        future: asyncio.Future[Reply] = asyncio.get_running_loop().create_future()
        self._pending[rid] = future
        message = {**request, "id": rid, "deadline": self._clock() + timeout}
        if not self._channel.send(message):
            self._pending.pop(rid, None)
            return error_reply("busy: the control loop is not taking commands")
        self._ints[sh.REQUEST_HINT] += 1
        try:
            async with asyncio.timeout(timeout + extra_wait_s + _REPLY_GRACE_S):
                return await future
        except TimeoutError:
            self._pending.pop(rid, None)
            return error_reply(
                f"timeout: the control loop did not take the request within {timeout:g} s "
                "(daemon.command_timeout_s); it was not applied"
            )

    # -- recordings ---------------------------------------------------------------------------
    async def _record(self, request: Request) -> Reply:
        try:
            recording = self._prepare(request)
        except GripperdError as exc:
            return error_reply(str(exc))
        self._recording = recording  # busy from now on; "recorded" may follow the reply at once
        reply = await self._forward({"cmd": "record", "ticks": recording.ticks})
        if reply.get("ok") is not True:
            if self._recording is recording and not recording.writing:
                self._recording = None
                recording.pending.discard()
            return reply
        return {"ok": True, "path": str(recording.pending.path), "seconds": recording.seconds}

    def _prepare(self, request: Request) -> _Recording:
        """Check a ``record`` request and open its file, before anything is recorded."""
        seconds = float(request["seconds"])
        limit = self.config.record.max_seconds
        if not (math.isfinite(seconds) and 0.0 < seconds <= limit):
            raise GripperdError(
                f"record: seconds must be > 0 and <= {limit:g} (record.max_seconds), "
                f"got {seconds:g}"
            )
        if self._recording is not None:
            what = "writing" if self._recording.writing else "recording to"
            raise GripperdError(f"busy: {what} {self._recording.pending.path}")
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
                path, mode=self.config.record.file_mode, gid=self._gid, replace=False
            )
        except OSError as exc:
            raise GripperdError(
                f"record: cannot write in {directory}: {exc.strerror or exc} (record.directory)"
            ) from None
        ticks = max(1, math.ceil(seconds / self._period_s - 1e-9))
        return _Recording(pending, seconds, min(ticks, self._shared.record_ticks))

    def _recorded(self, ticks: int, cut_short: bool) -> None:
        """The loop has filled the buffer (or stopped): write it, away from the event loop."""
        recording = self._recording
        if recording is None or recording.writing:
            return
        recording.writing = True
        recording.ticks = ticks
        self._writer = asyncio.get_running_loop().create_task(
            self._write(recording, ticks, cut_short)
        )

    async def _write(self, recording: _Recording, ticks: int, cut_short: bool) -> None:
        path = recording.pending.path
        error: str | None = None
        rows = 0
        try:
            rows = await asyncio.to_thread(self._write_file, recording, ticks)
        except Exception as exc:  # a full disk must not take the daemon down
            error = f"{type(exc).__name__}: {exc}"
            recording.pending.discard()
            self._log.error("record_failed", path=str(path), error=error)
        else:
            self._log.info(
                "recorded",
                path=str(path),
                rows=rows,
                seconds=recording.seconds,
                cut_short=cut_short,
            )
        self._last_recording = {
            "active": False,
            "path": str(path),
            "seconds": recording.seconds,
            "rows": rows,
            "error": error,
        }
        self._recording = None

    def _write_file(self, recording: _Recording, ticks: int) -> int:
        values = RecordBuffer(self._shared.record_ticks, self._shared.record).values(ticks)
        rows = write_csv(values, recording.pending.file)
        recording.pending.commit()
        return rows

    async def _finish_recording(self) -> None:
        """At the end: write what the loop recorded, even if it is gone without a word."""
        recording = self._recording
        if recording is not None and not recording.writing and self._loop_gone:
            self._recorded(int(self._ints[sh.RECORD_TICKS]), True)
        if self._writer is not None:
            await self._writer

    def _recording_status(self) -> dict[str, Any] | None:
        recording = self._recording
        if recording is not None:
            done = recording.ticks if recording.writing else int(self._ints[sh.RECORD_TICKS])
            return {
                "active": True,
                "path": str(recording.pending.path),
                "seconds": recording.seconds,
                "elapsed_s": round(done * self._period_s, 3),
            }
        return self._last_recording
