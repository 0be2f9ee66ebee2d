"""End to end: a real ``gripperd run`` on ``sim``, driven through its control socket.

Each state transition, each fault cause (trip, coils off, latch, refused reset while the
cause holds, reset once it is gone), SIGTERM, bad requests, a client that never reads,
many clients, and the socket's permissions.  Coils are checked in what the daemon
recorded per tick (the ``record`` command), not only in its status.
"""

from __future__ import annotations

import csv
import datetime
import grp
import itertools
import json
import math
import os
import pwd
import signal
import socket
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from hal.model.lvdt import bellows_from_tilt_exact
from hal.model.params import FingerParams
from tests.daemon_harness import Client, Daemon, daemon_config, run_as, running

pytestmark = [pytest.mark.process, pytest.mark.timeout(120)]


def _coils(status: dict[str, Any]) -> list[int]:
    return [f["coil"] for f in status["fingers"]]


def _record(daemon: Daemon, seconds: float, name: str) -> list[dict[str, str]]:
    """Record ``seconds`` of ticks through the socket; the CSV's rows once written."""
    reply = daemon("record", seconds=seconds, name=name)
    assert reply["ok"], reply
    path = Path(reply["path"])
    daemon.wait_for(
        lambda s: (
            s["recording"] is not None
            and not s["recording"]["active"]
            and s["recording"]["path"] == str(path)
        ),
        timeout_s=seconds + 20,
    )
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_states_from_start_to_shutdown(tmp_path: Path) -> None:
    with running(tmp_path, daemon_config(tmp_path)) as d:
        s = d.status()
        assert s["state"] == "disabled"  # starts disabled: coils off, positions read
        assert s["fault"] is None
        assert _coils(s) == [0, 0, 0]
        # Disabled: no jog, and what the loop writes has no coil at all.
        refused = d("jog", finger=0, alpha_deg=20.0, phi_deg=60.0)
        assert not refused["ok"]
        assert "disabled" in refused["error"]
        rows = _record(d, 0.2, "disabled.csv")
        assert len(rows) == 3 * 100  # 0.2 s at 500 Hz, three fingers
        assert {r["coil"] for r in rows} == {"0"}
        assert {r["state"] for r in rows} == {"0"}

        assert d("enable") == {"ok": True, "state": "enabled"}
        assert d.status()["state"] == "enabled"
        # Enabling holds the measured pose: the target is where the finger is.
        f0 = d.status()["fingers"][0]
        assert f0["error_deg"] < 1.0
        jog = d("jog", finger=0, alpha_deg=20.0, phi_deg=60.0)
        assert jog["ok"]
        assert jog["target_alpha_deg"] == pytest.approx(20.0)
        assert jog["target_phi_deg"] == pytest.approx(60.0)
        s = d.wait_for(lambda s: s["fingers"][0]["settled"], timeout_s=20)
        f0 = s["fingers"][0]
        assert f0["alpha_deg"] == pytest.approx(20.0, abs=1.0)
        assert f0["phi_deg"] == pytest.approx(60.0, abs=3.0)
        rows = _record(d, 0.2, "enabled.csv")
        assert any(r["coil"] != "0" for r in rows if r["finger"] == "0")  # holding it
        assert {r["state"] for r in rows} == {"1"}

        assert d("disable") == {"ok": True, "state": "disabled"}
        rows = _record(d, 0.2, "disabled-again.csv")
        assert {r["coil"] for r in rows} == {"0"}

        assert d("estop") == {"ok": True, "state": "fault"}
        s = d.status()
        assert s["state"] == "fault"
        assert s["fault"]["code"] == "estop"
        # The e-stop holds, but the reset itself releases it: a reset would not be refused.
        assert s["fault"]["causes"] == ["estop"]
        assert s["fault"]["cause_active"] is False
        refused = d("enable")
        assert not refused["ok"]
        assert "estop" in refused["error"]
        assert d("reset") == {"ok": True, "state": "disabled"}  # always back to disabled
        assert d("enable")["state"] == "enabled"
        assert d.stop() == 0
    names = d.event_names()
    states = [e["state"] for e in d.events if e.get("event") == "state"]
    assert states == ["disabled", "enabled", "disabled", "fault", "disabled", "enabled", "shutdown"]
    assert names[-1] == "stopped"
    assert d.events[-1]["coils"] == "off"
    commands = [e["cmd"] for e in d.events if e.get("event") == "command"]
    assert commands == [
        *("record", "enable", "jog", "record", "disable", "record"),
        *("estop", "reset", "enable"),
    ]
    refused_events = [e for e in d.events if e.get("event") == "command_refused"]
    assert [e["cmd"] for e in refused_events] == ["jog", "enable"]


def test_start_enabled_from_the_configuration(tmp_path: Path) -> None:
    config = daemon_config(tmp_path, daemon={"start_enabled": True})
    with running(tmp_path, config) as d:
        assert d.status()["state"] == "enabled"
        assert d("jog", finger=2, dx_deg=2.0, dy_deg=0.0)["ok"]


def test_sigterm_leaves_coils_off_and_exits_cleanly(tmp_path: Path) -> None:
    with running(tmp_path, daemon_config(tmp_path, daemon={"start_enabled": True})) as d:
        assert d("jog", finger=1, alpha_deg=25.0, phi_deg=0.0)["ok"]
        d.wait_for(lambda s: any(_coils(s)))  # coils are firing
        assert d.stop() == 0
    stopped = d.events[-1]
    assert stopped["event"] == "stopped"
    assert stopped["coils"] == "off"
    assert "Traceback" not in d.log_text()
    assert not d.socket.exists()  # the socket file is removed


# -- every fault cause ---------------------------------------------------------------------
# (name, sections of the configuration, expected fault code, cause held for a while)


def _lvdt_of_tilt(alpha_deg: float) -> list[float]:
    """The LVDT readings [m] of a finger at ``alpha_deg``, phi 0 (40 deg: 14.6/-7.2/-7.2 mm)."""
    finger = FingerParams()
    z = bellows_from_tilt_exact(
        finger.lever_arm_m, finger.joint_offset_m, math.sin(math.radians(alpha_deg)), 0.0
    )
    return [zi * finger.area_ratio for zi in z]


# A relaxed finger (alpha ~ 0) reads as if at 40 deg: beyond the 30 + 5 deg envelope.
_ENVELOPE_OFFSET = _lvdt_of_tilt(40.0)


def _fault(kind: str, **fault: Any) -> dict[str, Any]:
    """Configuration sections scheduling one simulated fault from 1 s for 4 s: long enough
    that its cause still holds when the test asks for a reset after the checks between
    (a recording, a few requests), on a loaded machine too; 2 s was not, once."""
    entry = {"kind": kind, "start_s": 1.0, "duration_s": 4.0, **fault}
    return {"hal": {"sim": {"faults": [entry]}}}


_CAUSES: list[tuple[str, dict[str, Any], str, bool]] = [
    ("stale", _fault("stale"), "measurement_stale", True),
    ("nan", _fault("nan", finger=1), "measurement_invalid", True),
    ("range", _fault("lvdt_offset", finger=2, offset_m=[0.03, -0.015, -0.015]),
     "measurement_range", True),
    ("inconsistent", _fault("lvdt_offset", offset_m=[0.003, 0.003, 0.003]),
     "measurement_inconsistent", True),
    ("envelope", _fault("lvdt_offset", offset_m=_ENVELOPE_OFFSET), "envelope", True),
    ("bus_off", _fault("hal_fault", code="bus_off"), "hal", True),
    ("heartbeat", _fault("hal_fault", code="heartbeat_timeout"), "hal", True),
    ("node_fault", _fault("hal_fault", code="node_leak"), "hal", True),
    ("can_estop", _fault("hal_fault", code="estop"), "estop", True),
    ("coil_duty", {"supervisor": {"max_coil_on_s": 0.004}}, "coil_duty", False),
]  # fmt: skip


@pytest.mark.parametrize(
    ("sections", "code", "held"), [c[1:] for c in _CAUSES], ids=[c[0] for c in _CAUSES]
)
def test_each_fault_trips_keeps_coils_off_latches_and_resets(
    tmp_path: Path, sections: dict[str, Any], code: str, held: bool
) -> None:
    with running(tmp_path, daemon_config(tmp_path, **sections)) as d:
        assert d("enable")["ok"]
        jog = d("jog", finger=0, alpha_deg=25.0, phi_deg=90.0)  # coils firing
        # A 4 ms duty limit may trip while the finger is merely held, before the jog.
        assert jog["ok"] or (code == "coil_duty" and "coil_duty" in jog["error"]), jog
        s = d.wait_for(lambda s: s["state"] == "fault", timeout_s=20)
        assert s["fault"]["code"] == code, s["fault"]
        if code == "hal":
            assert s["fault"]["message"].startswith(sections["hal"]["sim"]["faults"][0]["code"])
        # Latched, coils off in every tick the loop writes.
        rows = _record(d, 0.2, "fault.csv")
        assert {r["coil"] for r in rows} == {"0"}
        assert d.status()["state"] == "fault"
        refused = d("enable")
        assert not refused["ok"]
        assert code in refused["error"]
        assert not d("jog", finger=0, alpha_deg=5.0, phi_deg=0.0)["ok"]
        if held:
            fault = d.status()["fault"]
            assert fault["causes"]
            # cause_active: a cause the reset itself does not release (an e-stop's it does).
            assert fault["cause_active"] is (code != "estop")
            refused = d("reset")
            assert not refused["ok"]
            assert "cause is still present" in refused["error"]
            assert refused["state"] == "fault"
        d.wait_for(lambda s: not s["fault"]["causes"], timeout_s=20)
        assert d.status()["state"] == "fault"  # the cause has gone, the latch has not
        assert d("reset") == {"ok": True, "state": "disabled"}
        assert d.status()["fault"] is None
        assert d("enable") == {"ok": True, "state": "enabled"}
    names = d.event_names()
    before_reset = d.events[: names.index("fault_reset")]
    faults = [e for e in before_reset if e.get("event") == "fault"]
    assert len(faults) == 1  # one event per latched fault, never one per tick
    assert faults[0]["code"] == code


def test_status_shows_the_scheduled_fault_while_it_is_active(tmp_path: Path) -> None:
    fault = {"kind": "nan", "finger": 1, "start_s": 3.0, "duration_s": 1.0}
    with running(tmp_path, daemon_config(tmp_path, hal={"sim": {"faults": [fault]}})) as d:
        before = d.wait_for(lambda s: bool(s["diagnostics"]))["diagnostics"]  # the first report
        assert before["time_s"] < 3.0, "the fault is due at 3 s: started too late to see"
        assert (before["faults_scheduled"], before["faults_active"]) == (1, 0)
        active = d.wait_for(lambda s: s["diagnostics"]["faults_active"] == 1)["diagnostics"]
        assert active["active_faults"] == "faults[0] nan finger 1"
        assert 3.0 <= active["time_s"] < 4.0
        assert d.status()["fault"]["code"] == "measurement_invalid"
        after = d.wait_for(lambda s: s["diagnostics"]["faults_active"] == 0)["diagnostics"]
        assert after["time_s"] >= 4.0
        assert after["active_faults"] == ""


def test_overruns_beyond_the_budget_trip(tmp_path: Path) -> None:
    # 0.2 s window: the cause is gone once 0.2 s pass without a missed deadline, which a
    # loaded machine still gives now and then (a 1 s window might never come).
    budget = {"max_overruns": 30, "overrun_window_s": 0.2, "max_stall_s": 1.0}
    with running(tmp_path, daemon_config(tmp_path, supervisor=budget)) as d:
        assert d("enable")["ok"]
        for _ in range(3):  # three stalls of the whole process, each misses ~25 deadlines
            d.signal(signal.SIGSTOP)
            time.sleep(0.05)
            d.signal(signal.SIGCONT)
            time.sleep(0.05)
        s = d.wait_for(lambda s: s["state"] == "fault", timeout_s=10)
        assert s["fault"]["code"] == "overrun"
        assert s["loop"]["overruns"] >= 2
        d.wait_for(lambda s: not s["fault"]["cause_active"], timeout_s=30)
        assert d("reset")["state"] == "disabled"
    # An event, at most one a second, however many overruns (a loaded machine adds some).
    overruns = [e["timestamp"] for e in d.events if e.get("event") == "overruns"]
    assert overruns
    times = [datetime.datetime.fromisoformat(t.replace("Z", "+00:00")) for t in overruns]
    assert all((b - a).total_seconds() > 0.9 for a, b in itertools.pairwise(times))


# -- requests --------------------------------------------------------------------------------
def test_bad_requests_get_errors_and_change_nothing(tmp_path: Path) -> None:
    with running(tmp_path, daemon_config(tmp_path)) as d:
        assert d("enable")["ok"]
        before = d.status()
        c = d.client
        bad: list[bytes] = [
            b"not json",
            b"[1, 2]",
            b'{"no": "cmd"}',
            b'{"cmd": "launch"}',
            b'{"cmd": "jog", "finger": 0}',
            b'{"cmd": "jog", "finger": "0", "alpha_deg": 1, "phi_deg": 1}',
            b'{"cmd": "jog", "finger": 0, "alpha_deg": 1, "dx_deg": 1}',
            b'{"cmd": "jog", "finger": 3, "alpha_deg": 1, "phi_deg": 1}',
            b'{"cmd": "jog", "finger": 0, "alpha_deg": 45, "phi_deg": 1}',
            b'{"cmd": "jog", "finger": 0, "alpha_deg": NaN, "phi_deg": 1}',
            b'{"cmd": "enable", "force": true}',
            b'{"cmd": "record", "seconds": -1}',
            b'{"cmd": "record", "seconds": 1, "name": "../../etc/passwd"}',
            b'{"cmd": "record", "seconds": 1000000}',
            b"\xff\xfe",
        ]
        for line in bad:
            reply = c.raw(line)
            assert reply["ok"] is False, line
            assert reply["error"], line
        after = d.status()
        assert after["state"] == "enabled"
        for f0, f1 in zip(before["fingers"], after["fingers"], strict=True):
            assert f1["target_alpha_deg"] == pytest.approx(f0["target_alpha_deg"], abs=1e-9)
        assert after["recording"] is None
        # An oversized request: an error, then the daemon closes that connection.
        big = Client(d.socket)
        reply = big.raw(b'{"cmd": "status", "x": "' + b"a" * 10000 + b'"}')
        assert not reply["ok"]
        assert "longer than" in reply["error"]
        big.close()
        assert d.status()["state"] == "enabled"


def test_a_client_that_never_reads_delays_nothing(tmp_path: Path) -> None:
    with running(tmp_path, daemon_config(tmp_path)) as d:
        stuck = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        stuck.connect(str(d.socket))
        stuck.setblocking(False)
        request = json.dumps({"cmd": "status"}).encode() + b"\n"
        sent = 0

        def flood() -> None:  # requests, never a read, until the daemon drops it
            nonlocal sent
            t_end = time.monotonic() + 2.0
            while time.monotonic() < t_end:
                try:
                    stuck.send(request * 50)
                    sent += 50
                except BlockingIOError:
                    time.sleep(0.005)
                except OSError:
                    return

        ticks0 = d.status()["loop"]["ticks"]
        t0 = time.monotonic()
        flooder = threading.Thread(target=flood)
        flooder.start()
        answered = 0
        while time.monotonic() - t0 < 2.0:  # everyone else is answered meanwhile
            assert d.status()["ok"]
            answered += 1
        flooder.join()
        ticks = d.status()["loop"]["ticks"] - ticks0
        elapsed = time.monotonic() - t0
        assert ticks >= 0.7 * elapsed * 500  # the loop went on ticking
        assert answered > 10
        assert sent > 100
        stuck.close()
        dropped = [e for e in d.events if e.get("event") == "control_socket_client_dropped"]
        assert dropped


def test_many_clients_at_once(tmp_path: Path) -> None:
    with running(tmp_path, daemon_config(tmp_path)) as d:
        errors: list[str] = []

        def client_thread() -> None:
            try:
                c = Client(d.socket)
                for _ in range(20):
                    if c("status")["state"] != "disabled":
                        errors.append("bad state")
                c.close()
            except Exception as exc:
                errors.append(repr(exc))

        threads = [threading.Thread(target=client_thread) for _ in range(10)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
        assert errors == []


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run a client as another user")
def test_socket_permissions_refuse_a_user_outside_the_group(tmp_path: Path) -> None:
    nobody = pwd.getpwnam("nobody")
    group = grp.getgrnam("daemon")  # an existing group that `nobody` is not in
    assert nobody.pw_name not in group.gr_mem
    # A directory nobody can traverse to (pytest's tmp_path is under a 0700 directory).
    reachable = Path(tempfile.mkdtemp(prefix="gripperd-perm-", dir="/tmp"))
    reachable.chmod(0o755)
    config = daemon_config(tmp_path, control_socket={"group": "daemon", "mode": 0o660})
    config["control_socket"]["path"] = str(reachable / "ctl.sock")
    with running(tmp_path, config) as d:
        st = os.stat(d.socket)
        assert st.st_gid == group.gr_gid
        assert st.st_mode & 0o777 == 0o660

        def connect() -> int:
            try:
                Client(d.socket)("status")
            except PermissionError:
                return 13
            except Exception:
                return 1
            return 0

        outside = run_as(nobody.pw_uid, nobody.pw_gid, [], connect)
        inside = run_as(nobody.pw_uid, nobody.pw_gid, [group.gr_gid], connect)
        assert outside == 13  # EACCES
        assert inside == 0
        assert d.status()["state"] == "disabled"
    reachable.rmdir()
