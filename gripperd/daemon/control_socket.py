"""The control socket's transport: line-delimited JSON over a Unix stream socket (asyncio).

``ControlServer`` binds the socket in a private directory and serves every client within
the limits of ``control_socket``; an e-stop is served even when the table of clients is
full.  docs/control-protocol.md (framing, limits), docs/safety.md (the e-stop paths).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import grp
import math
import os
import socket
import stat
import struct
import time
from collections.abc import Awaitable, Callable, Collection
from typing import Final

import structlog

from gripperd.daemon.commands import Reply, Request, encode_reply, error_reply, parse_request
from gripperd.errors import GripperdError
from gripperd.protocol.config import ControlSocketConfig

Handler = Callable[[Request], Awaitable[Reply]]
"""``await handler(request) -> reply`` for every request that parses."""

OVERFLOW_SLOTS: Final = 8
"""Connections accepted beyond ``max_clients``, each for one e-stop."""
_FULL_LOG_EVERY_S: Final = 10.0
LISTEN_BACKLOG: Final = 128
"""Connections waiting to be accepted (beyond it a connect gets EAGAIN, which gripperctl
waits out); also the most asyncio accepts in one pass, so a flood of connections cannot
hold the control process's event loop (and its e-stops) for long."""
_RECV_BYTES: Final = 65536


class _Conn:
    __slots__ = ("overflow", "peer", "refilled", "tokens", "writer")

    def __init__(self, writer: asyncio.StreamWriter, overflow: bool, now: float, burst: float):
        self.writer = writer
        self.overflow = overflow
        self.tokens = burst
        self.refilled = now
        self.peer = _peer_pid(writer)


def _peer_pid(writer: asyncio.StreamWriter) -> int:
    """The client's process id (SO_PEERCRED), 0 if unknown."""
    sock = writer.get_extra_info("socket")
    try:
        pid, _uid, _gid = struct.unpack(
            "3i", sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, 12)
        )
    except (OSError, AttributeError, struct.error):
        return 0
    return int(pid)


def _group_id(group: str) -> int:
    try:
        return grp.getgrnam(group).gr_gid
    except KeyError:
        raise GripperdError(
            f"control socket group {group!r} does not exist (create it, e.g. "
            f"'groupadd --system {group}', or set control_socket.group)"
        ) from None


def private_directory(path: str, gid: int) -> None:
    """Make sure the socket's directory exists and nobody else can put a socket there.

    The last component is created if missing (mode 0700, or 0750 with the operators'
    group ``gid`` so they can reach the socket).  An existing one must be a real
    directory, owned by this user or root, writable by nobody else.
    """
    directory = os.path.dirname(os.path.abspath(path))
    try:
        st = os.lstat(directory)
    except FileNotFoundError:
        try:
            os.mkdir(directory, 0o750 if gid != -1 else 0o700)
            if gid != -1:
                os.chown(directory, -1, gid)
        except OSError as exc:
            raise GripperdError(
                f"control socket {path}: cannot create its directory {directory}: "
                f"{exc.strerror or exc} (control_socket.path; its parent must exist)"
            ) from None
        st = os.lstat(directory)
    except OSError as exc:
        raise GripperdError(
            f"control socket {path}: cannot reach its directory: {exc.strerror or exc}"
        ) from None
    where = f"control socket {path}: its directory {directory}"
    advice = "put control_socket.path in a directory of its own, e.g. /run/gripperd"
    if stat.S_ISLNK(st.st_mode):
        raise GripperdError(f"{where} is a symbolic link; {advice}")
    if not stat.S_ISDIR(st.st_mode):
        raise GripperdError(f"{where} is not a directory")
    if st.st_uid not in (os.geteuid(), 0):
        raise GripperdError(
            f"{where} belongs to uid {st.st_uid}, not to this user (uid {os.geteuid()}): "
            f"whoever owns it could pose as gripperd; {advice}"
        )
    mode = stat.S_IMODE(st.st_mode)
    if mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise GripperdError(
            f"{where} is writable by others (mode {mode:04o}): another user could listen "
            f"there first and pose as gripperd; {advice}"
        )


def _bind_path(path: str) -> None:
    """Make ``path`` free for bind(): remove a stale socket file, refuse anything else."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise GripperdError(f"control socket {path}: {exc.strerror or exc}") from None
    if not stat.S_ISSOCK(st.st_mode):
        raise GripperdError(f"control socket {path}: a file that is not a socket is in the way")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.settimeout(0.5)
        probe.connect(path)
    except (ConnectionRefusedError, FileNotFoundError):
        pass  # nobody listening: stale
    except OSError as exc:  # e.g. EACCES: cannot tell whether it is alive
        raise GripperdError(
            f"control socket {path}: an existing socket is in the way ({exc.strerror or exc})"
        ) from None
    else:
        raise GripperdError(f"control socket {path}: another process is listening on it")
    finally:
        probe.close()
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
    except OSError as exc:
        raise GripperdError(
            f"control socket {path}: cannot remove the stale socket left there (owner uid "
            f"{st.st_uid}): {exc.strerror or exc}"
        ) from None


class ControlServer:
    """The control socket's server; see the module's docstring.

    ``bind()`` (synchronous, in the control process before its event loop runs), then
    ``await serve()`` until ``close()``.  ``overflow_commands`` are the commands served on
    an extra connection when the table is full (and never throttled).
    """

    def __init__(
        self,
        cfg: ControlSocketConfig,
        handler: Handler,
        *,
        overflow_commands: Collection[str] = ("estop",),
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.cfg: Final = cfg
        self._handler = handler
        self._overflow_commands = frozenset(overflow_commands)
        self._clock = clock
        self._log = structlog.get_logger("gripperd.control_socket")
        self._listener: socket.socket | None = None
        self._inode: tuple[int, int] | None = None
        self._server: asyncio.AbstractServer | None = None
        self._regular: set[_Conn] = set()
        self._overflow: collections.deque[_Conn] = collections.deque()
        self._tasks: set[asyncio.Task[None]] = set()
        self._rate = float(cfg.max_requests_per_s)
        self._burst = max(1.0, self._rate / 4.0)
        self._full_logged = -math.inf
        self._closed = False

    @property
    def path(self) -> str:
        return self.cfg.path

    @property
    def client_count(self) -> int:
        """Connected clients, the extra e-stop connections included."""
        return len(self._regular) + len(self._overflow)

    # -- the socket file ------------------------------------------------------------------
    def bind(self) -> None:
        if self._listener is not None or self._closed:
            raise GripperdError("control socket: bind() once, before close()")
        cfg = self.cfg
        gid = _group_id(cfg.group) if cfg.group is not None else -1
        private_directory(cfg.path, gid)
        _bind_path(cfg.path)
        listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        bound = False
        try:
            try:
                listener.bind(cfg.path)
            except OSError as exc:
                raise GripperdError(
                    f"control socket {cfg.path}: cannot bind: {exc.strerror or exc}"
                ) from None
            bound = True
            st = os.stat(cfg.path)
            # Before listen(): until then every connect() is refused, so no client can
            # get in while the file still has the umask's permissions.
            try:
                if gid != -1:
                    os.chown(cfg.path, -1, gid)
                os.chmod(cfg.path, cfg.mode)
            except PermissionError as exc:
                raise GripperdError(
                    f"control socket {cfg.path}: cannot set group {cfg.group!r} / mode "
                    f"{cfg.mode:o}: {exc.strerror} (the daemon's user must be in the group)"
                ) from None
            listener.listen(LISTEN_BACKLOG)
            listener.setblocking(False)
        except BaseException:
            listener.close()
            if bound:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(cfg.path)
            raise
        self._listener = listener
        self._inode = (st.st_dev, st.st_ino)

    def _remove_own_file(self) -> None:
        """Remove the socket file only if it is still ours (not a successor's)."""
        try:
            st = os.lstat(self.cfg.path)
        except OSError:
            return
        if (st.st_dev, st.st_ino) == self._inode:
            with contextlib.suppress(OSError):
                os.unlink(self.cfg.path)

    # -- serving ----------------------------------------------------------------------------
    async def serve(self) -> None:
        """Accept and serve clients until ``close()``."""
        if self._listener is None:
            raise GripperdError("control socket: bind() first")
        self._server = await asyncio.start_unix_server(
            self._accepted, sock=self._listener, backlog=LISTEN_BACKLOG
        )
        self._log.info("control_socket_listening", path=self.cfg.path, mode=f"{self.cfg.mode:o}")
        async with self._server:
            with contextlib.suppress(asyncio.CancelledError):
                await self._server.serve_forever()

    async def close(self) -> None:
        """Stop accepting, disconnect every client, remove the socket file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._server is not None:
            self._server.close()
        for task in list(self._tasks):
            task.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)
        if self._listener is not None:
            self._listener.close()
            self._remove_own_file()

    def _accepted(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.get_running_loop().create_task(self._client(reader, writer))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        overflow = len(self._regular) >= self.cfg.max_clients
        conn = _Conn(writer, overflow, self._clock(), self._burst)
        if overflow:
            self._table_full()
            if len(self._overflow) >= OVERFLOW_SLOTS:
                victim = self._victim()
                self._overflow.remove(victim)
                victim.writer.transport.abort()
            self._overflow.append(conn)
        else:
            self._regular.add(conn)
        with contextlib.suppress(OSError):
            writer.transport.set_write_buffer_limits(high=self.cfg.max_output_bytes)
        try:
            await self._converse(conn, reader)
        except (ConnectionError, OSError):
            pass
        finally:
            self._regular.discard(conn)
            with contextlib.suppress(ValueError):
                self._overflow.remove(conn)
            writer.close()

    async def _converse(self, conn: _Conn, reader: asyncio.StreamReader) -> None:
        clock = self._clock
        max_bytes = self.cfg.max_request_bytes
        buf = bytearray()
        begun = 0.0  # when the partial line in buf began
        last = clock()  # the last complete request (or the connection)
        while True:
            nl = buf.find(b"\n")
            if nl >= 0:
                line = bytes(buf[:nl])
                del buf[: nl + 1]
                if nl > max_bytes:
                    await self._refuse_oversized(conn)
                    return
                begun = last = clock()
                if not line.strip():
                    continue
                if not await self._request(conn, line) or conn.overflow:
                    return
                continue
            if len(buf) > max_bytes:
                await self._refuse_oversized(conn)
                return
            now = clock()
            limit = self._wait_limit(conn, partial=bool(buf), begun=begun, last=last)
            if now >= limit:
                await self._timed_out(conn, bool(buf))
                return
            try:
                async with asyncio.timeout(limit - now):
                    data = await reader.read(_RECV_BYTES)
            except TimeoutError:
                continue
            if not data:  # end of file: the last line may lack its newline
                if buf.strip() and len(buf) <= max_bytes:
                    await self._request(conn, bytes(buf))
                return
            if not buf:
                begun = clock()
            buf += data

    def _victim(self) -> _Conn:
        """The extra connection to close for a newcomer: the oldest of the client process
        that holds the most (a flood of connections pushes out its own, not an e-stop)."""
        counts = collections.Counter(c.peer for c in self._overflow)
        most = max(counts.values())
        return next(c for c in self._overflow if counts[c.peer] == most)

    def _table_full(self) -> None:
        """Say so, at most every ``_FULL_LOG_EVERY_S``: an operator should know why."""
        now = self._clock()
        if now - self._full_logged >= _FULL_LOG_EVERY_S:
            self._full_logged = now
            self._log.warning(
                "control_socket_full",
                clients=len(self._regular),
                extra=len(self._overflow),
                served="estop only",
            )

    def _wait_limit(self, conn: _Conn, *, partial: bool, begun: float, last: float) -> float:
        """Until when to wait for more: a line begun must end within ``request_timeout_s``
        (an extra connection's one request too); otherwise ``idle_timeout_s``."""
        cfg = self.cfg
        if partial:
            return begun + cfg.request_timeout_s
        if conn.overflow:
            return last + cfg.request_timeout_s
        return last + cfg.idle_timeout_s

    async def _request(self, conn: _Conn, line: bytes) -> bool:
        """Answer one request line; False when the connection is to be closed."""
        request = parse_request(line)
        if isinstance(request, str):
            return await self._send(conn, error_reply(request))
        cmd = request["cmd"]
        privileged = cmd in self._overflow_commands
        if conn.overflow and not privileged:
            served = ", ".join(sorted(self._overflow_commands))
            await self._send(
                conn,
                error_reply(
                    f"too many clients ({self.cfg.max_clients} connected): only {served} is "
                    "served on an extra connection; try again when one disconnects"
                ),
            )
            return False
        if not privileged:
            await self._throttle(conn)
        try:
            reply = await self._handler(request)
        except Exception as exc:
            self._log.exception("control_socket_handler_failed", cmd=cmd)
            reply = error_reply(f"internal error: {type(exc).__name__}: {exc}")
        if not isinstance(reply, dict):
            reply = error_reply("internal error: the handler's reply is not an object")
        return await self._send(conn, reply)

    async def _throttle(self, conn: _Conn) -> None:
        """At most ``max_requests_per_s`` per client: wait for a token (a token bucket)."""
        now = self._clock()
        rate = self._rate
        tokens = min(self._burst, conn.tokens + (now - conn.refilled) * rate)
        conn.refilled = now
        if tokens < 1.0:
            await asyncio.sleep((1.0 - tokens) / rate)
            tokens = 1.0
            conn.refilled = self._clock()
        conn.tokens = tokens - 1.0

    async def _send(self, conn: _Conn, reply: Reply) -> bool:
        """Write one reply; False (and the client dropped) if it does not read them."""
        writer = conn.writer
        writer.write(encode_reply(reply))
        if writer.transport.get_write_buffer_size() > self.cfg.max_output_bytes:
            self._log.warning("control_socket_client_dropped", reason="not reading its replies")
            writer.transport.abort()
            return False
        try:
            async with asyncio.timeout(self.cfg.idle_timeout_s):
                await writer.drain()
        except TimeoutError:
            self._log.warning("control_socket_client_dropped", reason="not reading its replies")
            writer.transport.abort()
            return False
        return True

    async def _refuse_oversized(self, conn: _Conn) -> None:
        message = f"request longer than {self.cfg.max_request_bytes} bytes; closing"
        with contextlib.suppress(ConnectionError, OSError):
            await self._send(conn, error_reply(message))

    async def _timed_out(self, conn: _Conn, partial: bool) -> None:
        """Close a connection that sent nothing (or half a line) for too long."""
        if conn.overflow and not partial:
            text = "too many clients: an extra connection must send its estop at once; closing"
        elif partial:
            text = (
                f"request not finished within {self.cfg.request_timeout_s:g} s "
                "(control_socket.request_timeout_s); closing"
            )
        else:
            return  # idle: closed without a word (a reply nobody asked for would confuse)
        with contextlib.suppress(ConnectionError, OSError):
            await self._send(conn, error_reply(text))
