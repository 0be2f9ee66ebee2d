"""``gripperd.daemon.control_socket`` against real ``AF_UNIX`` stream sockets in a temp dir.

Every client here is a plain blocking socket with a timeout, so a server that stalls
fails the test with ``TimeoutError`` instead of hanging it.  The loop side of
``LoopMailbox`` is simulated by a thread ticking at 1 kHz.
"""

from __future__ import annotations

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
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from gripperd.config.loader import load_text
from gripperd.daemon.control_socket import (
    CommandError,
    CommandTable,
    ControlServer,
    LoopMailbox,
    Reply,
    Request,
    parse_request,
)
from gripperd.daemon.socket_config import ControlSocketConfig
from gripperd.errors import ConfigError, GripperdError

TIMEOUT_S = 5.0


def echo(request: Request) -> Reply:
    return {"ok": True, "echo": request}


def make_cfg(path: Path, **kw: Any) -> ControlSocketConfig:
    kw.setdefault("group", None)
    return ControlSocketConfig(path=str(path), **kw)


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


@pytest.fixture
def sock_path(tmp_path: Path) -> Path:
    return tmp_path / "control.sock"


@pytest.fixture
def server(sock_path: Path) -> Iterator[ControlServer]:
    with ControlServer(make_cfg(sock_path), echo) as srv:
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

    with ControlServer(make_cfg(sock_path, max_clients=32), echo):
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

    with ControlServer(make_cfg(sock_path), handler) as srv:
        c = Client(srv.path)
        c.send(line + b"\n")
        reply = c.reply()
        assert reply["ok"] is False
        assert fragment in reply["error"]
        assert seen == []
        assert c.call({"cmd": "status"}) == {"ok": True}  # same connection still served
        assert seen == [{"cmd": "status"}]


def test_oversized_line_gets_error_and_is_closed(sock_path: Path) -> None:
    with ControlServer(make_cfg(sock_path, max_request_bytes=100), echo) as srv:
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


def test_handler_exception_and_bad_reply_are_error_replies(sock_path: Path) -> None:
    def handler(request: Request) -> Any:
        if request["cmd"] == "boom":
            raise RuntimeError("kaput")
        if request["cmd"] == "set":
            return {"ok": True, "value": {1, 2}}  # not JSON
        return "not a dict"

    with ControlServer(make_cfg(sock_path), handler) as srv:
        c = Client(srv.path)
        assert "kaput" in c.call({"cmd": "boom"})["error"]
        assert "not JSON" in c.call({"cmd": "set"})["error"]
        assert "not an object" in c.call({"cmd": "str"})["error"]


def test_too_many_clients_are_told_and_disconnected(sock_path: Path) -> None:
    with ControlServer(make_cfg(sock_path, max_clients=2), echo) as srv:
        a, b = Client(srv.path), Client(srv.path)
        assert a.call({"cmd": "s"})["ok"]
        assert b.call({"cmd": "s"})["ok"]
        c = Client(srv.path)
        assert c.reply() == {"ok": False, "error": "too many clients"}
        assert c.at_eof()
        a.close()
        deadline = time.monotonic() + TIMEOUT_S
        while srv.client_count > 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        d = Client(srv.path)
        assert d.call({"cmd": "s"})["ok"] is True


def test_client_that_never_reads_does_not_stall_others(sock_path: Path) -> None:
    cfg = make_cfg(sock_path, max_output_bytes=4096)
    with ControlServer(cfg, echo) as srv:
        idle = Client(srv.path)  # connects, never sends, never reads
        flooder = Client(srv.path, timeout_s=0.2)
        flood = b'{"cmd": "status", "pad": "' + b"p" * 200 + b'"}\n'
        stop = threading.Event()
        dropped = threading.Event()

        def flood_forever() -> None:
            try:
                while not stop.is_set():
                    flooder.send(flood * 50)
            except TimeoutError:
                pass  # our send buffer is full: keep the socket, never read
            except OSError:
                dropped.set()  # the server dropped us

        t = threading.Thread(target=flood_forever, daemon=True)
        t.start()
        good = Client(srv.path, timeout_s=2.0)
        t0 = time.monotonic()
        for n in range(50):
            assert good.call({"cmd": "status", "n": n})["echo"]["n"] == n
        assert time.monotonic() - t0 < 2.0
        stop.set()
        t.join(TIMEOUT_S)
        # The flooder never read its replies: it was dropped once they passed 4096 bytes.
        deadline = time.monotonic() + TIMEOUT_S
        while srv.client_count > 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert srv.client_count == 2  # idle and good
        assert good.call({"cmd": "status"})["ok"] is True
        idle.close()


def test_half_line_then_stall_does_not_block_others(server: ControlServer) -> None:
    stalled = Client(server.path)
    stalled.send(b'{"cmd": "sta')
    others = [Client(server.path) for _ in range(3)]
    t0 = time.monotonic()
    for c in others:
        assert c.call({"cmd": "status"})["ok"] is True
    assert time.monotonic() - t0 < 1.0
    stalled.send(b'tus"}\n')  # the line completes later: then it is served
    assert stalled.reply()["echo"] == {"cmd": "status"}


def test_partial_line_at_eof_is_dropped(server: ControlServer) -> None:
    c = Client(server.path)
    c.send(b'{"cmd": "a"}\n{"cmd": "b"')
    c.sock.shutdown(socket.SHUT_WR)
    assert c.reply()["echo"] == {"cmd": "a"}
    assert c.at_eof()


# ----------------------------------------------------------------------------- file


def test_socket_mode_and_group_are_set(sock_path: Path) -> None:
    group = grp.getgrgid(os.getgid()).gr_name
    with ControlServer(make_cfg(sock_path, mode=0o640, group=group), echo):
        st = os.stat(sock_path)
        assert stat.S_ISSOCK(st.st_mode)
        assert stat.S_IMODE(st.st_mode) == 0o640
        assert st.st_gid == os.getgid()


def test_missing_group_is_a_clear_error(sock_path: Path) -> None:
    srv = ControlServer(make_cfg(sock_path, group="no-such-group-4711"), echo)
    with pytest.raises(GripperdError, match="'no-such-group-4711' does not exist"):
        srv.start()
    assert not sock_path.exists()
    srv.close()


def test_stale_socket_file_is_replaced(sock_path: Path) -> None:
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(sock_path))
    stale.close()  # the file stays, nobody listens
    assert stat.S_ISSOCK(os.lstat(sock_path).st_mode)
    with ControlServer(make_cfg(sock_path), echo) as srv:
        assert Client(srv.path).call({"cmd": "s"})["ok"] is True


def test_regular_file_or_live_socket_at_path_is_refused(sock_path: Path) -> None:
    sock_path.write_text("precious")
    with pytest.raises(GripperdError, match="not a socket"):
        ControlServer(make_cfg(sock_path), echo).start()
    assert sock_path.read_text() == "precious"
    sock_path.unlink()
    with (
        ControlServer(make_cfg(sock_path), echo),
        pytest.raises(GripperdError, match="another process is listening"),
    ):
        ControlServer(make_cfg(sock_path), echo).start()


def test_missing_directory_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(GripperdError, match="cannot bind"):
        ControlServer(make_cfg(tmp_path / "nope" / "c.sock"), echo).start()


def test_close_removes_file_and_is_idempotent(sock_path: Path) -> None:
    srv = ControlServer(make_cfg(sock_path), echo).start()
    c = Client(srv.path)
    assert c.call({"cmd": "s"})["ok"]
    srv.close()
    assert not sock_path.exists()
    assert c.at_eof()
    srv.close()
    with pytest.raises(GripperdError):
        srv.start()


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
        with ControlServer(cfg, echo):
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


# ----------------------------------------------------------------------------- mailbox


class SimLoop:
    """A loop thread ticking at ``rate_hz`` that drains the mailbox each tick."""

    def __init__(self, mailbox: LoopMailbox, apply: Callable[[Request], Reply], rate_hz: float):
        self.mailbox = mailbox
        self.apply = apply
        self.period = 1.0 / rate_hz
        self.draining = True
        self.stop = False
        self.ticks = 0
        self.thread = threading.Thread(target=self.run, daemon=True)

    def run(self) -> None:
        t0 = time.monotonic()
        mailbox = self.mailbox
        while not self.stop:
            self.ticks += 1
            if self.draining and mailbox:
                mailbox.drain(self.apply)
            delay = t0 + self.ticks * self.period - time.monotonic()
            if delay > 0:
                time.sleep(delay)


def test_mailbox_requests_through_the_socket_drained_by_a_1khz_loop(sock_path: Path) -> None:
    state = {"enabled": False}
    thread_names: set[str] = set()

    def apply(request: Request) -> Reply:
        thread_names.add(threading.current_thread().name)
        if request["cmd"] == "enable":
            state["enabled"] = True
        return {"ok": True, "enabled": state["enabled"]}

    mailbox = LoopMailbox(max_per_tick=2)
    loop = SimLoop(mailbox, apply, 1000.0)
    loop.thread.name = "sim-loop"
    loop.thread.start()
    try:
        with ControlServer(make_cfg(sock_path), mailbox.handler(1.0)) as srv:
            c = Client(srv.path)
            assert c.call({"cmd": "status"}) == {"ok": True, "enabled": False}
            assert c.call({"cmd": "enable"}) == {"ok": True, "enabled": True}
            replies: list[bool] = []

            def client() -> None:
                cc = Client(srv.path)
                replies.extend(cc.call({"cmd": "status"})["enabled"] for _ in range(5))

            threads = [threading.Thread(target=client) for _ in range(10)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(TIMEOUT_S)
            assert replies == [True] * 50
    finally:
        loop.stop = True
        loop.thread.join(TIMEOUT_S)
    assert thread_names == {"sim-loop"}  # commands run in the loop thread only


def test_mailbox_times_out_when_the_loop_stops_draining(sock_path: Path) -> None:
    applied: list[Request] = []

    def apply(request: Request) -> Reply:
        applied.append(request)
        return {"ok": True}

    mailbox = LoopMailbox()
    loop = SimLoop(mailbox, apply, 1000.0)
    loop.thread.start()
    try:
        with ControlServer(make_cfg(sock_path), mailbox.handler(0.2)) as srv:
            c = Client(srv.path)
            assert c.call({"cmd": "first"}) == {"ok": True}
            loop.draining = False  # the loop is stuck (or busy) from now on
            t0 = time.monotonic()
            reply = c.call({"cmd": "late"})
            elapsed = time.monotonic() - t0
            assert reply["ok"] is False
            assert "timeout" in reply["error"]
            assert 0.15 < elapsed < 2.0
            loop.draining = True  # it recovers: the timed-out request is never applied
            assert c.call({"cmd": "third"}) == {"ok": True}
    finally:
        loop.stop = True
        loop.thread.join(TIMEOUT_S)
    assert [r["cmd"] for r in applied] == ["first", "third"]


def test_mailbox_drain_does_at_most_n_per_tick() -> None:
    mailbox = LoopMailbox(max_per_tick=3, capacity=10)
    replies: list[Reply] = []
    threads = [
        threading.Thread(target=lambda i=i: replies.append(mailbox.submit({"cmd": str(i)}, 5.0)))
        for i in range(10)
    ]
    for t in threads:
        t.start()
    deadline = time.monotonic() + TIMEOUT_S
    while len(mailbox) < 10 and time.monotonic() < deadline:
        time.sleep(0.001)
    assert mailbox.submit({"cmd": "extra"}, 5.0)["error"].startswith("busy")
    applied: list[str] = []

    def apply(request: Request) -> Reply:
        applied.append(request["cmd"])
        if request["cmd"] == "0":
            raise RuntimeError("bug in a command")
        return {"ok": True, "cmd": request["cmd"]}

    counts = []
    while mailbox:
        before = len(applied)
        mailbox.drain(apply)
        counts.append(len(applied) - before)
    for t in threads:
        t.join(TIMEOUT_S)
    assert counts == [3, 3, 3, 1]
    assert sorted(applied) == sorted(str(i) for i in range(10))
    assert len(replies) == 10
    errors = [r for r in replies if not r["ok"]]
    assert len(errors) == 1
    assert "bug in a command" in errors[0]["error"]
    mailbox.drain(apply)  # empty: nothing happens
    assert len(applied) == 10


def test_mailbox_applies_a_deferred_request_again_until_it_answers() -> None:
    mailbox = LoopMailbox(max_per_tick=2, capacity=10)
    replies: list[Reply] = []
    waiting = threading.Thread(target=lambda: replies.append(mailbox.submit({"cmd": "r"}, 0.2)))
    waiting.start()
    deadline = time.monotonic() + TIMEOUT_S
    while not mailbox and time.monotonic() < deadline:
        time.sleep(0.001)
    attempts: list[int] = []

    def apply(request: Request) -> Reply | None:
        attempts.append(1)
        request["n"] = request.get("n", 0) + 1
        return None if request["n"] < 5 else {"ok": True, "tries": request["n"]}

    for _ in range(4):
        mailbox.drain(apply)
        time.sleep(0.1)  # longer than submit's timeout: a taken request is never cancelled
        assert mailbox  # still pending
    mailbox.drain(apply)
    waiting.join(TIMEOUT_S)
    assert replies == [{"ok": True, "tries": 5}]
    assert len(attempts) == 5
    assert not mailbox
