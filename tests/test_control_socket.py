"""``gripperd.daemon.control_socket`` against real ``AF_UNIX`` stream sockets in a temp dir.

The server runs its asyncio loop in a background thread here (in gripperd, in the control
process).  Every client is a plain blocking socket with a timeout, so a server that stalls
fails the test with ``TimeoutError`` instead of hanging it.  No test asserts that
something is fast; a few assert that something takes at least a time (a throttle), which
a loaded machine can only make longer.
"""

from __future__ import annotations

import asyncio
import contextlib
import grp
import json
import os
import pwd
import shutil
import socket
import stat
import tempfile
import threading
import time
from collections.abc import Awaitable, Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from gripperd.config.loader import load_text
from gripperd.daemon.commands import CommandError, CommandTable, Reply, Request, parse_request
from gripperd.daemon.control_socket import OVERFLOW_SLOTS, ControlServer
from gripperd.errors import ConfigError, GripperdError
from gripperd.protocol.config import ControlSocketConfig

TIMEOUT_S = 5.0
AsyncHandler = Callable[[Request], Awaitable[Reply]]


async def echo(request: Request) -> Reply:
    return {"ok": True, "echo": request}


def make_cfg(path: Path, **kw: Any) -> ControlSocketConfig:
    kw.setdefault("group", None)
    return ControlSocketConfig(path=str(path), **kw)


class Serving:
    """A ``ControlServer`` bound here and served by an event loop in a thread."""

    def __init__(self, cfg: ControlSocketConfig, handler: AsyncHandler = echo) -> None:
        self.server = ControlServer(cfg, handler)
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        asyncio.set_event_loop(self.loop)
        self.loop.create_task(self.server.serve())
        self.loop.run_forever()

    def __enter__(self) -> ControlServer:
        self.server.bind()
        self.thread.start()
        return self.server

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.loop.is_closed():
            return
        if self.thread.is_alive():
            future = asyncio.run_coroutine_threadsafe(self.server.close(), self.loop)
            future.result(TIMEOUT_S)
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(TIMEOUT_S)
        self.loop.close()


def sync(fn: Callable[[Request], Any]) -> AsyncHandler:
    async def handler(request: Request) -> Any:
        return fn(request)

    return handler


class Client:
    """A blocking client with a timeout and a line reader."""

    def __init__(self, path: str | Path, timeout_s: float = TIMEOUT_S) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout_s)
        self.sock.connect(str(path))
        self.buf = b""

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def readline(self) -> bytes:
        while b"\n" not in self.buf:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise EOFError(self.buf)
            self.buf += chunk
        line, _, self.buf = self.buf.partition(b"\n")
        return line

    def reply(self) -> dict[str, Any]:
        value = json.loads(self.readline())
        assert isinstance(value, dict)
        return value

    def call(self, request: dict[str, Any]) -> dict[str, Any]:
        self.send(json.dumps(request).encode() + b"\n")
        return self.reply()

    def at_eof(self) -> bool:
        try:
            return self.sock.recv(1) == b""
        except ConnectionResetError:
            return True

    def close(self) -> None:
        self.sock.close()


def wait_until(predicate: Callable[[], bool], timeout_s: float = TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.01)


@pytest.fixture
def sock_path(tmp_path: Path) -> Path:
    return tmp_path / "control.sock"


@pytest.fixture
def server(sock_path: Path) -> Iterator[ControlServer]:
    with Serving(make_cfg(sock_path)) as srv:
        yield srv


# ----------------------------------------------------------------------------- config


def test_config_mode_from_yaml_octal_and_decimal() -> None:
    assert load_text(ControlSocketConfig, "mode: 0660\n", "t.yaml").mode == 0o660
    assert load_text(ControlSocketConfig, "mode: 432\n", "t.yaml").mode == 0o660
    assert load_text(ControlSocketConfig, "group: null\n", "t.yaml").group is None
    defaults = ControlSocketConfig()
    assert defaults.path == "/run/gripperd/control.sock"
    assert defaults.group == "gripperd-operators"
    assert (defaults.mode, defaults.max_request_bytes, defaults.max_clients) == (0o660, 4096, 16)
    assert load_text(ControlSocketConfig, "mode: 0o660\n", "t.yaml").mode == 0o660  # YAML 1.2
    with pytest.raises(ConfigError, match="mode"):
        load_text(ControlSocketConfig, "mode: 04660\n", "t.yaml")  # setuid: above 0777
    with pytest.raises(ConfigError, match="path"):
        load_text(ControlSocketConfig, f"path: /{'x' * 120}\n", "t.yaml")


# ----------------------------------------------------------------------------- serving


def test_request_gets_reply(server: ControlServer) -> None:
    c = Client(server.path)
    assert c.call({"cmd": "status"}) == {"ok": True, "echo": {"cmd": "status"}}
    assert c.call({"cmd": "jog", "finger": 1})["echo"]["finger"] == 1
    c.send(b'{"cmd": "a"}\n\n{"cmd": "b"}\r\n')  # two in one write; blank lines skipped
    assert c.reply()["echo"]["cmd"] == "a"
    assert c.reply()["echo"]["cmd"] == "b"
    c.close()


def test_many_concurrent_clients_all_get_replies(sock_path: Path) -> None:
    results: dict[int, list[int]] = {}

    def client(i: int) -> None:
        c = Client(sock_path)
        results[i] = [c.call({"cmd": "status", "i": i, "n": n})["echo"]["n"] for n in range(10)]
        c.close()

    with Serving(make_cfg(sock_path, max_clients=32)):
        threads = [threading.Thread(target=client, args=(i,)) for i in range(20)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(TIMEOUT_S)
    assert results == {i: list(range(10)) for i in range(20)}


@pytest.mark.parametrize(
    ("line", "fragment"),
    [
        (b"{not json", "malformed"),
        (b'{"cmd": NaN}', "malformed"),
        (b"\xff\xfe", "UTF-8"),
        (b"[1, 2]", "JSON object"),
        (b'"status"', "JSON object"),
        (b'{"finger": 1}', '"cmd"'),
        (b'{"cmd": 3}', '"cmd"'),
        (b"[" * 3000, "malformed"),
    ],
)
def test_bad_requests_get_error_replies_and_change_nothing(
    sock_path: Path, line: bytes, fragment: str
) -> None:
    seen: list[Request] = []

    def handler(request: Request) -> Reply:
        seen.append(request)
        return {"ok": True}

    with Serving(make_cfg(sock_path), sync(handler)) as srv:
        c = Client(srv.path)
        c.send(line + b"\n")
        reply = c.reply()
        assert reply["ok"] is False
        assert fragment in reply["error"]
        assert seen == []
        assert c.call({"cmd": "status"}) == {"ok": True}  # same connection still served
        assert seen == [{"cmd": "status"}]


def test_oversized_line_gets_error_and_is_closed(sock_path: Path) -> None:
    with Serving(make_cfg(sock_path, max_request_bytes=100)) as srv:
        other = Client(srv.path)
        big = Client(srv.path)
        big.send(b'{"cmd": "x", "pad": "' + b"y" * 200 + b'"}\n{"cmd": "after"}\n')
        reply = big.reply()
        assert reply["ok"] is False
        assert "longer than 100 bytes" in reply["error"]
        assert big.at_eof()  # the rest of the input is not served
        # An oversized line with no newline yet: refused as soon as it is too long.
        partial = Client(srv.path)
        partial.send(b"z" * 300)
        assert "longer than" in partial.reply()["error"]
        assert partial.at_eof()
        assert other.call({"cmd": "status"})["ok"] is True


@pytest.mark.slow
def test_handler_exception_and_bad_reply_are_error_replies(sock_path: Path) -> None:
    def handler(request: Request) -> Any:
        if request["cmd"] == "boom":
            raise RuntimeError("kaput")
        if request["cmd"] == "set":
            return {"ok": True, "value": {1, 2}}  # not JSON
        return "not a dict"

    with Serving(make_cfg(sock_path), sync(handler)) as srv:
        c = Client(srv.path)
        assert "kaput" in c.call({"cmd": "boom"})["error"]
        assert "not JSON" in c.call({"cmd": "set"})["error"]
        assert "not an object" in c.call({"cmd": "str"})["error"]


def test_beyond_the_table_only_an_estop_is_served(sock_path: Path) -> None:
    with Serving(make_cfg(sock_path, max_clients=2)) as srv:
        a, b = Client(srv.path), Client(srv.path)
        assert a.call({"cmd": "s"})["ok"]
        assert b.call({"cmd": "s"})["ok"]
        c = Client(srv.path)
        reply = c.call({"cmd": "status"})
        assert reply["ok"] is False
        assert "too many clients (2 connected): only estop" in reply["error"]
        assert c.at_eof()
        e = Client(srv.path)
        assert e.call({"cmd": "estop"}) == {"ok": True, "echo": {"cmd": "estop"}}
        assert e.at_eof()  # one request per extra connection
        a.close()
        wait_until(lambda: srv.client_count <= 1)
        d = Client(srv.path)
        assert d.call({"cmd": "s"})["ok"] is True


def test_an_estop_gets_through_a_table_full_of_hostile_clients(sock_path: Path) -> None:
    """Issue 10: 16 connections that sent `{` and nothing else locked the e-stop out."""
    estops: list[Request] = []

    def handler(request: Request) -> Reply:
        if request["cmd"] == "estop":
            estops.append(request)
        return {"ok": True, "state": "fault"}

    with Serving(make_cfg(sock_path, max_clients=16), sync(handler)) as srv:
        hostile = [Client(srv.path) for _ in range(16)]
        for h in hostile:
            h.send(b"{")
        extra = [Client(srv.path) for _ in range(3 * OVERFLOW_SLOTS)]  # idle extras too
        wait_until(lambda: srv.client_count >= 16 + OVERFLOW_SLOTS)
        c = Client(srv.path)
        assert c.call({"cmd": "estop"}) == {"ok": True, "state": "fault"}
        # And without a trailing newline, closing its side: still served.
        d = Client(srv.path)
        d.send(b'{"cmd": "estop"}')
        d.sock.shutdown(socket.SHUT_WR)
        assert d.reply() == {"ok": True, "state": "fault"}
        assert len(estops) == 2
        for x in (*hostile, *extra):
            x.close()


@pytest.mark.slow
def test_a_begun_line_must_end_in_time_and_idle_clients_are_closed(sock_path: Path) -> None:
    cfg = make_cfg(sock_path, request_timeout_s=0.2, idle_timeout_s=1.0)
    with Serving(cfg) as srv:
        half = Client(srv.path)
        half.send(b'{"cmd": "sta')
        reply = half.reply()
        assert reply["ok"] is False
        assert "not finished within 0.2 s" in reply["error"]
        assert half.at_eof()
        idle = Client(srv.path)
        t0 = time.monotonic()
        assert idle.at_eof()  # closed without a word after idle_timeout_s
        assert time.monotonic() - t0 >= 0.9
        busy = Client(srv.path)
        for _ in range(3):
            time.sleep(0.4)
            assert busy.call({"cmd": "status"})["ok"] is True  # each request restarts it


@pytest.mark.slow
def test_requests_beyond_the_rate_wait_and_estops_do_not(sock_path: Path) -> None:
    cfg = make_cfg(sock_path, max_requests_per_s=20)  # a burst of 5, then one per 50 ms
    with Serving(cfg) as srv:
        c = Client(srv.path)
        t0 = time.monotonic()
        c.send(b'{"cmd": "status"}\n' * 25)
        for _ in range(25):
            assert c.reply()["ok"] is True
        assert time.monotonic() - t0 >= (25 - 5 - 1) / 20  # throttled, none refused
        other = Client(srv.path)
        t1 = time.monotonic()
        for _ in range(20):
            assert other.call({"cmd": "estop"})["ok"] is True
        flooded = time.monotonic() - t1
        assert flooded < (20 - 5 - 1) / 20  # an e-stop never waits for a token


def test_client_that_never_reads_does_not_stall_others(sock_path: Path) -> None:
    cfg = make_cfg(sock_path, max_output_bytes=4096, max_requests_per_s=10000)
    with Serving(cfg) as srv:
        idle = Client(srv.path)  # connects, never sends, never reads
        flooder = Client(srv.path, timeout_s=0.2)
        flood = b'{"cmd": "status", "pad": "' + b"p" * 200 + b'"}\n'
        stop = threading.Event()

        def flood_forever() -> None:
            with contextlib.suppress(OSError):  # a full buffer, or dropped by the server
                while not stop.is_set():
                    flooder.send(flood * 50)

        t = threading.Thread(target=flood_forever, daemon=True)
        t.start()
        good = Client(srv.path, timeout_s=TIMEOUT_S)
        for n in range(50):
            assert good.call({"cmd": "status", "n": n})["echo"]["n"] == n
        stop.set()
        t.join(TIMEOUT_S)
        # The flooder never read its replies: it was dropped once they passed 4096 bytes.
        wait_until(lambda: srv.client_count == 2)  # idle and good
        assert good.call({"cmd": "status"})["ok"] is True
        idle.close()


def test_half_line_then_stall_does_not_block_others(server: ControlServer) -> None:
    stalled = Client(server.path)
    stalled.send(b'{"cmd": "sta')
    others = [Client(server.path) for _ in range(3)]
    for c in others:
        assert c.call({"cmd": "status"})["ok"] is True
    stalled.send(b'tus"}\n')  # the line completes later: then it is served
    assert stalled.reply()["echo"] == {"cmd": "status"}


def test_the_last_line_without_a_newline_is_answered(server: ControlServer) -> None:
    c = Client(server.path)
    c.send(b'{"cmd": "a"}\n{"cmd": "b"}')
    c.sock.shutdown(socket.SHUT_WR)
    assert c.reply()["echo"] == {"cmd": "a"}
    assert c.reply()["echo"] == {"cmd": "b"}
    assert c.at_eof()


def test_a_full_listen_backlog_is_not_a_refusal(sock_path: Path) -> None:
    """More connections at once than the old backlog of 16: each is accepted and served."""
    with Serving(make_cfg(sock_path, max_clients=64)) as srv:
        socks = []
        for _ in range(40):
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.setblocking(False)
            s.connect(str(sock_path))  # non-blocking: EAGAIN if the backlog were full
            socks.append(s)
        for s in socks:
            s.setblocking(True)
            s.settimeout(TIMEOUT_S)
            s.sendall(b'{"cmd": "s"}\n')
            assert json.loads(s.recv(4096).split(b"\n")[0])["ok"] is True
            s.close()
        assert srv.path == str(sock_path)


# ----------------------------------------------------------------------------- file


def test_socket_mode_and_group_are_set(sock_path: Path) -> None:
    group = grp.getgrgid(os.getgid()).gr_name
    with Serving(make_cfg(sock_path, mode=0o640, group=group)):
        st = os.stat(sock_path)
        assert stat.S_ISSOCK(st.st_mode)
        assert stat.S_IMODE(st.st_mode) == 0o640
        assert st.st_gid == os.getgid()


def test_missing_group_is_a_clear_error(sock_path: Path) -> None:
    srv = ControlServer(make_cfg(sock_path, group="no-such-group-4711"), echo)
    with pytest.raises(GripperdError, match="'no-such-group-4711' does not exist"):
        srv.bind()
    assert not sock_path.exists()


def test_stale_socket_file_is_replaced(sock_path: Path) -> None:
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(sock_path))
    stale.close()  # the file stays, nobody listens
    assert stat.S_ISSOCK(os.lstat(sock_path).st_mode)
    with Serving(make_cfg(sock_path)) as srv:
        assert Client(srv.path).call({"cmd": "s"})["ok"] is True


def test_a_stale_socket_that_cannot_be_removed_is_a_clear_error(
    sock_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 10: another user's stale socket gave a PermissionError traceback."""
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(sock_path))
    stale.close()

    def refuse(path: Any) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "unlink", refuse)
    with pytest.raises(GripperdError, match="cannot remove the stale socket"):
        ControlServer(make_cfg(sock_path), echo).bind()


def test_regular_file_or_live_socket_at_path_is_refused(sock_path: Path) -> None:
    sock_path.write_text("precious")
    with pytest.raises(GripperdError, match="not a socket"):
        ControlServer(make_cfg(sock_path), echo).bind()
    assert sock_path.read_text() == "precious"
    sock_path.unlink()
    with (
        Serving(make_cfg(sock_path)),
        pytest.raises(GripperdError, match="another process is listening"),
    ):
        ControlServer(make_cfg(sock_path), echo).bind()


def test_the_socket_directory_is_made_private(tmp_path: Path) -> None:
    path = tmp_path / "gripperd-sim" / "control.sock"
    with Serving(make_cfg(path)) as srv:
        assert Client(srv.path).call({"cmd": "s"})["ok"] is True
    st = os.stat(path.parent)
    assert stat.S_IMODE(st.st_mode) == 0o700
    assert st.st_uid == os.geteuid()
    with pytest.raises(GripperdError, match="cannot create its directory"):
        ControlServer(make_cfg(tmp_path / "a" / "b" / "c.sock"), echo).bind()


@pytest.mark.parametrize("mode", [0o777, 0o1777, 0o770, 0o722])
def test_a_directory_others_can_write_is_refused(tmp_path: Path, mode: int) -> None:
    """Issue 10: in /tmp another user could listen first and pose as gripperd."""
    d = tmp_path / "shared"
    d.mkdir()
    d.chmod(mode)
    with pytest.raises(GripperdError, match="writable by others"):
        ControlServer(make_cfg(d / "c.sock"), echo).bind()
    assert not (d / "c.sock").exists()


def test_a_symlinked_directory_is_refused(tmp_path: Path) -> None:
    real = tmp_path / "real"
    real.mkdir(mode=0o700)
    (tmp_path / "link").symlink_to(real)
    with pytest.raises(GripperdError, match="symbolic link"):
        ControlServer(make_cfg(tmp_path / "link" / "c.sock"), echo).bind()


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to give a directory away")
def test_a_directory_owned_by_another_user_is_refused(tmp_path: Path) -> None:
    d = tmp_path / "theirs"
    d.mkdir(mode=0o755)
    os.chown(d, pwd.getpwnam("nobody").pw_uid, -1)
    with pytest.raises(GripperdError, match="belongs to uid"):
        ControlServer(make_cfg(d / "c.sock"), echo).bind()


def test_close_removes_file_and_is_idempotent(sock_path: Path) -> None:
    serving = Serving(make_cfg(sock_path))
    srv = serving.__enter__()
    c = Client(srv.path)
    assert c.call({"cmd": "s"})["ok"]
    serving.close()
    assert not sock_path.exists()
    assert c.at_eof()
    serving.close()
    with pytest.raises(GripperdError):
        srv.bind()


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to setuid to nobody")
def test_user_outside_the_group_is_refused() -> None:
    nobody = pwd.getpwnam("nobody").pw_uid
    allowed = grp.getgrgid(pwd.getpwnam("nobody").pw_gid).gr_name  # nogroup
    other_gid = next(g.gr_gid for g in grp.getgrall() if g.gr_name not in (allowed, "root"))
    # A directory nobody can traverse (pytest's tmp_path is 0700 to root).
    d = Path(tempfile.mkdtemp(prefix="gripperd-sock-", dir="/tmp"))
    try:
        d.chmod(0o755)
        path = d / "control.sock"

        def as_nobody(gid: int) -> int:
            pid = os.fork()
            if pid == 0:  # the child: drop to nobody, try to connect
                code = 3
                try:
                    os.setgroups([])
                    os.setgid(gid)
                    os.setuid(nobody)
                    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                    s.settimeout(2.0)
                    s.connect(str(path))
                    s.sendall(b'{"cmd": "status"}\n')
                    code = 0 if s.recv(4096).startswith(b'{"ok":true') else 4
                except PermissionError:
                    code = 1
                finally:
                    os._exit(code)
            return os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])

        cfg = ControlSocketConfig(path=str(path), mode=0o660, group=allowed)
        with Serving(cfg):
            assert as_nobody(other_gid) == 1  # outside the group: EACCES
            assert as_nobody(grp.getgrnam(allowed).gr_gid) == 0  # in the group: served
    finally:
        shutil.rmtree(d, ignore_errors=True)


# ----------------------------------------------------------------------------- commands


def test_command_table_checks_arguments() -> None:
    jogs: list[tuple[int, float]] = []
    table = CommandTable()

    def jog(finger: int, alpha_deg: float, speed: float = 1.0) -> Reply:
        if not 0 <= finger < 3:
            raise CommandError(f"no finger {finger}")
        jogs.append((finger, alpha_deg))
        return {"finger": finger}

    table.add("jog", jog, required={"finger": int, "alpha_deg": float}, optional={"speed": float})
    table.add("estop", lambda: {"ok": True, "state": "estop"})
    assert table({"cmd": "jog", "finger": 1, "alpha_deg": 10}) == {"ok": True, "finger": 1}
    assert table({"cmd": "estop"}) == {"ok": True, "state": "estop"}
    bad: list[tuple[Request, str]] = [
        ({"cmd": "fly"}, "unknown command 'fly' (known: estop, jog)"),
        ({"cmd": "jog", "finger": 1}, "missing argument(s) alpha_deg"),
        ({"cmd": "jog", "finger": 1, "alpha_deg": 1.0, "x": 1}, "unexpected argument(s) x"),
        ({"cmd": "jog", "finger": 1.5, "alpha_deg": 1.0}, "finger must be int"),
        ({"cmd": "jog", "finger": True, "alpha_deg": 1.0}, "finger must be int"),
        ({"cmd": "jog", "finger": 1, "alpha_deg": "1"}, "alpha_deg must be float"),
        ({"cmd": "jog", "finger": 7, "alpha_deg": 1.0}, "no finger 7"),
    ]
    for request, message in bad:
        reply = table(request)
        assert reply["ok"] is False
        assert message in reply["error"]
    assert table.check({"cmd": "estop"}) is None
    assert jogs == [(1, 10)]
    with pytest.raises(ValueError, match="already"):
        table.add("jog", jog)


def test_parse_request() -> None:
    assert parse_request(b'{"cmd": "s", "a": [1]}') == {"cmd": "s", "a": [1]}
    assert isinstance(parse_request(b"{"), str)
