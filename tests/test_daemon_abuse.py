"""``gripperd run`` under abuse (issue 10): real processes, real sockets, real signals.

Each test names the defect it covers.  Where a figure depends on the machine, the test
asserts a bound a loaded machine can only make safer (a stall at least as long as the
process was stopped), never that something is fast.
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import json
import multiprocessing
import os
import signal
import socket
import struct
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from gripperd.daemon.control_process import CONTROL_NICENESS
from gripperd.gripperctl.client import ControlClient
from gripperd.gripperctl.errors import CtlError
from tests.daemon_harness import GRIPPERD, ROOT, Client, Daemon, daemon_config, running

pytestmark = pytest.mark.process


def _peer_pid(path: Path) -> int:
    """The pid of the process serving the socket (SO_PEERCRED)."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        s.connect(str(path))
        pid, _uid, _gid = struct.unpack(
            "3i", s.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, 12)
        )
        return int(pid)
    finally:
        s.close()


def _threads(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/task"))


def _record(d: Daemon, seconds: float, name: str) -> list[dict[str, str]]:
    """A recording through the socket, once its file is written."""
    reply = d("record", seconds=seconds, name=name)
    assert reply["ok"], reply
    s = d.wait_for(lambda s: not (s["recording"] or {}).get("active", True), timeout_s=30)
    assert s["recording"]["error"] is None, s["recording"]
    with Path(reply["path"]).open() as fh:
        return list(csv.DictReader(fh))


# -- defect 3: clients cannot take the loop's time ---------------------------------------------
def test_the_loop_runs_alone_in_its_process_and_clients_talk_to_another(tmp_path: Path) -> None:
    with running(tmp_path, daemon_config(tmp_path)) as d:
        loop_pid = d.popen.pid
        server_pid = _peer_pid(d.socket)
        assert server_pid != loop_pid  # the socket is served by the control process
        assert _threads(loop_pid) == 1  # no server or writer thread shares the loop's GIL
        stat = Path(f"/proc/{server_pid}/stat").read_text().rsplit(")", 1)[1].split()
        assert stat[1] == str(loop_pid)  # the control process is the loop's child
        loop_nice = int(Path(f"/proc/{loop_pid}/stat").read_text().rsplit(")", 1)[1].split()[16])
        assert int(stat[16]) >= min(19, loop_nice + CONTROL_NICENESS)  # second to the loop
        # A recording request allocates nothing in the loop: its buffer was made at start.
        rss0 = _rss_kib(loop_pid)
        for _ in range(40):
            d("record", seconds=60.0, name="big.csv")  # the first is taken, the rest busy
        assert _rss_kib(loop_pid) - rss0 < 2048


def _rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise AssertionError("no VmRSS")


# -- defect 2: a frozen loop latches ----------------------------------------------------------
def test_a_frozen_loop_latches_a_stall_and_the_recording_shows_it(tmp_path: Path) -> None:
    config = daemon_config(tmp_path, supervisor={"max_stall_s": 0.5, "max_overruns": 250})
    with running(tmp_path, config) as d:
        assert d("enable")["ok"]
        assert d("jog", finger=0, alpha_deg=20.0, phi_deg=60.0)["ok"]
        d.wait_for(lambda s: any(f["coil"] for f in s["fingers"]))
        reply = d("record", seconds=3.0, name="freeze.csv")
        assert reply["ok"]
        time.sleep(0.5)
        d.signal(signal.SIGSTOP)
        time.sleep(1.0)  # frozen for at least a second
        d.signal(signal.SIGCONT)
        s = d.wait_for(lambda s: s["state"] == "fault", timeout_s=10)
        assert s["fault"]["code"] == "stall"
        assert "stalled for" in s["fault"]["message"]
        # The whole freeze, not one period; 500 Hz: every deadline of the second missed.
        # The status that first shows the fault may come from the tick that latched it,
        # frozen inside (then the next tick counts the missed deadlines): the next ones say.
        s = d.wait_for(
            lambda s: s["loop"]["lateness_max_us"] >= 0.9e6 and s["loop"]["skipped"] >= 400,
            timeout_s=5,
        )
        assert s["state"] == "fault"
        s = d.wait_for(lambda s: not (s["recording"] or {}).get("active", True), timeout_s=30)
        with Path(reply["path"]).open() as fh:
            rows = list(csv.DictReader(fh))
    t = [float(r["t_s"]) for r in rows if r["finger"] == "0"]
    gaps = [b - a for a, b in itertools.pairwise(t)]
    i = max(range(len(gaps)), key=gaps.__getitem__)
    assert gaps[i] >= 0.9  # the time axis is the deadlines': the freeze shows
    after = [r for r in rows if float(r["t_s"]) >= t[i + 1]]
    assert float(after[0]["lateness_us"]) >= 0.9e6
    assert {r["coil"] for r in after} == {"0"}  # no coil fired on the stale estimator
    assert {r["state"] for r in after} == {"0"}


def test_a_short_stall_moves_the_lateness_figures(tmp_path: Path) -> None:
    """A 50 ms stall used to leave lateness_max_us at a period."""
    with running(tmp_path, daemon_config(tmp_path)) as d:
        d.signal(signal.SIGSTOP)
        time.sleep(0.05)
        d.signal(signal.SIGCONT)
        s = d.wait_for(lambda s: (s["loop"]["lateness_max_us"] or 0) >= 40e3, timeout_s=10)
        assert s["state"] == "disabled"  # within max_stall_s: figures, no fault


# -- defect 1: the e-stop cannot be locked out ------------------------------------------------
def test_gripperctl_estop_gets_through_sixteen_hostile_clients(tmp_path: Path) -> None:
    with running(tmp_path, daemon_config(tmp_path)) as d:
        assert d("enable")["ok"]
        d.client.close()  # the harness's own connection would be the sixteenth
        hostile = []
        for i in range(16):  # half idle (held for idle_timeout_s), half sent "{"
            s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            s.connect(str(d.socket))
            if i % 2:
                s.sendall(b"{")
            hostile.append(s)
        out = subprocess.run(
            [sys.executable, "-m", "gripperd.gripperctl.main", "--socket", str(d.socket), "estop"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        assert out.returncode == 0, out.stderr
        for s in hostile:
            s.close()
        d.client = Client(d.socket)
        assert d.status()["fault"]["code"] == "estop"
    assert "control_socket_full" in d.event_names()  # it came in on an extra slot


def test_sigusr1_is_an_estop_nobody_can_block(tmp_path: Path) -> None:
    with running(tmp_path, daemon_config(tmp_path)) as d:
        assert d("enable")["ok"]
        d.signal(signal.SIGUSR1)
        s = d.wait_for(lambda s: s["state"] == "fault")
        assert s["fault"]["code"] == "estop"
        assert "SIGUSR1" in s["fault"]["message"]
        assert d("reset") == {"ok": True, "state": "disabled"}
        assert d.popen.poll() is None


# -- defect 4: every signal ends with the coils off -------------------------------------------
@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGQUIT, signal.SIGINT, signal.SIGALRM])
def test_signals_that_used_to_kill_stop_cleanly_and_keep_the_recording(
    tmp_path: Path, sig: signal.Signals
) -> None:
    d = Daemon(tmp_path, daemon_config(tmp_path, daemon={"start_enabled": True}))
    try:
        assert d("jog", finger=1, alpha_deg=25.0, phi_deg=0.0)["ok"]
        reply = d("record", seconds=30.0, name="cut.csv")
        assert reply["ok"]
        time.sleep(0.5)
        d.signal(sig)
        assert d.popen.wait(30) == 0
    finally:
        d.stop()
    stopped = d.events[-1]
    assert stopped["event"] == "stopped"
    assert stopped["coils"] == "off"
    assert stopped["signal"] == sig.name
    assert not d.socket.exists()
    with Path(reply["path"]).open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) >= 3 * 100  # at least the 0.5 s before the signal, at 500 Hz
    assert "Traceback" not in d.log_text()


def test_ctrl_z_latches_an_estop_and_stops_the_loop_only_after_the_coils(
    tmp_path: Path,
) -> None:
    with running(tmp_path, daemon_config(tmp_path, daemon={"start_enabled": True})) as d:
        assert d("jog", finger=1, alpha_deg=25.0, phi_deg=0.0)["ok"]
        d.wait_for(lambda s: any(f["coil"] for f in s["fingers"]))
        d.signal(signal.SIGTSTP)
        deadline = time.monotonic() + 10
        while Path(f"/proc/{d.popen.pid}/stat").read_text().split()[2] != "T":
            assert time.monotonic() < deadline, "the loop did not stop itself"
            time.sleep(0.01)
        s = d.status()  # answered by the control process meanwhile
        assert s["state"] == "fault"
        assert s["fault"]["code"] == "estop"
        assert [f["coil"] for f in s["fingers"]] == [0, 0, 0]
        d.signal(signal.SIGCONT)
        rows = _record(d, 0.2, "after.csv")
        assert {r["coil"] for r in rows} == {"0"}


_SLOW_OPEN = textwrap.dedent(
    """
    import sys, time
    from gripperd import compose
    from gripperd.commands.main import main
    from hal.sim.backend import SimBackend

    class SlowNode(SimBackend):
        def _open(self):
            time.sleep(60)  # a node that takes its time to answer
            super()._open()

    compose.backend = lambda c: SlowNode(c.finger, c.control.rate_hz, c.hal.sim)
    sys.exit(main(sys.argv[1:]))
    """
)


def test_sigterm_during_a_long_start_is_obeyed_at_once(tmp_path: Path) -> None:
    config = daemon_config(tmp_path)
    path = tmp_path / "gripperd.yaml"
    path.write_text(yaml.safe_dump(config))
    driver = tmp_path / "driver.py"
    driver.write_text(_SLOW_OPEN)
    proc = subprocess.Popen(
        [sys.executable, str(driver), "run", "--config", str(path)],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.stderr is not None
    for line in proc.stderr:  # the socket is up, the backend is opening
        if "control_socket_listening" in line:
            break
    time.sleep(0.3)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    rest = proc.stderr.read()
    assert proc.wait(30) == 0
    assert time.monotonic() - t0 < 30  # not after the 60 s open
    assert "start_abandoned" in rest
    assert not Path(config["control_socket"]["path"]).exists()


# -- the two processes watch each other --------------------------------------------------------
def test_a_dead_control_process_faults_the_loop_and_ends_it(tmp_path: Path) -> None:
    d = Daemon(tmp_path, daemon_config(tmp_path, daemon={"start_enabled": True}))
    try:
        os.kill(_peer_pid(d.socket), signal.SIGKILL)
        assert d.popen.wait(30) == 1
    finally:
        d.stop()
    names = d.event_names()
    assert "control_process_lost" in names
    assert d.events[-1]["event"] == "stopped"
    assert d.events[-1]["coils"] == "off"


def test_a_dead_loop_leaves_its_recording_written_and_no_socket(tmp_path: Path) -> None:
    d = Daemon(tmp_path, daemon_config(tmp_path, daemon={"start_enabled": True}))
    try:
        server = _peer_pid(d.socket)
        reply = d("record", seconds=30.0, name="orphan.csv")
        assert reply["ok"]
        time.sleep(0.5)
        d.popen.kill()  # SIGKILL: the loop cannot say anything
        d.popen.wait(30)
        deadline = time.monotonic() + 30
        while Path(f"/proc/{server}").exists():
            assert time.monotonic() < deadline, "the control process outlived the loop"
            time.sleep(0.05)
    finally:
        d.stop()
    assert not d.socket.exists()
    with Path(reply["path"]).open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) >= 3 * 100


# -- recordings: refused at once, never replacing, true time ----------------------------------
def test_record_requests_are_checked_before_anything_is_recorded(tmp_path: Path) -> None:
    (tmp_path / "a-file").write_text("not a directory")
    bad_dir = daemon_config(tmp_path, record={"directory": str(tmp_path / "a-file" / "records")})
    with running(tmp_path, bad_dir) as d:
        refused = d("record", seconds=1.0, name="x.csv")
        assert not refused["ok"]
        assert "cannot write in" in refused["error"]
        assert d.status()["recording"] is None  # nothing was recorded to be thrown away
        refused = d("record", seconds=1.0, name="nl.csv\n")
        assert not refused["ok"]
        assert "plain file name" in refused["error"]
    tmp2 = tmp_path / "second"
    tmp2.mkdir()
    with running(tmp2, daemon_config(tmp2)) as d:
        first = _record(d, 0.1, "same.csv")
        again = d("record", seconds=0.1, name="same.csv")
        assert not again["ok"]
        assert "exists already" in again["error"]
        assert len(first) == 3 * 50
        with (tmp2 / "records" / "same.csv").open() as fh:
            assert len(list(csv.DictReader(fh))) == len(first)  # the first one kept


# -- operator truth ---------------------------------------------------------------------------
def test_status_shows_no_phi_for_a_straight_finger(tmp_path: Path) -> None:
    pose_deg = [[0, 0], [0, 120], [20, 240]]
    config = daemon_config(tmp_path, hal={"sim": {"initial_pose_deg": pose_deg}})
    with running(tmp_path, config) as d:
        fingers = d.status()["fingers"]
        assert fingers[0]["phi_deg"] is None  # straight: phi is not defined
        assert fingers[0]["alpha_deg"] < 1.0
        assert fingers[0]["x_deg"] is not None
        assert fingers[2]["phi_deg"] is not None


def test_log_lines_carry_their_priority_for_journald(tmp_path: Path) -> None:
    """Under systemd every line starts with <N>, so `journalctl -p warning` shows faults;
    and with both processes writing at once (unbuffered, as the unit runs them) no line
    is ever split by the other's."""
    config = daemon_config(tmp_path)
    path = tmp_path / "gripperd.yaml"
    path.write_text(yaml.safe_dump(config))
    read_end, write_end = os.pipe()
    st = os.fstat(write_end)
    env = {**os.environ, "JOURNAL_STREAM": f"{st.st_dev}:{st.st_ino}", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [*GRIPPERD, "run", "--config", str(path), "--duration", "120"],  # ends on SIGTERM
        cwd=ROOT,
        stderr=write_end,
        env=env,
    )
    os.close(write_end)
    lines: list[str] = []

    def chatter() -> None:  # commands logged by the control process, states by the loop
        with contextlib.suppress(OSError, ConnectionError):
            c = Client(Path(config["control_socket"]["path"]))
            for _ in range(100):
                c("enable")
                c("disable")

    with os.fdopen(read_end) as fh:
        for line in fh:  # the loop runs once "started" is out
            lines.append(line.rstrip("\n"))
            if '"started"' in line:
                talker, _ = _in_thread(chatter)
                talker.join(30)
                proc.send_signal(signal.SIGUSR1)  # an e-stop: a fault at priority 3
            elif json.loads(line.partition(">")[2]).get("event") == "fault":
                proc.send_signal(signal.SIGTERM)  # however long the chatter took
        lines += fh.read().splitlines()
    assert proc.wait(30) == 0
    events: list[tuple[int, dict[str, Any]]] = []
    for line in lines:
        assert line.startswith("<"), line
        priority, _, rest = line[1:].partition(">")
        events.append((int(priority), json.loads(rest)))
    by_event = {e["event"]: (p, e) for p, e in events}
    assert by_event["fault"][0] == 3
    assert by_event["state"][0] == 6
    components = {e["component"] for _, e in events}
    assert {"gripperd.daemon", "gripperd.control_socket", "gripperd.run"} <= components


# -- defect 7: a sensor fault the readings alone cannot show ----------------------------------
def test_a_differential_lvdt_offset_latches_instead_of_moving_the_finger(tmp_path: Path) -> None:
    offset = {"kind": "lvdt_offset", "finger": 1, "start_s": 1.5, "duration_s": 60.0}
    offset["offset_m"] = [1e-3, -0.5e-3, -0.5e-3]
    config = daemon_config(tmp_path, hal={"sim": {"faults": [offset]}})
    with running(tmp_path, config) as d:
        assert d("enable")["ok"]
        assert d("jog", finger=1, alpha_deg=20.0, phi_deg=0.0)["ok"]
        s = d.wait_for(lambda s: s["state"] == "fault", timeout_s=20)
        assert s["fault"]["code"] == "measurement_jump"
        assert "finger 1" in s["fault"]["message"]
        rows = _record(d, 0.2, "after.csv")
        assert {r["coil"] for r in rows} == {"0"}


# -- review: ordering, floods, a hung control process -----------------------------------------
def _in_thread(fn: Any) -> tuple[threading.Thread, list[Any]]:
    out: list[Any] = []
    t = threading.Thread(target=lambda: out.append(fn()), daemon=True)
    t.start()
    return t, out


def test_a_reset_sent_before_an_estop_does_not_undo_it(tmp_path: Path) -> None:
    """A reset and an enable waiting in the pipe behind a frozen loop, then an e-stop: the
    e-stop wins, whatever order the loop reads them in."""
    with running(tmp_path, daemon_config(tmp_path)) as d:
        assert d("enable")["ok"]
        assert d("estop")["ok"]  # a fault to reset
        d.signal(signal.SIGSTOP)
        try:
            reset, r1 = _in_thread(lambda: Client(d.socket)("reset"))
            time.sleep(0.05)
            enable, r2 = _in_thread(lambda: Client(d.socket)("enable"))
            time.sleep(0.05)
            estop, r3 = _in_thread(lambda: Client(d.socket)("estop"))
            time.sleep(0.1)
        finally:
            d.signal(signal.SIGCONT)
        for t in (reset, enable, estop):
            t.join(10)
        s = d.status()
        assert s["state"] == "fault", (r1, r2, r3)
        assert r2
        assert not r2[0]["ok"]  # the enable did not get through


def test_a_command_that_timed_out_is_never_applied(tmp_path: Path) -> None:
    """The client is told "not applied" only if the loop will never apply it."""
    lenient = daemon_config(tmp_path, supervisor={"max_overruns": 500, "max_stall_s": 1.0})
    with running(tmp_path, lenient) as d:  # the freeze below must latch nothing
        assert d("enable")["ok"]
        before = d.status()["fingers"][2]
        d.signal(signal.SIGSTOP)
        try:
            reply = Client(d.socket)("jog", finger=2, alpha_deg=25.0, phi_deg=-90.0)
        finally:
            d.signal(signal.SIGCONT)
        assert not reply["ok"]
        assert "it was not applied" in reply["error"]
        time.sleep(0.3)  # the loop runs again, with the request still in its pipe
        s = d.status()
        assert s["state"] == "enabled", s["fault"]
        after = s["fingers"][2]
        assert after["target_alpha_deg"] == pytest.approx(before["target_alpha_deg"], abs=1e-6)


def _flood(path: str, stop_after_s: float) -> None:
    """A process of its own that connects and closes without pause."""
    deadline = time.monotonic() + stop_after_s
    while time.monotonic() < deadline:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        with contextlib.suppress(OSError):
            s.connect(path)
        s.close()


def test_an_estop_gets_through_a_connection_flood(tmp_path: Path) -> None:
    """A full table and another process connecting and closing without pause: each
    e-stop still gets its answer (the flood pushes out its own extra connections)."""
    config = daemon_config(tmp_path, control_socket={"max_clients": 2})
    with running(tmp_path, config) as d:
        idle = Client(d.socket)  # with the harness's own: the table is full
        flood = multiprocessing.get_context("fork").Process(
            target=_flood, args=(str(d.socket), 30.0), daemon=True
        )
        flood.start()
        try:
            answered = 0
            for _ in range(5):  # gripperctl's own client: it waits out a full backlog
                with contextlib.suppress(CtlError), ControlClient(str(d.socket), 30.0) as c:
                    answered += c.call({"cmd": "estop"})["ok"] is True
        finally:
            flood.kill()
            flood.join(10)
            idle.close()
        assert answered == 5
        assert d.popen.poll() is None  # and gripperd is still there


def test_a_hung_control_process_faults_the_loop(tmp_path: Path) -> None:
    d = Daemon(tmp_path, daemon_config(tmp_path, daemon={"start_enabled": True}))
    server = _peer_pid(d.socket)
    try:
        os.kill(server, signal.SIGSTOP)  # alive, but the socket's e-stop is lost
        assert d.popen.wait(30) == 1
    finally:
        with contextlib.suppress(ProcessLookupError):  # the loop kills it on the way out
            os.kill(server, signal.SIGCONT)
        d.stop()
    lost = [e for e in d.events if e.get("event") == "control_process_lost"]
    assert lost
    assert "has not run" in lost[0]["error"]


def test_signals_to_the_control_process_are_the_loops_to_act_on(tmp_path: Path) -> None:
    """`systemctl kill -s ALRM` reaches every process: the control process ignores it."""
    with running(tmp_path, daemon_config(tmp_path)) as d:
        server = _peer_pid(d.socket)
        for sig in (signal.SIGALRM, signal.SIGHUP, signal.SIGUSR1, signal.SIGINT, signal.SIGPWR):
            os.kill(server, sig)
        time.sleep(0.3)
        assert d.status()["state"] == "disabled"
        assert _peer_pid(d.socket) == server
