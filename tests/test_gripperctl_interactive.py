"""``gripperctl jog --interactive``: keys, the session logic, and the mode in a real pty.

Three layers: ``decode_keys`` (pure), ``JogSession``/``hold_in_place`` against the fake
daemon over a real socket, and the whole mode in a pseudo-terminal (pexpect) against the
fake (what is sent, how it ends, that the terminal is restored) and against a real
``gripperd run`` (the targets move by the step, space latches the e-stop, leaving holds
the fingers where they are).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pexpect  # type: ignore[import-untyped]
import pytest

from gripperd.gripperctl.client import ControlClient
from gripperd.gripperctl.interactive import JogSession, hold_in_place, leave
from gripperd.gripperctl.main import main
from gripperd.gripperctl.terminal import decode_keys
from tests.daemon_harness import AT_REST, Daemon, daemon_config, running
from tests.test_gripperctl_support import (
    CLOSE,
    FakeGripperd,
    FakeServer,
    always,
    gripperctl_argv,
)

RIGHT, LEFT, UP, DOWN = "\x1b[C", "\x1b[D", "\x1b[A", "\x1b[B"
EXPECT_S = 20


# ----------------------------------------------------------------------------- keys


def test_decode_keys() -> None:
    assert decode_keys(b"\x1b[A\x1b[B\x1b[C\x1b[D") == (["up", "down", "right", "left"], b"")
    assert decode_keys(b"\x1bOA\x1bOD") == (["up", "left"], b"")  # application cursor mode
    assert decode_keys(b"12+- q\x03") == (["1", "2", "+", "-", "space", "q", "ctrl-c"], b"")
    assert decode_keys(b"\x1b[1;5C\x1b[3~x") == (["esc-seq", "esc-seq", "x"], b"")
    assert decode_keys(b"a\x1b") == (["a"], b"\x1b")  # the rest of the sequence comes next
    assert decode_keys(b"a\x1b[") == (["a"], b"\x1b[")
    assert decode_keys(b"\x1b[" + b"C") == (["right"], b"")
    assert decode_keys(b"\x1bq") == (["esc", "q"], b"")
    assert decode_keys(b"\x04\x1a\x1c\x07") == (["ctrl-d", "ctrl-z", "ctrl-\\"], b"")


# ----------------------------------------------------------------------------- session logic


@pytest.fixture
def sock(tmp_path: Path) -> Path:
    return tmp_path / "ctl.sock"


@pytest.fixture
def fake() -> FakeGripperd:
    return FakeGripperd()


@pytest.fixture
def server(sock: Path, fake: FakeGripperd) -> Iterator[FakeServer]:
    with FakeServer(sock, fake) as srv:
        yield srv


def test_session_keys(server: FakeServer, sock: Path, fake: FakeGripperd) -> None:
    with ControlClient(str(sock)) as client:
        s = JogSession(client, finger=1, step_deg=1.0)
        s.refresh()
        s.handle_key("right")
        assert "jog refused: gripper is disabled: enable it first" in s.message
        s.handle_key("e")
        assert fake.state == "enabled"
        s.handle_key("right")
        s.handle_key("+")
        assert s.step_deg == 2.0
        s.handle_key("up")
        s.handle_key("-")
        s.handle_key("-")
        assert s.step_deg == 0.5
        s.handle_key("0")
        s.handle_key("left")
        s.handle_key("down")
        s.handle_key("7")
        assert "no finger 7" in s.message
        assert s.finger == 0
        s.handle_key("-")
        s.handle_key("-")
        s.handle_key("-")
        assert s.step_deg == 0.1  # the smallest step stays
        s.handle_key("x")
        assert "does nothing" in s.message
        assert not s.done
        s.handle_key("space")
        assert fake.state == "fault"
        assert s.message.startswith("E-STOP: state fault")
        s.handle_key("r")
        assert fake.state == "disabled"
        s.handle_key("q")
        assert s.done
        assert s.exit_code == 0
    jogs = [r for r in server.requests() if r["cmd"] == "jog"]
    assert jogs == [
        {"cmd": "jog", "finger": 1, "dx_deg": 1.0, "dy_deg": 0.0},  # refused: disabled
        {"cmd": "jog", "finger": 1, "dx_deg": 1.0, "dy_deg": 0.0},
        {"cmd": "jog", "finger": 1, "dx_deg": 0.0, "dy_deg": 2.0},
        {"cmd": "jog", "finger": 0, "dx_deg": -0.5, "dy_deg": 0.0},
        {"cmd": "jog", "finger": 0, "dx_deg": 0.0, "dy_deg": -0.5},
    ]
    x1 = 10 * math.cos(math.radians(120)) + 1
    y1 = 10 * math.sin(math.radians(120)) + 2
    assert fake.target[1] == pytest.approx(
        [math.hypot(x1, y1), math.degrees(math.atan2(y1, x1))], abs=1e-9
    )
    with ControlClient(str(sock)) as client:
        s = JogSession(client)
        s.handle_key("ctrl-c")
        assert (s.done, s.exit_code) == (True, 130)


def test_hold_in_place_retargets_every_finger_to_its_measured_pose(
    server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    fake.state = "enabled"
    fake.pose = [[11.0, 5.0], [12.0, 100.0], [13.0, -90.0]]
    with ControlClient(str(sock)) as client:
        text = hold_in_place(client)
    assert "every finger re-targeted to its measured pose" in text
    assert [r for r in server.requests() if r["cmd"] == "jog"] == [
        {"cmd": "jog", "finger": i, "alpha_deg": a, "phi_deg": p}
        for i, (a, p) in enumerate(fake.pose)
    ]
    assert fake.target == fake.pose


def test_hold_in_place_near_the_centre_uses_the_tilt_plane(
    server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    """Below 1 deg the status sends phi null: the finger is still held where it is (from
    x/y), not called unknown (which would disable the gripper)."""
    fake.state = "enabled"
    fake.pose[1] = [0.5, 40.0]
    with ControlClient(str(sock)) as client:
        s = JogSession(client, finger=1)
        s.refresh()
        rows = s.lines(120)
        text = hold_in_place(client)
    assert "every finger re-targeted to its measured pose" in text
    assert fake.state == "enabled"
    jog = [r for r in server.requests() if r["cmd"] == "jog"][1]
    assert (jog["alpha_deg"], jog["phi_deg"]) == pytest.approx((0.5, 40.0), abs=1e-9)
    # The status line: phi "-", x/y and the target's x/y instead.
    assert rows[1].split() == [
        "finger",
        "alpha",
        "phi",
        "x",
        "y",
        "tgt",
        "x",
        "tgt",
        "y",
        "coil",
        "settled",
    ]
    assert rows[3].split()[:7] == [">", "1", "0.50", "-", "0.38", "0.32", "-5.00"]


def test_hold_in_place_disables_when_a_finger_cannot_be_held(
    server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    fake.state = "enabled"
    fake.pose[2] = [31.0, 0.0]  # outside the 30 deg envelope: the jog is refused
    with ControlClient(str(sock)) as client:
        text = hold_in_place(client)
    assert "could not re-target finger 2" in text
    assert "disabled instead" in text
    assert fake.state == "disabled"
    assert server.commands()[-1] == "disable"


def test_hold_in_place_sends_nothing_unless_enabled(
    server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    for state in ("disabled", "fault"):
        fake.state = state
        with ControlClient(str(sock)) as client:
            assert "no finger is driven" in hold_in_place(client)
    assert server.commands() == ["status", "status"]


def test_leave_reconnects_once_then_says_what_it_could_not_do(
    server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    fake.state = "enabled"
    client = ControlClient(str(sock)).connect()
    client.call({"cmd": "status"})
    server.drop_clients()  # this connection is gone, the daemon is still there
    text, code = leave(client)
    assert code == 0
    assert "re-targeted" in text
    assert server.connections == 2
    server.close()  # now the daemon is gone
    text, code = leave(client)
    assert code == 3
    assert "could not reach gripperd to stop the fingers" in text
    assert "the daemon's state is what it is" in text


def test_estop_goes_out_on_a_new_connection_if_needed(
    server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    with ControlClient(str(sock)) as client:
        s = JogSession(client)
        s.refresh()
        server.drop_clients()
        s.handle_key("space")
    assert fake.state == "fault"
    assert server.commands()[-1] == "estop"


def test_session_survives_the_daemon_closing_idle_clients(sock: Path) -> None:
    """gripperd drops idle clients: the next key goes out on a new connection; a command
    lost under its request is reported and not repeated (a relative jog would add up)."""
    fake = FakeGripperd()
    lose_next_jog = False

    def handler(line: bytes) -> bytes:
        nonlocal lose_next_jog
        if lose_next_jog and b'"jog"' in line:
            lose_next_jog = False
            return CLOSE  # lost before the reply
        return (fake(line) or b"") + CLOSE  # answered, then dropped

    with FakeServer(sock, handler) as srv, ControlClient(str(sock)) as client:
        s = JogSession(client, finger=0)
        s.refresh()
        srv.wait_all_closed()  # dropped before the next key, as an idle client would be
        s.handle_key("e")
        assert s.message == "enable: state enabled"
        srv.wait_all_closed()
        s.handle_key("right")
        assert s.message.startswith("jog finger 0 dx +1 dy +0: target")
        srv.wait_all_closed()
        lose_next_jog = True
        s.handle_key("up")
        assert "connection was lost before gripperd answered jog: not repeated" in s.message
        assert not s.done
        s.refresh()
        assert s.status is not None
        assert s.status.state == "enabled"
        jogs = [r for r in srv.requests() if r["cmd"] == "jog"]
    assert [(r["dx_deg"], r["dy_deg"]) for r in jogs] == [(1.0, 0.0), (0.0, 1.0)]  # once each
    assert fake.target[0] == pytest.approx([11.0, 0.0])  # the lost one was not applied


def test_refused_status_and_estop_keep_the_session(sock: Path) -> None:
    busy = b'{"ok": false, "error": "timeout: the loop did not take the command"}\n'
    with FakeServer(sock, always(busy)), ControlClient(str(sock)) as client:
        s = JogSession(client)
        s.refresh()
        assert s.message == "status refused: timeout: the loop did not take the command"
        s.handle_key("space")
        assert s.message.startswith("E-STOP NOT CONFIRMED: timeout")
        assert not s.done


def test_interactive_needs_a_terminal(
    capsys: pytest.CaptureFixture[str], server: FakeServer, sock: Path
) -> None:
    assert main(["--socket", str(sock), "jog", "--interactive"]) == 2
    assert "needs a terminal" in capsys.readouterr().err
    assert server.requests() == []


# ----------------------------------------------------------------------------- in a pty


def spawn(sock: Path, *extra: str, shell: bool = True) -> pexpect.spawn:
    """The interactive mode in a pty; with ``shell``, then its exit code and ``stty -a``."""
    argv = [*gripperctl_argv(), "--socket", str(sock), "jog", "--interactive", *extra]
    if shell:
        line = " ".join(argv) + '; echo "EXIT=$?"; stty -a'
        return pexpect.spawn(
            "bash",
            ["--norc", "--noprofile", "-c", line],
            dimensions=(40, 120),
            encoding="utf-8",
            timeout=EXPECT_S,
        )
    return pexpect.spawn(
        argv[0], argv[1:], dimensions=(40, 120), encoding="utf-8", timeout=EXPECT_S
    )


def finish(child: pexpect.spawn) -> tuple[int, str]:
    """The mode's exit code (echoed by the shell) and what stty said after it."""
    child.expect(r"EXIT=(\d+)")
    code = int(child.match.group(1))
    child.expect(pexpect.EOF)
    stty = str(child.before)
    child.close()
    return code, stty


def assert_terminal_restored(stty: str) -> None:
    words = stty.split()
    assert "icanon" in words
    assert "echo" in words
    assert "isig" in words
    assert "-icanon" not in words
    assert "-echo" not in words


@pytest.mark.process
def test_pty_keys_quit_and_terminal_restored(
    server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    child = spawn(sock, "1")
    child.expect("state disabled")
    child.send("e")
    child.expect("enable: state enabled")
    child.send(RIGHT)
    child.expect(r"jog finger 1 dx \+1 dy \+0")
    child.send("+")
    child.expect("step 2 deg")
    child.send("2")
    child.expect("finger 2 selected")
    child.send(UP)
    child.expect(r"jog finger 2 dx \+0 dy \+2")
    child.send("q")
    code, stty = finish(child)
    assert code == 0
    assert_terminal_restored(stty)
    reqs = server.requests()
    jogs = [r for r in reqs if r["cmd"] == "jog"]
    assert jogs[:2] == [
        {"cmd": "jog", "finger": 1, "dx_deg": 1.0, "dy_deg": 0.0},
        {"cmd": "jog", "finger": 2, "dx_deg": 0.0, "dy_deg": 2.0},
    ]
    # Leaving: every finger re-targeted to the pose the last status showed.
    assert [sorted(r) for r in jogs[2:]] == [["alpha_deg", "cmd", "finger", "phi_deg"]] * 3
    assert [r["finger"] for r in jogs[2:]] == [0, 1, 2]
    assert fake.target == fake.pose


@pytest.mark.process
def test_pty_space_is_estop_and_ctrl_c_leaves_with_130(
    server: FakeServer, sock: Path, fake: FakeGripperd
) -> None:
    fake.state = "enabled"
    child = spawn(sock)
    child.expect("state enabled")
    child.send(LEFT)
    child.expect(r"jog finger 0 dx -1 dy \+0")
    child.send("\x03")  # raw mode: Ctrl-C is a key, the mode leaves cleanly
    code, stty = finish(child)
    assert code == 130
    assert_terminal_restored(stty)
    assert server.commands()[-3:] == ["jog", "jog", "jog"]  # held in place on the way out
    child = spawn(sock)
    child.expect("state enabled")
    child.send(" ")
    child.expect("E-STOP: state fault")
    child.send("q")
    code, stty = finish(child)
    assert code == 0
    assert_terminal_restored(stty)
    assert fake.state == "fault"
    cmds = server.commands()
    assert set(cmds[cmds.index("estop") + 1 :]) == {"status"}  # in fault: nothing to hold


@pytest.mark.process
def test_pty_lost_connection(server: FakeServer, sock: Path, fake: FakeGripperd) -> None:
    fake.state = "enabled"
    child = spawn(sock, "--interval", "0.05")
    child.expect("state enabled")
    server.close()  # the daemon goes away under the mode
    child.expect("could not reach gripperd to stop the fingers")
    code, stty = finish(child)
    assert code == 3
    assert_terminal_restored(stty)


@pytest.mark.process
def test_pty_survives_idle_disconnects(sock: Path) -> None:
    """With a status poll every 2 s and gripperd dropping clients idle for 0.2 s, keys
    pressed in between still work (issue 10: the daemon closes idle connections)."""
    import time  # noqa: PLC0415

    fake = FakeGripperd()
    with FakeServer(sock, fake, idle_timeout_s=0.2) as srv:
        child = spawn(sock, "--interval", "2")
        child.expect("state disabled")
        time.sleep(0.5)  # dropped meanwhile (on a slow machine perhaps not: then it is easy)
        child.send("e")
        child.expect("enable: state enabled")
        time.sleep(0.5)
        child.send(RIGHT)
        child.expect(r"jog finger 0 dx \+1 dy \+0: target")
        child.send("q")
        code, stty = finish(child)
        assert code == 0
        assert_terminal_restored(stty)
        assert fake.state == "enabled"
        assert srv.commands().count("enable") == 1


@pytest.mark.process
def test_pty_sigterm_holds_the_fingers(server: FakeServer, sock: Path, fake: FakeGripperd) -> None:
    fake.state = "enabled"
    child = spawn(sock, shell=False)
    child.expect("state enabled")
    child.send(DOWN)
    child.expect(r"jog finger 0 dx \+0 dy -1")
    child.kill(signal.SIGTERM)
    child.expect("every finger re-targeted to its measured pose")
    child.expect(pexpect.EOF)
    child.close()
    assert child.exitstatus == 128 + signal.SIGTERM
    assert server.commands()[-3:] == ["jog", "jog", "jog"]


# ----------------------------------------------------------------------------- a real gripperd


@pytest.fixture(scope="module")
def daemon() -> Iterator[Daemon]:
    """gripperd on sim with a very slow reference (0.1 deg/s): a jog of a few degrees is
    still on its way a minute later, whatever the machine's load; the tests look at
    targets and at what gripperctl reports, not at the chattering pose.  The fingers start
    straight; the tests' own connection is held for the module (no idle hang-up)."""
    tmp = Path(tempfile.mkdtemp(prefix="gctl-i-", dir="/tmp"))
    config = daemon_config(
        tmp,
        hal=AT_REST,
        reference={"max_speed_rad_s": 0.002},
        control_socket={"idle_timeout_s": 3600},
    )
    try:
        with running(tmp, config) as d:
            yield d
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def status_json(d: Daemon) -> dict[str, Any]:
    """``gripperctl status --json``, a separate process from the interactive one."""
    proc = subprocess.run(
        [*gripperctl_argv(), "--socket", str(d.socket), "status", "--json"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    value: dict[str, Any] = json.loads(proc.stdout)
    return value


def target_xy(status: dict[str, Any], finger: int) -> tuple[float, float]:
    f = status["fingers"][finger]
    return float(f["target_x_deg"]), float(f["target_y_deg"])


@pytest.mark.process
def test_interactive_against_gripperd(daemon: Daemon) -> None:
    daemon("reset")
    enabled = daemon("enable")
    assert enabled["ok"] is True, (enabled, daemon.status()["fault"])
    start = target_xy(status_json(daemon), 1)
    child = spawn(daemon.socket)
    child.expect("state enabled")
    child.send("1")
    child.expect("finger 1 selected")
    child.send(RIGHT)
    child.expect(r"jog finger 1 dx \+1 dy \+0")
    child.send(RIGHT)
    child.expect(r"jog finger 1 dx \+1 dy \+0: target")
    moved = target_xy(status_json(daemon), 1)
    assert moved == pytest.approx((start[0] + 2.0, start[1]), abs=0.02)
    child.send("+")
    child.expect("step 2 deg")
    child.send(UP)
    child.expect(r"jog finger 1 dx \+0 dy \+2")
    up = target_xy(status_json(daemon), 1)
    assert up == pytest.approx((moved[0], moved[1] + 2.0), abs=0.02)
    child.send(" ")
    child.expect("E-STOP: state fault")
    status = status_json(daemon)
    assert status["state"] == "fault"
    assert status["fault"]["code"] == "estop"
    child.send("q")
    code, stty = finish(child)
    assert code == 0
    assert_terminal_restored(stty)


@pytest.mark.process
def test_leaving_holds_a_moving_finger_where_it_is(daemon: Daemon) -> None:
    daemon("reset")
    assert daemon("enable")["ok"] is True
    start = target_xy(status_json(daemon), 0)
    child = spawn(daemon.socket, "0", "--step", "5")
    child.expect("state enabled")
    child.send(RIGHT)  # 5 deg at 1 deg/s: seconds away
    child.expect(r"jog finger 0 dx \+5 dy \+0")
    child.send("q")
    child.expect("every finger re-targeted to its measured pose")
    code, stty = finish(child)
    assert code == 0
    assert_terminal_restored(stty)
    status = status_json(daemon)
    assert status["state"] == "enabled"
    # The jogged target (start + 5 along x) was replaced by the pose the finger was in:
    # at 0.1 deg/s its reference had gone a few hundredths of that way, and the pose
    # chatters within a few degrees of the reference, so 5 deg along x is out of reach.
    held = target_xy(status, 0)
    assert math.hypot(held[0] - (start[0] + 5.0), held[1] - start[1]) > 1.0
    assert os.path.exists(daemon.socket)
