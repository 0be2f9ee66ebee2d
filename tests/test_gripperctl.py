"""gripperctl against fakes at the socket seam: a real AF_UNIX socket served by a thread.

The client's error paths (no socket, nothing listening, permission denied, a malformed or
partial reply, no reply), the socket path rules, and every subcommand's requests, output
and exit codes against ``FakeGripperd`` (the protocol in memory).  The same commands
against a real ``gripperd run`` are in test_gripperctl_e2e.py.
"""

from __future__ import annotations

import contextlib
import grp
import json
import math
import os
import pwd
import shutil
import socket
import stat
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from gripperd.gripperctl import errors
from gripperd.gripperctl.client import ControlClient
from gripperd.gripperctl.main import build_parser, main
from gripperd.gripperctl.paths import DEFAULT_SOCKET, resolve_socket
from tests.test_gripperctl_support import (
    CLOSE,
    FakeGripperd,
    FakeServer,
    Handler,
    always,
    gripperctl_argv,
    gripperctl_as_nobody,
    pose_fields,
    recording_csv,
    recording_text,
)

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def sock(tmp_path: Path) -> Path:
    return tmp_path / "ctl.sock"


@pytest.fixture
def fake(tmp_path: Path) -> FakeGripperd:
    records = tmp_path / "records"
    records.mkdir()
    return FakeGripperd(records)


@pytest.fixture
def server(sock: Path, fake: FakeGripperd) -> Iterator[FakeServer]:
    with FakeServer(sock, fake) as srv:
        yield srv


def run(capsys: pytest.CaptureFixture[str], sock: Path, *argv: str) -> tuple[int, str, str]:
    """``gripperctl --socket SOCK ARGV...`` in this process: (exit code, stdout, stderr)."""
    code = main(["--socket", str(sock), "--timeout", "5", *argv])
    out, err = capsys.readouterr()
    return code, out, err


# ----------------------------------------------------------------------------- reaching it


def test_missing_socket_says_not_running_and_how_to_start(
    capsys: pytest.CaptureFixture[str], sock: Path
) -> None:
    code, out, err = run(capsys, sock, "status")
    assert code == errors.EXIT_UNREACHABLE == 3
    assert out == ""
    assert "gripperd is not running" in err
    assert f"no control socket at {sock} (from --socket)" in err
    assert "systemctl start gripperd" in err
    assert "gripperd run --config FILE" in err
    assert "Traceback" not in err


def test_missing_directory_is_not_running_too(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, _, err = run(capsys, tmp_path / "no-such-dir" / "ctl.sock", "enable")
    assert code == 3
    assert "not running" in err


def test_stale_socket_file_is_connection_refused(
    capsys: pytest.CaptureFixture[str], sock: Path
) -> None:
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(sock))
    stale.close()  # the file stays, nobody listens: ECONNREFUSED
    code, _, err = run(capsys, sock, "status")
    assert code == 3
    assert f"nothing listens on {sock}" in err
    assert "systemctl start gripperd" in err


def _other_group() -> str:
    nobody_groups = {grp.getgrgid(pwd.getpwnam("nobody").pw_gid).gr_name}
    return next(
        g.gr_name
        for g in grp.getgrall()
        if g.gr_name not in nobody_groups | {"root"} and "nobody" not in g.gr_mem
    )


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run the client as nobody")
@pytest.mark.parametrize("mode", [0o000, 0o660])
def test_permission_denied_names_socket_group_and_usermod(mode: int) -> None:
    group = _other_group()
    # A directory nobody can traverse (pytest's tmp_path is 0700 to root).
    d = Path(tempfile.mkdtemp(prefix="gripperctl-perm-", dir="/tmp"))
    try:
        d.chmod(0o755)
        path = d / "control.sock"
        with FakeServer(path, FakeGripperd()) as srv:
            os.chown(path, 0, grp.getgrnam(group).gr_gid)
            path.chmod(mode)
            code, err = gripperctl_as_nobody(["--socket", str(path), "status"])
            assert srv.connections == 0
        assert code == errors.EXIT_PERMISSION == 4, err
        assert f"permission denied on the control socket {path}" in err
        assert f"group {group}" in err
        assert f"sudo usermod -aG {group} $USER" in err
        assert "log in again" in err
        assert ("does not let the group connect" in err) == (mode == 0o000)
        assert "Traceback" not in err
    finally:
        shutil.rmtree(d, ignore_errors=True)


@pytest.mark.parametrize(
    ("answer", "fragment"),
    [
        (b"this is not json\n", "not JSON"),
        (b"\xff\xfe\n", "not JSON"),
        (b"[1, 2]\n", "not a JSON object"),
        (b'{"state": "enabled"}\n', 'no boolean "ok"'),
        (b'{"ok": "yes"}\n', 'no boolean "ok"'),
    ],
)
def test_malformed_reply_is_a_protocol_error(
    capsys: pytest.CaptureFixture[str], sock: Path, answer: bytes, fragment: str
) -> None:
    with FakeServer(sock, always(answer)):
        with pytest.raises(errors.ProtocolError, match=fragment), ControlClient(str(sock)) as c:
            c.call({"cmd": "status"})
        code, _, err = run(capsys, sock, "status")
    assert code == errors.EXIT_PROTOCOL == 6
    assert fragment in err


@pytest.mark.parametrize("argv", [("status",), ("status", "--json")])
def test_a_reply_with_a_bad_field_is_a_protocol_error_naming_it(
    capsys: pytest.CaptureFixture[str], sock: Path, fake: FakeGripperd, argv: tuple[str, ...]
) -> None:
    def bad_finger() -> dict[str, Any]:
        status = FakeGripperd.status(fake)
        status["fingers"][1]["alpha_deg"] = "ten"
        return status

    fake.status = bad_finger  # type: ignore[method-assign]
    with FakeServer(sock, fake):
        code, out, err = run(capsys, sock, *argv)
    assert (code, out) == (errors.EXIT_PROTOCOL, "")
    assert "gripperd's reply to status is not the protocol's: fingers[1].alpha_deg: " in err
    assert "must be a number or null, got 'ten'" in err


def test_a_newer_daemons_extra_fields_are_ignored(
    capsys: pytest.CaptureFixture[str], sock: Path, fake: FakeGripperd
) -> None:
    def with_diagnostics() -> dict[str, Any]:
        return {**FakeGripperd.status(fake), "diagnostics": {"can": {"rx": 1}}, "new": 1}

    fake.status = with_diagnostics  # type: ignore[method-assign]
    with FakeServer(sock, fake):
        code, out, _ = run(capsys, sock, "status")
        assert code == 0
        assert out.startswith("state      disabled (backend fake")
        code, out, _ = run(capsys, sock, "status", "--json")
    assert code == 0
    assert json.loads(out)["diagnostics"] == {"can": {"rx": 1}}  # passed on as it came


def test_reply_without_end_is_a_protocol_error(sock: Path) -> None:
    with (
        FakeServer(sock, always(b"x" * (2 << 20))),
        pytest.raises(errors.ProtocolError, match="longer than"),
        ControlClient(str(sock)) as c,
    ):
        c.call({"cmd": "status"})


@pytest.mark.parametrize(
    ("answer", "fragment"),
    [(CLOSE, "before replying"), (b'{"ok": tr' + CLOSE, "in the middle of a reply")],
)
def test_connection_closed_before_a_full_reply(
    capsys: pytest.CaptureFixture[str], sock: Path, answer: bytes, fragment: str
) -> None:
    with FakeServer(sock, always(answer)):
        code, _, err = run(capsys, sock, "status")
    assert code == 3
    assert "closed the connection" in err
    assert fragment in err


def test_a_dropped_idle_connection_is_replaced_and_a_gone_daemon_reported(sock: Path) -> None:
    with FakeServer(sock, FakeGripperd()) as srv:
        client = ControlClient(str(sock)).connect()
        assert client.call({"cmd": "status"})["ok"] is True
        srv.drop_clients()  # the daemon closes an idle client
        assert client.call({"cmd": "status"})["ok"] is True  # on a new connection
        assert srv.connections == 2
    # Now it is gone altogether: the reconnection says so.
    with pytest.raises(errors.DaemonNotRunningError, match="not running"):
        client.call({"cmd": "status"})
    assert not client.connected


@pytest.mark.slow
def test_no_reply_times_out(capsys: pytest.CaptureFixture[str], sock: Path) -> None:
    with FakeServer(sock, always(None)):  # reads, never answers
        with pytest.raises(errors.NoReplyError), ControlClient(str(sock), timeout_s=0.3) as c:
            c.call({"cmd": "status"})
        code = main(["--socket", str(sock), "--timeout", "0.3", "status"])
        _, err = capsys.readouterr()
    assert code == 3
    assert "no reply from gripperd within 0.3 s" in err


def test_error_reply_prints_the_daemons_sentence(
    capsys: pytest.CaptureFixture[str], sock: Path
) -> None:
    sentence = "timeout: the loop did not take the command within 0.5 s"
    with FakeServer(sock, always(json.dumps({"ok": False, "error": sentence}).encode() + b"\n")):
        code, out, err = run(capsys, sock, "enable")
    assert code == errors.EXIT_REFUSED == 1
    assert out == ""
    assert err.strip() == f"gripperctl: gripperd refused enable: {sentence}"


def test_client_keeps_order_skips_blank_lines_and_reassembles(sock: Path) -> None:
    chunks = iter([b"\n", b'{"ok": true, "n"', b": 1}\n"])

    def handler(line: bytes) -> bytes:
        n = json.loads(line)["n"]
        if n == 1:
            return b"".join(chunks)
        return json.dumps({"ok": True, "n": n}).encode() + b"\n"

    with FakeServer(sock, handler) as srv, ControlClient(str(sock)) as c:
        assert [c.call({"cmd": "x", "n": n})["n"] for n in (1, 2, 3)] == [1, 2, 3]
        assert srv.connections == 1  # one connection for every request


def test_refused_reply_raises_with_reply(sock: Path) -> None:
    with (
        FakeServer(sock, always(b'{"ok": false, "error": "nope", "state": "fault"}\n')),
        ControlClient(str(sock)) as c,
    ):
        assert c.call({"cmd": "reset"})["ok"] is False
        with pytest.raises(errors.RefusedError) as info:
            c.command("reset")
    assert info.value.error == "nope"
    assert info.value.reply.state == "fault"


# ----------------------------------------------------------------------------- trust


def _untrusted(capsys: pytest.CaptureFixture[str], path: Path) -> str:
    code = main(["--socket", str(path), "--timeout", "2", "status"])
    err = capsys.readouterr().err
    assert code == errors.EXIT_UNTRUSTED == 7, err
    assert err.startswith(f"gripperctl: refusing to talk to {path}")
    assert "set control_socket.path to a socket in a private directory" in err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize(("mode", "whom"), [(0o1777, "others"), (0o770, "its group")])
def test_a_socket_in_a_directory_others_can_write_is_refused(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, mode: int, whom: str
) -> None:
    """Issue 10: in a world-writable directory (sim.yaml's /tmp) another user who listened
    first got gripperctl's commands.  Refused before connecting, sticky or not."""
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(mode)
    with FakeServer(shared / "ctl.sock", FakeGripperd()) as srv:
        err = _untrusted(capsys, shared / "ctl.sock")
        assert srv.connections == 0  # not even connected
    assert f"its directory {shared} is writable by {whom} (mode {mode:04o}" in err
    assert ("sticky or not" in err) == (mode == 0o1777)


def test_a_private_directory_reached_through_a_link_is_trusted(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    private = tmp_path / "private"
    private.mkdir(mode=0o700)
    (tmp_path / "link").symlink_to(private)
    with FakeServer(private / "ctl.sock", FakeGripperd()) as srv:
        code, out, err = run(capsys, tmp_path / "link" / "ctl.sock", "status")
        assert srv.commands() == ["status"]
    assert (code, err) == (0, "")
    assert out.startswith("state      disabled")


needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="needs root (other users' files)")


@pytest.fixture
def shared_tmp() -> Iterator[Path]:
    """A directory in /tmp (which ``nobody`` can reach), removed afterwards."""
    d = Path(tempfile.mkdtemp(prefix="gripperctl-trust-", dir="/tmp"))
    d.chmod(0o755)
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


@needs_root
def test_another_user_listening_on_the_socket_is_refused(
    capsys: pytest.CaptureFixture[str], shared_tmp: Path
) -> None:
    """The socket file is root's, in root's directory, but ``nobody`` listens on it (an
    impostor that bound it first): the peer's credentials give it away; it gets nothing."""
    from tests.daemon_harness import run_as  # noqa: PLC0415

    nobody = pwd.getpwnam("nobody")
    path = shared_tmp / "ctl.sock"
    shared_tmp.chmod(0o777)  # for the impostor's bind only
    ready_r, ready_w = os.pipe()

    def impostor() -> int:
        """Listen, say so, then answer whatever comes: 0 if no request line came."""
        os.close(ready_r)
        srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        srv.bind(str(path))
        srv.listen(4)
        os.write(ready_w, b"x")
        srv.settimeout(20)
        conn, _ = srv.accept()
        conn.settimeout(5)
        data = b""
        with contextlib.suppress(OSError):
            while chunk := conn.recv(4096):
                data += chunk
                conn.sendall(b'{"ok": true, "state": "enabled", "backend": "fake"}\n')
        return 1 if data else 0

    result: list[int] = []
    child = threading.Thread(
        target=lambda: result.append(run_as(nobody.pw_uid, nobody.pw_gid, [], impostor))
    )
    child.start()
    try:
        os.close(ready_w)
        assert os.read(ready_r, 1) == b"x"
        shared_tmp.chmod(0o755)
        os.chown(path, 0, 0)  # the file looks like root's: only the peer check can tell
        err = _untrusted(capsys, path)
    finally:
        os.close(ready_r)
        child.join(30)
    assert result == [0]  # the impostor got no request
    assert "the process listening there (pid " in err
    assert "user nobody) is not the socket's owner (root)" in err
    assert "nothing was sent" in err


@needs_root
def test_a_socket_not_owned_by_its_directorys_owner_is_refused(
    capsys: pytest.CaptureFixture[str], shared_tmp: Path
) -> None:
    path = shared_tmp / "ctl.sock"
    with FakeServer(path, FakeGripperd()) as srv:
        os.chown(path, pwd.getpwnam("nobody").pw_uid, -1)
        err = _untrusted(capsys, path)
        assert srv.connections == 0
    assert f"the socket belongs to user nobody, its directory {shared_tmp} to root" in err


@needs_root
def test_a_directory_someone_else_made_in_tmp_is_refused(
    capsys: pytest.CaptureFixture[str], shared_tmp: Path
) -> None:
    """Anyone can create a directory in the sticky /tmp first: unless it is root's or
    this user's, the directories above must be root's and closed to others."""
    nobody = pwd.getpwnam("nobody").pw_uid
    os.chown(shared_tmp, nobody, -1)
    path = shared_tmp / "ctl.sock"
    with FakeServer(path, FakeGripperd()) as srv:
        err = _untrusted(capsys, path)
        assert srv.connections == 0
    assert f"its directory {shared_tmp} belongs to nobody (not root, not you)" in err
    assert "/tmp above it is writable by others (mode 1777)" in err


# ----------------------------------------------------------------------------- busy, idle, lost


def _fill_listen_queue(path: Path) -> list[socket.socket]:
    """Connections that fill a listen queue nobody accepts from, up to EAGAIN."""
    held: list[socket.socket] = []
    while True:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.setblocking(False)
        try:
            s.connect(str(path))
        except BlockingIOError:
            s.close()
            return held
        held.append(s)
        assert len(held) < 100


@pytest.mark.slow
def test_a_full_listen_queue_is_waited_for(capsys: pytest.CaptureFixture[str], sock: Path) -> None:
    """Issue 10: beyond the backlog a connection got EAGAIN and gripperctl gave up at
    once; it is retried until --timeout."""
    with FakeServer(sock, FakeGripperd(), backlog=0, accepting=False) as srv:
        held = _fill_listen_queue(sock)
        timer = threading.Timer(0.3, srv.accept_now)
        timer.start()
        try:
            code, out, err = run(capsys, sock, "status")
        finally:
            timer.cancel()
            for s in held:
                s.close()
    assert (code, err) == (0, "")
    assert "state      disabled" in out


def test_a_queue_that_stays_full_is_unreachable(
    capsys: pytest.CaptureFixture[str], sock: Path
) -> None:
    with FakeServer(sock, FakeGripperd(), backlog=0, accepting=False) as srv:
        held = _fill_listen_queue(sock)
        try:
            code = main(["--socket", str(sock), "--timeout", "0.3", "status"])
        finally:
            for s in held:
                s.close()
        assert srv.requests() == []
    err = capsys.readouterr().err
    assert code == errors.EXIT_UNREACHABLE
    assert "did not accept the connection" in err
    assert "listen queue stayed full" in err
    assert "within 0.3 s" in err


def _closing_after_each_reply(fake: FakeGripperd, farewell: bytes = b"") -> Handler:
    """gripperd dropping every client once it has answered (as an idle close would)."""
    return lambda line: (fake(line) or b"") + farewell + CLOSE


@pytest.mark.parametrize("farewell", [b"", b'{"ok": false, "error": "idle: closed"}\n'])
def test_status_watch_survives_the_daemon_closing_idle_clients(
    capsys: pytest.CaptureFixture[str], sock: Path, farewell: bytes
) -> None:
    fake = FakeGripperd()
    with FakeServer(sock, _closing_after_each_reply(fake, farewell)) as srv:
        argv = ("status", "--watch", "--interval", "0.05", "--count", "3")
        code, out, err = run(capsys, sock, *argv)
    assert (code, err) == (0, "")
    assert out.count("state      disabled") == 3
    # One request per connection: every poll after the first needed a new one (found the
    # old one closed, or, if it sent just before the close, repeated the poll once).
    assert set(srv.commands()) == {"status"}
    assert srv.connections == len(srv.commands()) >= 3


@pytest.mark.parametrize(
    ("lost", "code", "tables"),
    [({2}, 0, 3), ({2, 3}, errors.EXIT_UNREACHABLE, 1)],
)
def test_status_watch_repeats_a_poll_lost_under_it_once(
    capsys: pytest.CaptureFixture[str], sock: Path, lost: set[int], code: int, tables: int
) -> None:
    """A request whose connection closes before the reply is sent once more on a new
    connection; lost again, the daemon is reported unreachable."""
    fake = FakeGripperd()
    seen = 0

    def handler(line: bytes) -> bytes | None:
        nonlocal seen
        seen += 1
        return CLOSE if seen in lost else fake(line)  # closed without a reply

    with FakeServer(sock, handler) as srv:
        argv = ("status", "--watch", "--interval", "0.05", "--count", "3")
        got, out, err = run(capsys, sock, *argv)
        assert srv.commands() == ["status"] * (4 if code == 0 else 3)
    assert got == code
    assert out.count("state      disabled") == tables
    assert ("closed the connection before replying" in err) == (code != 0)


# ----------------------------------------------------------------------------- the socket path


def test_socket_path_rules(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = tmp_path / "g.yaml"
    cfg.write_text(f"control_socket:\n  path: {tmp_path}/from-config.sock\n")
    no_etc = tmp_path / "absent.yaml"
    env = {"GRIPPERD_SOCKET": "/env.sock"}
    assert resolve_socket("/arg.sock", str(cfg), env, no_etc).path == "/arg.sock"
    assert resolve_socket(None, str(cfg), env, no_etc).path == "/env.sock"
    got = resolve_socket(None, str(cfg), {}, no_etc)
    assert got.path == f"{tmp_path}/from-config.sock"
    assert got.source == f"control_socket.path in {cfg}"
    assert resolve_socket(None, None, {}, no_etc).path == DEFAULT_SOCKET
    assert resolve_socket(None, None, {}, cfg).path == f"{tmp_path}/from-config.sock"
    # A file this gripperd's schema refuses (a key it does not know): the one key is read.
    future = tmp_path / "future.yaml"
    future.write_text(f"future_section: {{x: 1}}\ncontrol_socket: {{path: {tmp_path}/f.sock}}\n")
    assert resolve_socket(None, str(future), {}, no_etc).path == f"{tmp_path}/f.sock"
    # A configuration with other sections but no control_socket: the default path.
    plain = tmp_path / "plain.yaml"
    plain.write_text("control:\n  rate_hz: 500\n")
    assert resolve_socket(None, str(plain), {}, no_etc).path == DEFAULT_SOCKET
    # An installed configuration that cannot be read is only a default: it falls through.
    unreadable = tmp_path / "bad.yaml"
    unreadable.write_text("control_socket: [unclosed\n")
    fallback = resolve_socket(None, None, {}, unreadable)
    assert fallback.path == DEFAULT_SOCKET
    assert "not valid YAML" in fallback.source


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (None, "cannot read the configuration"),
        ("control_socket: [unclosed\n", "not valid YAML"),
        ("control_socket:\n  path: 5\n", "control_socket.path must be a path"),
    ],
)
def test_bad_config_is_a_usage_error(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, text: str | None, fragment: str
) -> None:
    cfg = tmp_path / "g.yaml"
    if text is not None:
        cfg.write_text(text)
    os.environ.pop("GRIPPERD_SOCKET", None)
    code = main(["--config", str(cfg), "status"])
    _, err = capsys.readouterr()
    assert code == errors.EXIT_USAGE == 2
    assert fragment in err


def test_config_and_env_reach_the_daemon(
    capsys: pytest.CaptureFixture[str],
    server: FakeServer,
    sock: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    cfg = tmp_path / "g.yaml"
    cfg.write_text(
        f"control: {{rate_hz: 500}}\nhal: {{backend: sim}}\n"
        f"control_socket: {{path: {sock}, group: null, mode: 0660}}\n"
    )
    monkeypatch.delenv("GRIPPERD_SOCKET", raising=False)
    assert main(["--config", str(cfg), "status"]) == 0
    monkeypatch.setenv("GRIPPERD_SOCKET", str(sock))
    assert main(["status", "--json"]) == 0
    assert server.commands() == ["status", "status"]
    capsys.readouterr()


# ----------------------------------------------------------------------------- commands


def test_status_table_and_json(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    code, out, _ = run(capsys, sock, "status")
    assert code == 0
    assert "state      disabled (backend fake" in out
    assert "fault      none" in out
    rows = [line.split() for line in out.splitlines() if line.strip()[:1].isdigit()]
    assert [r[0] for r in rows] == ["0", "1", "2"]
    assert rows[1][1:3] == ["10.00", "120.0"]
    code, out, _ = run(capsys, sock, "status", "--json")
    assert code == 0
    reply = json.loads(out)
    assert reply == fake.status() | {"fingers": reply["fingers"]}
    assert len(reply["fingers"]) == 3


def test_status_shows_the_backends_states_and_the_counts_that_are_not_zero(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    code, out, _ = run(capsys, sock, "status")
    assert code == 0
    assert "diagnostics  none" in out.splitlines()  # an older gripperd sends none
    fake.diagnostics = {
        "interface": "socketcan",
        "channel": "vcan0",
        "bus_state": "error_passive",
        "node_state": "active",
        "node_fault": "none",
        "estop_asserted": False,
        "ticks": 750,
        "lvdt_stale": 0,
        "wrong_length": 2,
        "foreign_frames": 1,
        "time_s": 1.25,
        "active_faults": "faults[0] nan finger 2, faults[1] hal_fault bus_off",
    }
    code, out, _ = run(capsys, sock, "status")
    assert code == 0
    shown = out[out.index("diagnostics  ") : out.index("(angles in degrees")]
    tokens = shown.split()
    assert tokens[0] == "diagnostics"
    assert {"bus_state=error_passive", "node_state=active", "node_fault=none"} <= set(tokens)
    assert {"ticks=750", "wrong_length=2", "foreign_frames=1", "time_s=1.25"} <= set(tokens)
    assert 'active_faults="faults[0] nan finger 2, faults[1] hal_fault bus_off"' in shown
    assert "lvdt_stale" not in shown  # zero: not worth a word
    assert "estop_asserted" not in shown
    assert shown.index("node_fault") < shown.index("ticks")  # states first
    assert all(len(line) <= 100 for line in shown.splitlines())
    code, out, _ = run(capsys, sock, "status", "--json")
    assert json.loads(out)["diagnostics"] == fake.diagnostics  # passed through, zeros too


@pytest.mark.parametrize("null_phi", [True, False])
def test_status_shows_phi_only_where_it_is_defined(
    capsys: pytest.CaptureFixture[str],
    server: FakeServer,
    sock: Path,
    fake: FakeGripperd,
    null_phi: bool,
) -> None:
    """Issue 10: after start ``status`` printed phi 120.0 for a straight finger.  phi is
    ``-`` below 1 deg of tilt, whether the daemon sends null (the protocol) or a number (an
    older gripperd); x and y say where the finger is."""
    fake.null_phi = null_phi
    fake.pose = [[0.0, 120.0], [0.4, 30.0], [1.0, -120.0]]
    fake.target = [[0.0, 120.0], [0.4, 30.0], [1.0, -120.0]]
    code, out, _ = run(capsys, sock, "status")
    assert code == 0
    rows = {r[0]: r for r in (ln.split() for ln in out.splitlines()) if r and r[0].isdigit()}
    # finger alpha phi ref-a ref-phi tgt-a tgt-phi x y error coil settled
    assert rows["0"][1:8] == ["0.00", "-", "0.00", "-", "0.00", "-", "0.00"]
    assert rows["1"][1:3] == ["0.40", "-"]
    assert rows["1"][7:9] == ["0.35", "0.20"]  # 0.4 (cos 30, sin 30)
    assert rows["2"][1:3] == ["1.00", "-120.0"]  # from 1 deg up: defined
    assert "phi - below 1 deg of tilt" in out


def test_status_watch_count(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path
) -> None:
    code, out, _ = run(capsys, sock, "status", "--watch", "--interval", "0.05", "--count", "3")
    assert code == 0
    assert out.count("state      disabled") == 3
    code, out, _ = run(capsys, sock, "status", "--json", "--count", "2", "--interval", "0.05")
    assert [json.loads(line)["state"] for line in out.splitlines()] == ["disabled"] * 2
    assert server.commands() == ["status"] * 5
    assert server.connections == 2


def test_fault_is_shown_with_its_message(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    fake.state = "fault"
    fake.fault = {
        "code": "measurement_range",
        "message": "finger 1: LVDT 2",
        "cause_active": True,
        "causes": ["measurement"],
    }
    _, out, _ = run(capsys, sock, "status")
    assert "fault      measurement_range: finger 1: LVDT 2 (cause still present" in out


def test_state_commands(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    assert run(capsys, sock, "enable")[:2] == (0, "state enabled\n")
    assert fake.state == "enabled"
    code, out, _ = run(capsys, sock, "estop")
    assert code == 0
    assert "e-stop latched: state fault" in out
    code, out, err = run(capsys, sock, "enable")
    assert code == 1
    assert "gripperd refused enable: in fault (estop: operator e-stop): reset first" in err
    assert "disable does not clear a fault" in run(capsys, sock, "disable")[1]
    code, out, _ = run(capsys, sock, "reset")
    assert code == 0
    assert "state disabled" in out
    assert fake.state == "disabled"
    assert server.commands() == ["enable", "estop", "enable", "disable", "reset"]


def test_jog_requests(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    fake.state = "enabled"
    code, out, _ = run(capsys, sock, "jog", "1", "--alpha", "20", "--phi", "60")
    assert code == 0
    assert out == "finger 1: target alpha 20.00 phi 60.0 deg\n"
    code, out, _ = run(capsys, sock, "jog", "0", "--dx", "2", "--dy", "-1.5")
    assert code == 0
    assert server.requests() == [
        {"cmd": "jog", "finger": 1, "alpha_deg": 20.0, "phi_deg": 60.0},
        {"cmd": "jog", "finger": 0, "dx_deg": 2.0, "dy_deg": -1.5},
    ]
    assert fake.target[0] == pytest.approx([12.093, -7.125], abs=1e-3)


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["jog", "3", "--alpha", "1", "--phi", "0"], "finger 3 is out of range"),
        (["jog", "-1", "--dx", "1", "--dy", "0"], "finger -1 is out of range"),
        (["jog", "one", "--dx", "1", "--dy", "0"], "a finger is a number"),
        (["jog", "1", "--alpha", "1"], "--alpha and --phi go together"),
        (["jog", "1", "--dy", "1"], "--dx and --dy go together"),
        (["jog", "1", "--alpha", "1", "--phi", "0", "--dx", "1"], "not both"),
        (["jog", "1"], "give a target"),
        (["jog", "--alpha", "1", "--phi", "0"], "give FINGER"),
        (["jog", "1", "--alpha", "nan", "--phi", "0"], "must be finite"),
        (["jog", "1", "--dx", "1", "--dy", "0", "--wait", "--timeout", "0"], "> 0 seconds"),
        (["jog", "--interactive", "--wait"], "takes no target"),
        (["record", "--seconds", "-1", "x.csv"], "> 0 seconds"),
        (["bogus"], "invalid choice"),
    ],
)
def test_usage_errors_exit_2_and_send_nothing(
    capsys: pytest.CaptureFixture[str],
    server: FakeServer,
    sock: Path,
    argv: list[str],
    fragment: str,
) -> None:
    try:
        code = main(["--socket", str(sock), *argv])
    except SystemExit as exc:  # argparse's own errors
        code = int(exc.code or 0)
    _, err = capsys.readouterr()
    assert code == 2
    assert fragment in err
    assert server.requests() == []


@pytest.mark.parametrize(
    ("state", "argv", "fragment"),
    [
        ("enabled", ["jog", "2", "--alpha", "40", "--phi", "0"], "outside the envelope"),
        ("enabled", ["jog", "2", "--dx", "40", "--dy", "0"], "outside the envelope"),
        ("disabled", ["jog", "2", "--dx", "1", "--dy", "0"], "gripper is disabled: enable it"),
        ("fault", ["jog", "2", "--dx", "1", "--dy", "0"], "in fault (estop: operator e-stop)"),
    ],
)
def test_jog_refusals(
    capsys: pytest.CaptureFixture[str],
    server: FakeServer,
    sock: Path,
    fake: FakeGripperd,
    state: str,
    argv: list[str],
    fragment: str,
) -> None:
    fake.state = state
    fake.fault = {"code": "estop", "message": "operator e-stop"} if state == "fault" else None
    code, out, err = run(capsys, sock, *argv)
    assert code == 1
    assert out == ""
    assert err.startswith("gripperctl: gripperd refused jog: ")
    assert fragment in err


def test_jog_wait_settles(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    fake.state, fake.settle_after = "enabled", 3
    argv = ("jog", "1", "--alpha", "20", "--phi", "60", "--wait", "--interval", "0.01")
    code, out, _ = run(capsys, sock, *argv)
    assert code == 0
    assert "finger 1: settled at alpha 20.00 phi 60.0 deg" in out
    assert server.commands() == ["jog", "status", "status", "status"]


def test_jog_to_the_centre_waits_and_reports_in_the_tilt_plane(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    """At the centre the status has no phi (null): --tolerance works from x/y, and the
    report says where the finger is without a made-up direction."""
    fake.state, fake.settle_after = "enabled", 2
    argv = ("jog", "1", "--alpha", "0", "--phi", "0", "--wait", "--interval", "0.01")
    code, out, err = run(capsys, sock, *argv, "--tolerance", "0.5", "--timeout", "5")
    assert (code, err) == (0, "")
    assert "finger 1: settled at alpha 0.00 phi - deg (x 0.00 y 0.00) (error 0.00 deg)" in out


def test_jog_wait_times_out(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    fake.state, fake.settle_after = "enabled", None
    argv = ("jog", "1", "--dx", "1", "--dy", "0", "--wait", "--timeout", "0.3")
    code, _, err = run(capsys, sock, *argv, "--interval", "0.05")
    assert code == errors.EXIT_WAIT_TIMEOUT == 5
    assert "finger 1 did not settle within 0.3 s" in err


def test_jog_wait_tolerance_uses_pose_and_reference(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    fake.state, fake.settle_after = "enabled", None  # 'settled' never comes
    fake.pose[1] = [10.0, 120.0]
    argv = ("jog", "1", "--dx", "0.1", "--dy", "0", "--wait", "--interval", "0.01")
    # Reference halfway (0.05 deg off), pose 0.1 deg off: settled for 0.2, not for 0.01.
    assert run(capsys, sock, *argv, "--tolerance", "0.2")[0] == 0
    assert run(capsys, sock, *argv, "--tolerance", "0.01", "--timeout", "0.2")[0] == 5


def test_jog_wait_fault_and_other_target(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    fake.state, fake.settle_after = "enabled", None
    original = fake.status
    calls = 0

    def status_then_fault() -> dict[str, Any]:
        nonlocal calls
        calls += 1
        if calls == 2:
            fake.state = "fault"
            fake.fault = {
                "code": "coil_duty",
                "message": "finger 1: coil 2 on too long",
                "cause_active": False,
                "causes": [],
            }
        return original()

    fake.status = status_then_fault  # type: ignore[method-assign]
    argv = ("jog", "1", "--dx", "1", "--dy", "0", "--wait", "--interval", "0.01")
    code, _, err = run(capsys, sock, *argv)
    assert code == 1
    assert "gripperd is in fault (coil_duty: finger 1: coil 2 on too long (cause gone" in err
    fake.status = original  # type: ignore[method-assign]
    fake.state, fake.fault = "enabled", None

    def retarget() -> dict[str, Any]:
        fake.target[1] = [5.0, 0.0]
        return original()

    fake.status = retarget  # type: ignore[method-assign]
    code, _, err = run(capsys, sock, *argv)
    assert code == 1
    assert "given another target while waiting" in err


def test_record_copies_the_daemons_file(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path, tmp_path: Path
) -> None:
    dest_dir = tmp_path / "out"
    dest_dir.mkdir()
    dest = dest_dir / "step.csv"
    dest.write_text("old\n")
    code, out, _ = run(capsys, sock, "record", "--seconds", "0.5", "--name", "s1.csv", str(dest))
    assert code == 0
    assert dest.read_text() == recording_csv()
    assert (tmp_path / "records" / "s1.csv").read_text() == recording_csv()
    assert sorted(p.name for p in dest_dir.iterdir()) == ["step.csv"]  # no temp file left
    assert stat.S_IMODE(dest.stat().st_mode) == 0o666 & ~_umask()
    assert f"saved {dest} (6 rows" in out
    reqs = server.requests()
    assert reqs[0] == {"cmd": "record", "seconds": 0.5, "name": "s1.csv"}
    assert {r["cmd"] for r in reqs[1:]} == {"status"}


@pytest.mark.process
def test_record_shows_progress_on_a_terminal(
    server: FakeServer, sock: Path, fake: FakeGripperd, tmp_path: Path
) -> None:
    """On a terminal a line updated in place (stderr), cleared before the result."""
    import pexpect  # type: ignore[import-untyped]  # noqa: PLC0415

    fake.record_after = 6  # six polls of 0.2 s: written at "1.0 s"
    argv = ["--socket", str(sock), "record", "--seconds", "1", str(tmp_path / "r.csv")]
    child = pexpect.spawn(
        gripperctl_argv()[0], [*gripperctl_argv()[1:], *argv], encoding="utf-8", timeout=30
    )
    child.expect(r"\rrecord: 0\.\d / 1\.0 s \(\d+ %\), \d+ s left\x1b\[K")
    child.expect(r"\r\x1b\[Ksaved ")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 0


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@pytest.mark.slow
def test_record_failure_timeout_and_bad_destination(
    capsys: pytest.CaptureFixture[str],
    server: FakeServer,
    sock: Path,
    fake: FakeGripperd,
    tmp_path: Path,
) -> None:
    dest = tmp_path / "r.csv"
    fake.record_error = "disk full"
    code, _, err = run(capsys, sock, "record", "--seconds", "0.1", str(dest))
    assert code == 1
    assert "the recording failed: disk full" in err
    assert not dest.exists()
    fake.record_error, fake.record_after, fake.recording = None, None, None
    code, _, err = run(capsys, sock, "record", "--seconds", "0.1", "--timeout", "0.3", str(dest))
    assert code == 5
    assert "did not write" in err
    n = len(server.requests())
    code, _, err = run(capsys, sock, "record", "--seconds", "1", str(tmp_path / "no" / "r.csv"))
    assert code == 2
    assert "does not exist" in err
    code, _, err = run(capsys, sock, "record", "--seconds", "1", str(tmp_path))
    assert code == 2
    assert "is a directory" in err
    assert len(server.requests()) == n  # refused before asking the daemon


def _write_step_csv(path: Path) -> None:
    """A recording in the daemon's format: each finger steps from 10 to 20 deg at 0.1 s."""
    rows = []
    for k in range(200):
        tk = 0.002 * k
        for f in range(3):
            target = (20.0, 60.0 + 120 * f) if tk >= 0.1 else (10.0, 120.0 * f)
            s = min(1.0, max(0.0, (tk - 0.1) / 0.1))
            a, p = 10 + 10 * s, 120.0 * f + 60 * s
            row = {"t_s": tk, "lateness_us": 20.0, "finger": f, "state": 1}
            row |= pose_fields("", a, p) | pose_fields("_ref", a, p)
            row |= pose_fields("_target", *target)
            row["coil"] = 1 + (k + f) % 3 if 0 < s < 1 else 0
            rows.append(row)
    path.write_text(recording_text(rows))


def _held_near_the_centre(legacy: bool) -> str:
    """Finger 0 held within 0.27 deg of the centre for 2 s at 500 Hz (phi: noise there).

    ``legacy``: the columns of an older gripperd (no x/y, phi written everywhere).
    """
    import numpy as np  # noqa: PLC0415

    rng = np.random.default_rng(10)
    rows = []
    for k in range(1000):
        x, y = rng.uniform(-0.19, 0.19, 2)
        alpha, phi = math.hypot(x, y), math.degrees(math.atan2(y, x))
        row = {"t_s": 0.002 * k, "finger": 0, "state": 1, "coil": int(rng.integers(0, 4))}
        row |= pose_fields("", alpha, phi) | pose_fields("_ref", 0.0, 0.0)
        row |= pose_fields("_target", 0.0, 0.0)
        if legacy:  # an older gripperd wrote phi everywhere (0 at the centre)
            row |= {"phi_deg": phi, "phi_ref_deg": 0.0, "phi_target_deg": 0.0}
        rows.append(row)
    if not legacy:
        return recording_text(rows)
    names = ["t_s", "finger", "alpha_deg", "phi_deg", "alpha_ref_deg", "phi_ref_deg", "coil"]
    names += ["alpha_target_deg", "phi_target_deg", "state"]
    return "\n".join([",".join(names)] + [",".join(str(r[n]) for n in names) for r in rows])


@pytest.mark.slow
def test_plot_writes_a_png_that_shows_something(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    import matplotlib.image  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    csv, png = tmp_path / "step.csv", tmp_path / "step.png"
    _write_step_csv(csv)
    # One finger here (a smaller figure, faster); all three in test_gripperctl_e2e.py.
    assert main(["plot", str(csv), "-o", str(png), "--finger", "1"]) == 0
    assert f"wrote {png} (1 finger(s), 0.398 s)" in capsys.readouterr().out
    image = np.asarray(matplotlib.image.imread(str(png)))
    assert 200 < image.shape[0] < 400  # one row of panels
    assert image.shape[1] > 1000
    rgb = image[..., :3]
    assert float(rgb.std()) > 0.05  # not blank
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50  # lines, text, colours
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step.csv", "step.png"]
    assert main(["plot", str(csv), "-o", str(png), "--finger", "5"]) == 2
    assert "has no finger 5" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("legacy", [False, True])
def test_plot_near_the_centre_shows_the_tilt_plane_and_no_phi(tmp_path: Path, legacy: bool) -> None:
    """Issue 10: a finger held within 0.27 deg of the centre had a phi panel spanning
    -1753 to +65 deg (unwrapped noise).  Now phi is drawn only where alpha >= 1 deg, x and
    y are drawn against the target; an older recording gets x/y from alpha/phi."""
    import matplotlib.pyplot as plt  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from gripperd.gripperctl.plotting import read_recording  # noqa: PLC0415
    from gripperd.plot import figure  # noqa: PLC0415

    csv = tmp_path / "centre.csv"
    csv.write_text(_held_near_the_centre(legacy))
    columns = read_recording(csv)
    assert np.all(np.hypot(columns["x_deg"], columns["y_deg"]) < 0.27)
    fig = figure(columns, [0])
    try:
        _, ax_xy, ax_phi, _, _ = fig.axes[:5]
        drawn = {line.get_label(): np.asarray(line.get_ydata()) for line in ax_phi.lines}
        assert set(drawn) == {"phi", "phi ref", "phi target"}
        assert all(np.isnan(v).all() for v in drawn.values())  # not one point of noise
        xy = {line.get_label(): np.asarray(line.get_ydata()) for line in ax_xy.lines}
        assert np.array_equal(xy["x"], columns["x_deg"])
        assert np.array_equal(xy["y"], columns["y_deg"])
        assert np.array_equal(xy["x target"], np.zeros(1000))
    finally:
        plt.close(fig)
    assert main(["plot", str(csv), "-o", str(tmp_path / "centre.png")]) == 0


@pytest.mark.slow
def test_plot_reads_columns_by_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Columns in another order, one more than today, empty fields: read by name."""
    from gripperd.gripperctl.plotting import read_recording  # noqa: PLC0415

    text = recording_csv().splitlines()
    header = text[0].split(",")
    order = list(reversed(range(len(header))))
    lines = [",".join([header[i] for i in order] + ["future_column"])]
    lines += [",".join([row.split(",")[i] for i in order] + ["7"]) for row in text[1:]]
    csv = tmp_path / "shuffled.csv"
    csv.write_text("\n".join(lines) + "\n")
    columns = read_recording(csv)
    assert list(columns["finger"]) == [0, 1, 2, 0, 1, 2]
    assert columns["alpha_target_deg"].tolist() == [20.0] * 6
    assert columns["x_target_deg"][1] == pytest.approx(-10.0)
    assert math.isnan(columns["p1_rate_per_s"][0])  # empty: not a number
    assert main(["plot", str(csv), "-o", str(tmp_path / "o.png")]) == 0
    assert "wrote" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (None, "cannot read"),
        ("a,b\n1,2\n", "not a gripperd recording"),
        ("t_s,finger,state,coil,alpha_deg,phi_deg,x_deg\n1,2,3,4,5,6,7\n", "no column(s) "),
        (recording_csv().splitlines()[0] + "\n", "has no rows"),
        (recording_csv() + "1,2,x\n", "not a CSV of numbers"),
    ],
)
def test_plot_bad_input_is_a_usage_error(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, content: str | None, fragment: str
) -> None:
    csv = tmp_path / "in.csv"
    if content is not None:
        csv.write_text(content)
    assert main(["plot", str(csv), "-o", str(tmp_path / "o.png")]) == 2
    assert fragment in capsys.readouterr().err
    assert not (tmp_path / "o.png").exists()


def test_plot_without_matplotlib_says_how_to_install(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    csv = tmp_path / "in.csv"
    csv.write_text(recording_csv())
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib: ImportError
    assert main(["plot", str(csv), "-o", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    assert "plot needs matplotlib" in err
    assert "pip install 'gripperd[plot]'" in err


# ----------------------------------------------------------------------------- help


def _subcommands() -> list[str]:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert sub.choices is not None
    return sorted(sub.choices)


def test_every_command_has_help_with_examples(capsys: pytest.CaptureFixture[str]) -> None:
    names = _subcommands()
    assert names == [
        "calibrate",
        "disable",
        "enable",
        "estop",
        "jog",
        "plot",
        "record",
        "reset",
        "status",
    ]
    for name in names:
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
        out = capsys.readouterr().out
        assert "examples:" in out
        assert f"gripperctl {name}" in out
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for code in ("0 ", "1 ", "2 ", "3 ", "4 ", "5 ", "6 ", "7 ", "130"):
        assert f"\n  {code}" in out
    assert "GRIPPERD_SOCKET" in out


def test_docs_list_the_exit_codes() -> None:
    doc = (ROOT / "docs" / "gripperctl.md").read_text()
    for line in errors.EXIT_CODES_HELP.splitlines()[1:]:
        code = line.split()[0]
        if code.isdigit():
            assert f"| {code} |" in doc, code
