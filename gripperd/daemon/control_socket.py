"""The control socket: line-delimited JSON requests and replies over a Unix stream socket.

Three pieces, each usable alone:

* ``ControlServer`` owns the socket: it binds it (replacing a stale socket file, refusing
  any other file), gives it its mode and group *before* ``listen()`` (so no client can
  connect while the permissions are still the umask's), and serves every client from ONE
  background thread with ``selectors`` and non-blocking sockets.  Each line is one JSON
  object ``{"cmd": "<name>", ...}``; the reply is one JSON object line.  Malformed, non-
  object, ``cmd``-less or oversized requests get ``{"ok": false, "error": "..."}`` and never
  reach the handler; an oversized line also closes that connection.  Replies a client does
  not read are buffered up to ``max_output_bytes``, then the client is dropped: no client,
  slow, stuck or flooding, can block the server thread (every socket is non-blocking, and
  at most ``_LINES_PER_ROUND`` requests of one client are handled before the others').
* ``CommandTable`` maps command names to callables and checks their arguments; unknown
  commands, missing, unexpected or mistyped arguments get an error reply.
* ``LoopMailbox`` hands requests to the fixed-rate loop without ever making it wait: the
  server thread ``submit()``s a request and waits (with a timeout) on that request's own
  ``threading.Event``; the loop thread calls ``drain(apply)`` once per tick, which pops at
  most ``max_per_tick`` requests from a ``collections.deque``, applies them and sets their
  events.  Checking an empty mailbox is one ``len()`` (``if mailbox:``).

Wiring (the daemon)::

    table = CommandTable()
    table.add("jog", jog, required={"finger": int, "alpha_deg": float})
    mailbox = LoopMailbox(max_per_tick=4)
    def handler(request):                    # server thread
        return table.check(request) or mailbox.submit(request, timeout_s=0.5)
    with ControlServer(config.control_socket, handler):
        ...  # in the tick: ``if mailbox: mailbox.drain(table)``

The GIL.  The server thread spends nearly all its time blocked in ``select()``, which
releases the GIL, so it costs the loop nothing while no client talks.  When a request
arrives the server thread needs the GIL for a few tens of microseconds (recv, a <= 4 KiB
JSON parse, the reply).  The loop's busy-wait (``loop.sleep: sleep_spin``) holds the GIL
and only gives it up when another thread has asked for it for ``sys.getswitchinterval()``
(5 ms by default): so by default a reply can wait ~5 ms per GIL hand-over, and a server
thread holding the GIL can in the worst case delay a tick by up to one switch interval.
This module sets no global switch interval (it is process-wide).  The daemon should, once
in the main thread before starting the server, call ``sys.setswitchinterval(s)`` with
``s`` about a quarter to half of the loop period (e.g. ``250e-6`` at 2 kHz): the server
then gets the GIL within ``s`` of asking and can delay a tick by at most about ``s``; it
asks rarely (once per request), so the extra hand-overs cost the loop nothing measurable.
Handlers must stay short: everything they do runs with the GIL in the server thread, and
``drain``'s ``apply`` runs inside a tick.
"""

from __future__ import annotations

import collections
import contextlib
import errno
import grp
import json
import os
import selectors
import socket
import stat
import threading
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import Any, Final, Self

import structlog

from gripperd.daemon.socket_config import ControlSocketConfig
from gripperd.errors import GripperdError

Request = dict[str, Any]
Reply = dict[str, Any]
Handler = Callable[[Request], Reply]
"""``handler(request) -> reply``, called in the server thread for every valid request."""

_LINES_PER_ROUND: Final = 8
"""Requests of one client handled per ``select()`` round, so a flood cannot starve others."""
_RECV_BYTES: Final = 65536
_SEND_FLAGS: Final = getattr(socket, "MSG_NOSIGNAL", 0)


class CommandError(GripperdError):
    """A command's own refusal: its message becomes the error reply's ``error``."""


def error_reply(message: str) -> Reply:
    """``{"ok": false, "error": message}``."""
    return {"ok": False, "error": message}


def _encode(reply: Reply) -> bytes:
    try:
        text = json.dumps(reply, allow_nan=False, separators=(",", ":"))
    except (TypeError, ValueError) as exc:
        text = json.dumps(error_reply(f"internal error: reply is not JSON ({exc})"))
    return text.encode() + b"\n"


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON")


def parse_request(line: bytes) -> Request | str:
    """One request line to its object, or the error message for the reply."""
    try:
        value = json.loads(line.decode("utf-8"), parse_constant=_reject_constant)
    except UnicodeDecodeError:
        return "malformed request: not UTF-8"
    except (ValueError, RecursionError) as exc:
        return f"malformed request: {exc}"
    if not isinstance(value, dict):
        return f"request must be a JSON object, got {type(value).__name__}"
    cmd = value.get("cmd")
    if not isinstance(cmd, str):
        return 'request needs "cmd": a string'
    return value


# ----------------------------------------------------------------------------- commands

ArgType = type | tuple[type, ...]


class _Command:
    __slots__ = ("fn", "optional", "required")

    def __init__(
        self,
        fn: Callable[..., Reply] | None,
        required: dict[str, ArgType],
        optional: dict[str, ArgType],
    ) -> None:
        self.fn = fn
        self.required = required
        self.optional = optional


def _type_ok(value: Any, tp: ArgType) -> bool:
    types = tp if isinstance(tp, tuple) else (tp,)
    if isinstance(value, bool):
        return bool in types
    if float in types and isinstance(value, int):
        return True  # JSON 1 is a fine 1.0
    return isinstance(value, types)


def _type_text(tp: ArgType) -> str:
    types = tp if isinstance(tp, tuple) else (tp,)
    return " or ".join(t.__name__ for t in types)


class CommandTable:
    """Command name -> callable, with each command's arguments checked before the call.

    ``add("jog", fn, required={"finger": int}, optional={"speed": float})``: a request
    ``{"cmd": "jog", "finger": 1}`` calls ``fn(finger=1)``.  ``int`` arguments refuse
    booleans; ``float`` ones accept whole numbers.  ``fn`` returns the reply (``"ok": true``
    is added unless it says otherwise) or raises ``CommandError`` for an error reply.
    Without ``fn`` the table only checks the command's arguments (``check``), for a caller
    that applies it elsewhere (the daemon hands it to the loop).
    """

    def __init__(self) -> None:
        self._commands: dict[str, _Command] = {}

    def add(
        self,
        name: str,
        fn: Callable[..., Reply] | None = None,
        *,
        required: Mapping[str, ArgType] | None = None,
        optional: Mapping[str, ArgType] | None = None,
    ) -> None:
        if name in self._commands:
            raise ValueError(f"command {name!r} is already registered")
        req = dict(required or {})
        opt = dict(optional or {})
        if "cmd" in req or "cmd" in opt or set(req) & set(opt):
            raise ValueError(f"command {name!r}: bad argument names")
        self._commands[name] = _Command(fn, req, opt)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(sorted(self._commands))

    def check(self, request: Request) -> Reply | None:
        """The error reply for a request this table would refuse, else None (no call)."""
        cmd = request.get("cmd")
        command = self._commands.get(cmd) if isinstance(cmd, str) else None
        if command is None:
            known = ", ".join(self.names)
            return error_reply(f"unknown command {cmd!r} (known: {known})")
        args = {k: v for k, v in request.items() if k != "cmd"}
        unexpected = sorted(set(args) - set(command.required) - set(command.optional))
        if unexpected:
            return error_reply(f"{cmd}: unexpected argument(s) {', '.join(unexpected)}")
        missing = sorted(set(command.required) - set(args))
        if missing:
            return error_reply(f"{cmd}: missing argument(s) {', '.join(missing)}")
        for key, value in args.items():
            tp = command.required.get(key) or command.optional[key]
            if not _type_ok(value, tp):
                return error_reply(f"{cmd}: {key} must be {_type_text(tp)}, got {value!r}")
        return None

    def __call__(self, request: Request) -> Reply:
        """Check then run the request's command; every failure is an error reply."""
        error = self.check(request)
        if error is not None:
            return error
        command = self._commands[request["cmd"]]
        if command.fn is None:
            return error_reply(f"{request['cmd']}: checked here, applied elsewhere")
        args = {k: v for k, v in request.items() if k != "cmd"}
        try:
            reply = command.fn(**args)
        except CommandError as exc:
            return error_reply(str(exc))
        if "ok" not in reply:
            reply = {"ok": True, **reply}
        return reply


# ----------------------------------------------------------------------------- mailbox


class _Pending:
    """One request on its way to the loop; whoever pops ``token`` first owns it."""

    __slots__ = ("done", "reply", "request", "token")

    def __init__(self, request: Request) -> None:
        self.request = request
        self.reply: Reply | None = None
        self.done = threading.Event()
        # list.pop() is atomic: the loop pops it to take the request, a timed-out
        # submit() pops it to cancel, so a request is either applied and answered or
        # cancelled and never applied, never applied with its reply lost.
        self.token = [True]


class LoopMailbox:
    """Requests from the server thread to the loop thread, without the loop ever waiting.

    Server side: ``submit(request, timeout_s)`` queues the request and waits on its event
    (the loop is never waited on by anything but this).  If the loop has not *taken* the
    request within ``timeout_s``, it is cancelled (it will never be applied) and an error
    reply returned; once taken, it is applied and its real reply returned.  At most
    ``capacity`` requests (cancelled ones included, until a tick drops them) wait at once;
    beyond that ``submit`` answers "busy" at once.

    Loop side: ``if mailbox: mailbox.drain(apply)`` once per tick.  ``drain`` pops at most
    ``max_per_tick`` requests (non-blocking ``deque.popleft``), calls ``apply(request)``
    for each in the loop thread (it must be short: it runs inside the tick) and wakes the
    waiting server thread with ``Event.set()``.  An exception in ``apply`` becomes an error
    reply; it never reaches the loop.  ``apply`` returning None means "not yet": the
    request (already taken, so never cancelled) is applied again at the next ``drain``,
    before new ones; a command that waits for something (a reset waiting for its cause to
    go) must itself give up after a bounded number of ticks.
    """

    def __init__(self, *, max_per_tick: int = 4, capacity: int = 64) -> None:
        if max_per_tick < 1 or capacity < 1:
            raise ValueError("max_per_tick and capacity must be >= 1")
        self.max_per_tick: Final = max_per_tick
        self.capacity: Final = capacity
        self._queue: collections.deque[_Pending] = collections.deque()
        self._deferred: collections.deque[_Pending] = collections.deque()

    def __len__(self) -> int:
        return len(self._queue) + len(self._deferred)

    def __bool__(self) -> bool:
        return bool(self._queue) or bool(self._deferred)

    def submit(self, request: Request, timeout_s: float) -> Reply:
        """Server side: the loop's reply to ``request``, or an error reply after ``timeout_s``."""
        if len(self._queue) >= self.capacity:
            return error_reply("busy: too many requests waiting for the control loop")
        pending = _Pending(request)
        self._queue.append(pending)
        if not pending.done.wait(timeout_s):
            try:
                pending.token.pop()
            except IndexError:
                pass  # the loop took it just now: its reply follows within the tick
            else:
                return error_reply(
                    f"timeout: the control loop did not take the request within {timeout_s} s"
                )
            pending.done.wait()
        reply = pending.reply
        return reply if reply is not None else error_reply("internal error: no reply")

    def handler(self, timeout_s: float) -> Handler:
        """``submit`` with a fixed timeout, as a ``ControlServer`` handler."""

        def handle(request: Request) -> Reply:
            return self.submit(request, timeout_s)

        return handle

    def drain(self, apply: Callable[[Request], Reply | None]) -> None:
        """Loop side: apply at most ``max_per_tick`` waiting requests and wake their senders."""
        queue = self._queue
        deferred = self._deferred
        budget = self.max_per_tick
        for _ in range(len(deferred)):  # taken earlier, "not yet": ask again, first
            if budget == 0:
                return
            budget -= 1
            self._apply(deferred.popleft(), apply)
        for _ in range(budget):
            if not queue:
                return
            pending = queue.popleft()
            try:
                pending.token.pop()
            except IndexError:
                continue  # cancelled by a timed-out submit(): never applied
            self._apply(pending, apply)

    def _apply(self, pending: _Pending, apply: Callable[[Request], Reply | None]) -> None:
        try:
            reply = apply(pending.request)
        except Exception as exc:  # a command's bug must not stop the loop
            reply = error_reply(f"internal error: {type(exc).__name__}: {exc}")
        if reply is None:
            self._deferred.append(pending)
            return
        pending.reply = reply
        pending.done.set()


# ----------------------------------------------------------------------------- server


class _Client:
    __slots__ = ("closing", "inbuf", "outbuf", "sock")

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.inbuf = bytearray()
        self.outbuf = bytearray()
        self.closing = False  # no more reading: close once outbuf is sent


def _bind_path(path: str) -> None:
    """Make ``path`` free for bind(): remove a stale socket file, refuse anything else."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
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
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)


def _group_id(group: str) -> int:
    try:
        return grp.getgrnam(group).gr_gid
    except KeyError:
        raise GripperdError(
            f"control socket group {group!r} does not exist (create it, e.g. "
            f"'groupadd --system {group}', or set control_socket.group)"
        ) from None


class ControlServer:
    """The control socket's server: one background thread, any number of short handlers.

    ``start()`` (or ``with``) binds ``cfg.path``, sets ``cfg.mode`` and ``cfg.group``,
    listens and starts the thread; a problem (missing group, a file in the way, missing
    directory) is a ``GripperdError`` and leaves no socket file.  ``handler`` is called
    in the server thread for each valid request and its dict is the reply; an exception
    in it becomes an error reply.  ``close()`` stops the thread, disconnects every client
    and removes the socket file; it is idempotent.
    """

    def __init__(self, cfg: ControlSocketConfig, handler: Handler) -> None:
        self.cfg: Final = cfg
        self._handler = handler
        self._log = structlog.get_logger("gripperd.control_socket")
        self._listener: socket.socket | None = None
        self._inode: tuple[int, int] | None = None
        self._thread: threading.Thread | None = None
        self._stop = False
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._clients: dict[int, _Client] = {}
        self._closed = False

    @property
    def path(self) -> str:
        return self.cfg.path

    @property
    def client_count(self) -> int:
        return len(self._clients)

    def start(self) -> Self:
        if self._closed or self._thread is not None:
            raise GripperdError("control socket: start() once, before close()")
        cfg = self.cfg
        gid = _group_id(cfg.group) if cfg.group is not None else -1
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
            listener.listen(max(8, cfg.max_clients))
            listener.setblocking(False)
        except BaseException:
            listener.close()
            if bound:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(cfg.path)
            raise
        self._listener = listener
        self._inode = (st.st_dev, st.st_ino)
        self._thread = threading.Thread(target=self._serve, name="gripperd-control", daemon=True)
        self._thread.start()
        self._log.info("control_socket_listening", path=cfg.path, mode=f"{cfg.mode:o}")
        return self

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop = True
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for client in list(self._clients.values()):
            client.sock.close()
        self._clients.clear()
        if self._listener is not None:
            self._listener.close()
            self._remove_own_file()
        self._wake_r.close()
        self._wake_w.close()

    def _remove_own_file(self) -> None:
        """Remove the socket file only if it is still ours (not a successor's)."""
        try:
            st = os.lstat(self.cfg.path)
        except FileNotFoundError:
            return
        if (st.st_dev, st.st_ino) == self._inode:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.cfg.path)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- the server thread

    def _serve(self) -> None:
        listener = self._listener
        assert listener is not None
        sel = selectors.DefaultSelector()
        sel.register(listener, selectors.EVENT_READ, None)
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        try:
            while not self._stop:
                # Clients with complete lines left over from a capped round: no waiting.
                backlog = any(b"\n" in c.inbuf for c in self._clients.values() if not c.closing)
                for key, events in sel.select(0.0 if backlog else None):
                    self._dispatch(sel, listener, key, events)
                if backlog:
                    for client in list(self._clients.values()):
                        if not client.closing and b"\n" in client.inbuf:
                            self._process(sel, client)
        except Exception:
            self._log.exception("control_socket_failed")
        finally:
            sel.close()

    def _dispatch(
        self,
        sel: selectors.BaseSelector,
        listener: socket.socket,
        key: selectors.SelectorKey,
        events: int,
    ) -> None:
        if key.fileobj is listener:
            self._accept(sel, listener)
        elif key.fileobj is self._wake_r:
            with contextlib.suppress(OSError):
                self._wake_r.recv(64)
        else:
            client = self._clients.get(key.fd)
            if client is None or client.sock is not key.fileobj:
                return  # dropped earlier in this round
            if events & selectors.EVENT_WRITE:
                self._flush(sel, client)
            if events & selectors.EVENT_READ and self._clients.get(key.fd) is client:
                self._read(sel, client)

    def _accept(self, sel: selectors.BaseSelector, listener: socket.socket) -> None:
        for _ in range(64):
            try:
                sock, _addr = listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM):
                    self._log.warning("control_socket_accept_failed", error=str(exc))
                return
            sock.setblocking(False)
            if len(self._clients) >= self.cfg.max_clients:
                with contextlib.suppress(OSError):
                    sock.send(_encode(error_reply("too many clients")), _SEND_FLAGS)
                sock.close()
                continue
            client = _Client(sock)
            self._clients[sock.fileno()] = client
            sel.register(sock, selectors.EVENT_READ, None)

    def _drop(self, sel: selectors.BaseSelector, client: _Client) -> None:
        fd = client.sock.fileno()
        if self._clients.pop(fd, None) is not None:
            with contextlib.suppress(KeyError, ValueError):
                sel.unregister(client.sock)
        client.sock.close()

    def _read(self, sel: selectors.BaseSelector, client: _Client) -> None:
        if client.closing or b"\n" in client.inbuf:
            return  # closing, or lines left from a capped round: no reading ahead
        try:
            data = client.sock.recv(_RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(sel, client)
            return
        if not data:  # EOF: answer the complete lines (a partial one is dropped), close
            if self._process(sel, client, limit=None):
                self._close_after_flush(sel, client)
            return
        client.inbuf += data
        self._process(sel, client)

    def _process(
        self, sel: selectors.BaseSelector, client: _Client, limit: int | None = _LINES_PER_ROUND
    ) -> bool:
        """Answer up to ``limit`` complete lines; False if the client is gone or closing."""
        max_bytes = self.cfg.max_request_bytes
        handled = 0
        while limit is None or handled < limit:
            nl = client.inbuf.find(b"\n")
            if nl < 0:
                if len(client.inbuf) > max_bytes:  # a partial line already too long
                    self._refuse_oversized(sel, client)
                    return False
                return True
            line = bytes(client.inbuf[:nl]).strip()
            del client.inbuf[: nl + 1]
            if nl > max_bytes:
                self._refuse_oversized(sel, client)
                return False
            if not line:
                continue
            handled += 1
            if not self._queue_reply(sel, client, self._answer(line)):
                return False
        return True

    def _answer(self, line: bytes) -> Reply:
        request = parse_request(line)
        if isinstance(request, str):
            return error_reply(request)
        try:
            reply = self._handler(request)
        except Exception as exc:
            self._log.exception("control_socket_handler_failed", cmd=request.get("cmd"))
            return error_reply(f"internal error: {type(exc).__name__}: {exc}")
        if not isinstance(reply, dict):
            return error_reply("internal error: the handler's reply is not an object")
        return reply

    def _refuse_oversized(self, sel: selectors.BaseSelector, client: _Client) -> None:
        client.inbuf.clear()
        message = f"request longer than {self.cfg.max_request_bytes} bytes; closing"
        if self._queue_reply(sel, client, error_reply(message)):
            self._close_after_flush(sel, client)

    def _close_after_flush(self, sel: selectors.BaseSelector, client: _Client) -> None:
        """Read no more; close once the buffered replies are sent (or at once if none)."""
        client.inbuf.clear()
        client.closing = True
        self._flush(sel, client)

    def _queue_reply(self, sel: selectors.BaseSelector, client: _Client, reply: Reply) -> bool:
        """Buffer and try to send ``reply``; False if the client was dropped."""
        client.outbuf += _encode(reply)
        if len(client.outbuf) > self.cfg.max_output_bytes:
            self._log.warning("control_socket_client_dropped", reason="not reading its replies")
            self._drop(sel, client)
            return False
        return self._flush(sel, client)

    def _flush(self, sel: selectors.BaseSelector, client: _Client) -> bool:
        """Send what the socket takes now; (un)register for writing; False if dropped."""
        try:
            while client.outbuf:
                sent = client.sock.send(client.outbuf, _SEND_FLAGS)
                del client.outbuf[:sent]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._drop(sel, client)
            return False
        if not client.outbuf and client.closing:
            self._drop(sel, client)
            return False
        events = selectors.EVENT_READ | (selectors.EVENT_WRITE if client.outbuf else 0)
        if client.closing:
            events &= ~selectors.EVENT_READ
        with contextlib.suppress(KeyError, ValueError):
            if sel.get_key(client.sock).events != events:
                sel.modify(client.sock, events)
        return True
