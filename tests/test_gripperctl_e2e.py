"""The real ``gripperctl`` entry point against a real ``gripperd run`` on the sim backend.

One daemon for the module (``daemon_config`` of tests/daemon_harness.py, the fingers
straight at start), its socket in a /tmp directory that user ``nobody`` can traverse.
Every test starts from ``disabled`` without a fault.

These tests check what gripperctl reports (targets, "settled" and its error, refusals,
exit codes), never the pose of a finger read at one instant: a held finger chatters over
a few degrees at the test daemon's 500 Hz, and control quality is the simulation tests'
business (tests/test_closed_loop.py, bench/).
"""

from __future__ import annotations

import csv
import grp
import itertools
import math
import os
import re
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from gripperd.display import PHI_MIN_ALPHA_DEG
from gripperd.protocol.record_format import RECORD_COLUMNS
from tests.daemon_harness import AT_REST, Daemon, daemon_config, running
from tests.test_gripperctl_support import gripperctl_argv, gripperctl_as_nobody

pytestmark = pytest.mark.process

CMD_TIMEOUT_S = 60
SETTLED_TOLERANCE_DEG = 0.5
"""``daemon.settled_tolerance_deg`` of the test daemon (the default)."""
SETTLED = re.compile(
    r"finger (\d): settled at alpha (-?[\d.]+) phi (-?[\d.]+|-) deg(?: \(x \S+ y \S+\))? "
    r"\(error ([\d.]+) deg\)"
)

FINGER_KEYS = {
    "finger",
    "alpha_deg",
    "phi_deg",
    "ref_alpha_deg",
    "ref_phi_deg",
    "target_alpha_deg",
    "target_phi_deg",
    "x_deg",
    "y_deg",
    "target_x_deg",
    "target_y_deg",
    "error_deg",
    "coil",
    "settled",
}
LOOP_KEYS = {
    "rate_hz",
    "ticks",
    "overruns",
    "skipped",
    "lateness_p50_us",
    "lateness_p99_us",
    "lateness_max_us",
    "compute_p50_us",
    "compute_p99_us",
    "compute_max_us",
}


@pytest.fixture(scope="module")
def daemon() -> Iterator[Daemon]:
    tmp = Path(tempfile.mkdtemp(prefix="gctl-e2e-", dir="/tmp"))
    tmp.chmod(0o755)  # nobody may reach the socket file (and be refused by its mode)
    # One connection of the tests' own for the whole module: never idle long enough to go.
    config = daemon_config(tmp, hal=AT_REST, control_socket={"idle_timeout_s": 3600})
    try:
        with running(tmp, config) as d:
            yield d
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@pytest.fixture
def gd(daemon: Daemon) -> Daemon:
    """The daemon, brought to ``disabled`` with no fault (through the test's own socket)."""
    deadline = time.monotonic() + 20
    while daemon("reset")["ok"] is not True:
        assert time.monotonic() < deadline, daemon.status()
        time.sleep(0.2)
    assert daemon("disable") == {"ok": True, "state": "disabled"}
    return daemon


def ctl(
    d: Daemon, *argv: str, timeout_s: float = CMD_TIMEOUT_S
) -> subprocess.CompletedProcess[str]:
    """``gripperctl --socket SOCK ARGV...`` as a process."""
    return subprocess.run(
        [*gripperctl_argv(), "--socket", str(d.socket), *argv],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=False,
    )


def ok(d: Daemon, *argv: str) -> str:
    proc = ctl(d, *argv)
    assert proc.returncode == 0, (proc.stdout, proc.stderr)
    assert proc.stderr == ""
    return proc.stdout


def refused(d: Daemon, *argv: str, code: int = 1) -> str:
    proc = ctl(d, *argv)
    assert proc.returncode == code, (proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    assert "gripperctl" in proc.stderr.splitlines()[-1]  # ours, or argparse's (code 2)
    return proc.stderr


def finger(d: Daemon, i: int) -> dict[str, Any]:
    f: dict[str, Any] = d.status()["fingers"][i]
    return f


# ----------------------------------------------------------------------------- status


def test_status_matches_the_protocol(gd: Daemon) -> None:
    import json  # noqa: PLC0415

    reply = json.loads(ok(gd, "status", "--json"))
    assert reply["ok"] is True
    assert reply["state"] == "disabled"
    assert reply["backend"] == "sim"
    assert isinstance(reply["uptime_s"], (int, float))
    assert reply["fault"] is None
    assert [f["finger"] for f in reply["fingers"]] == [0, 1, 2]
    for f in reply["fingers"]:
        assert set(f) >= FINGER_KEYS, FINGER_KEYS - set(f)
        assert isinstance(f["settled"], bool)
        assert f["coil"] in (0, 1, 2, 3)
        # One reply's fields agree with each other (phi is null where undefined).
        assert math.hypot(f["x_deg"], f["y_deg"]) == pytest.approx(f["alpha_deg"], abs=0.02)
        if f["phi_deg"] is not None:
            assert f["x_deg"] == pytest.approx(
                f["alpha_deg"] * math.cos(math.radians(f["phi_deg"])), abs=0.02
            )
        else:
            assert f["alpha_deg"] < PHI_MIN_ALPHA_DEG
    assert set(reply["loop"]) >= LOOP_KEYS
    assert reply["loop"]["rate_hz"] == 500.0
    for key in ("ticks", "overruns", "skipped"):  # "integers where the field says so"
        assert isinstance(reply["loop"][key], int), (key, reply["loop"][key])
    assert "recording" in reply
    table = ok(gd, "status")
    assert "state      disabled (backend sim" in table
    assert "fault      none" in table
    assert "loop       500 Hz" in table


def test_status_watch(gd: Daemon) -> None:
    out = ok(gd, "status", "--watch", "--interval", "0.1", "--count", "3")
    assert out.count("state      disabled") == 3
    # Without --count, --watch runs until Ctrl-C, which ends it normally, even when its
    # parent ignored SIGINT (a shell script's background job, as a CI runner may start us).
    proc = subprocess.Popen(
        [*gripperctl_argv(), "--socket", str(gd.socket), "status", "--watch", "--interval", "0.1"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),  # noqa: PLW1509
    )
    try:
        assert proc.stdout is not None
        seen = 0
        while seen < 2:  # two whole updates printed
            line = proc.stdout.readline()
            assert line, proc.stderr.read() if proc.stderr else ""
            seen += line.startswith("state ")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=CMD_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err


# ----------------------------------------------------------------------------- states


def test_enable_disable_estop_reset(gd: Daemon) -> None:
    assert ok(gd, "enable") == "state enabled\n"
    assert gd.status()["state"] == "enabled"
    assert ok(gd, "disable") == "state disabled\n"
    assert gd.status()["state"] == "disabled"
    assert "e-stop latched: state fault" in ok(gd, "estop")
    status = gd.status()
    assert status["state"] == "fault"
    assert status["fault"]["code"] == "estop"
    assert "fault      estop: " in ok(gd, "status")
    # In fault: enable and jog are refused, and the message says which fault.
    err = refused(gd, "enable")
    assert "gripperd refused enable: in fault (estop" in err
    assert "reset" in err
    assert "in fault (estop" in refused(gd, "jog", "0", "--dx", "1", "--dy", "0")
    assert "disable does not clear a fault" in ok(gd, "disable")
    assert "state disabled" in ok(gd, "reset")
    assert gd.status()["state"] == "disabled"
    assert gd.status()["fault"] is None
    assert ok(gd, "enable") == "state enabled\n"


# ----------------------------------------------------------------------------- jog


def settled_report(out: str, finger: int) -> float:
    """The error [deg] ``jog --wait`` reported when it saw ``finger`` settled, as printed:
    rounded to 0.01 deg, so an error just under the tolerance prints as the tolerance."""
    m = SETTLED.search(out)
    assert m is not None, out
    assert int(m.group(1)) == finger
    return float(m.group(4))


def test_jog_absolute_with_wait_settles(gd: Daemon) -> None:
    """What the CLI reported: the target it was given, settled, and the error then (within
    the daemon's tolerance, which is what "settled" means); the daemon keeps the target."""
    ok(gd, "enable")
    out = ok(gd, "jog", "1", "--alpha", "20", "--phi", "60", "--wait", "--timeout", "30")
    assert "finger 1: target alpha 20.00 phi 60.0 deg" in out
    assert settled_report(out, 1) <= SETTLED_TOLERANCE_DEG
    f = finger(gd, 1)
    assert (f["target_alpha_deg"], f["target_phi_deg"]) == pytest.approx((20.0, 60.0), abs=0.01)


def test_jog_relative_adds_up_in_the_tilt_plane(gd: Daemon) -> None:
    """Relative jogs add up on the target (not on the chattering pose), through the centre
    as a straight line; --wait then reports the finger settled there."""
    ok(gd, "enable")
    ok(gd, "jog", "0", "--alpha", "10", "--phi", "180")  # x = -10, y = 0
    for _ in range(4):  # through the centre along x: -10 -> +10 in four steps of 5
        ok(gd, "jog", "0", "--dx", "5", "--dy", "0")
    f = finger(gd, 0)
    assert (f["target_x_deg"], f["target_y_deg"]) == pytest.approx((10.0, 0.0), abs=0.02)
    assert f["target_alpha_deg"] == pytest.approx(10.0, abs=0.02)
    out = ok(gd, "jog", "0", "--dx", "0", "--dy", "-3", "--wait", "--timeout", "30")
    assert "finger 0: target alpha 10.44 phi -16.7 deg" in out  # (10, -3)
    assert settled_report(out, 0) <= SETTLED_TOLERANCE_DEG
    f = finger(gd, 0)
    assert (f["target_x_deg"], f["target_y_deg"]) == pytest.approx((10.0, -3.0), abs=0.02)


def test_jog_wait_times_out(tmp_path: Path) -> None:
    """A daemon whose reference moves at 0.1 deg/s: a 10 deg jog cannot settle within the
    0.5 s wait, however late gripperctl's polls come (exit 5); the jog stands."""
    d = Path(tempfile.mkdtemp(prefix="gctl-slow-", dir="/tmp"))
    config = daemon_config(d, reference={"max_speed_rad_s": 0.002})
    try:
        with running(d, config) as slow:
            ok(slow, "enable")
            start = finger(slow, 2)
            proc = ctl(slow, "jog", "2", "--dx", "10", "--dy", "0", "--wait", "--timeout", "0.5")
            assert proc.returncode == 5, (proc.stdout, proc.stderr)
            assert "finger 2 did not settle within 0.5 s: error " in proc.stderr
            assert "Traceback" not in proc.stderr
            f = finger(slow, 2)
            assert f["target_x_deg"] == pytest.approx(start["target_x_deg"] + 10.0, abs=0.02)
            assert f["settled"] is False  # 10 deg at 0.1 deg/s: the reference is on its way
    finally:
        shutil.rmtree(d, ignore_errors=True)


def test_jog_errors(gd: Daemon) -> None:
    err = refused(gd, "jog", "0", "--dx", "1", "--dy", "0")
    assert "gripperd refused jog: gripper is disabled: enable it first" in err
    ok(gd, "enable")
    err = refused(gd, "jog", "0", "--alpha", "45", "--phi", "0")
    assert "gripperd refused jog:" in err
    assert "envelope" in err
    ok(gd, "jog", "1", "--alpha", "25", "--phi", "0")
    assert "envelope" in refused(gd, "jog", "1", "--dx", "10", "--dy", "0")
    # A finger out of range is caught at the command line (exit 2, nothing sent) ...
    err = refused(gd, "jog", "3", "--alpha", "10", "--phi", "0", code=2)
    assert "finger 3 is out of range: the gripper has fingers 0, 1 or 2" in err
    # ... and gripperd refuses it too, for any other client.
    reply = gd("jog", finger=3, alpha_deg=10.0, phi_deg=0.0)
    assert reply["ok"] is False
    assert "finger" in reply["error"]
    assert "--alpha and --phi go together" in refused(gd, "jog", "1", "--alpha", "3", code=2)


# ----------------------------------------------------------------------------- reaching it


def test_not_running_and_stale_socket(tmp_path: Path) -> None:
    d = Path(tempfile.mkdtemp(prefix="gctl-k-", dir="/tmp"))
    try:
        with running(d, daemon_config(d)) as daemon:
            assert ok(daemon, "status").startswith("state      disabled")
            # SIGKILL both processes, the one serving the socket first (killed alone, the loop's
            # control process would remove the socket): the file stays behind, nobody listens.
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            probe.connect(str(daemon.socket))
            server, _, _ = struct.unpack(
                "3i", probe.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, 12)
            )
            probe.close()
            os.kill(server, signal.SIGKILL)
            daemon.popen.kill()
            daemon.popen.wait(timeout=30)
            assert daemon.socket.exists()
            err = refused(daemon, "status", code=3)
            assert f"gripperd is not running: nothing listens on {daemon.socket}" in err
            assert "systemctl start gripperd" in err
            daemon.socket.unlink()
            err = refused(daemon, "enable", code=3)
            assert f"no control socket at {daemon.socket}" in err
            assert "gripperd run --config FILE" in err
    finally:
        shutil.rmtree(d, ignore_errors=True)


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to run gripperctl as nobody")
def test_permission_denied_as_nobody(gd: Daemon) -> None:
    group = grp.getgrgid(gd.socket.stat().st_gid).gr_name
    code, err = gripperctl_as_nobody(["--socket", str(gd.socket), "status"])
    assert code == 4, err
    assert f"permission denied on the control socket {gd.socket}" in err
    assert f"sudo usermod -aG {group} $USER" in err
    assert "log in again" in err


def test_socket_from_the_daemons_configuration(gd: Daemon) -> None:
    proc = subprocess.run(
        [*gripperctl_argv(), "--config", str(gd.config_path), "status"],
        capture_output=True,
        text=True,
        timeout=CMD_TIMEOUT_S,
        check=False,
        env={k: v for k, v in os.environ.items() if k != "GRIPPERD_SOCKET"},
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("state      disabled")
    proc = subprocess.run(
        [*gripperctl_argv(), "status"],
        capture_output=True,
        text=True,
        timeout=CMD_TIMEOUT_S,
        check=False,
        env={**os.environ, "GRIPPERD_SOCKET": str(gd.socket)},
    )
    assert proc.returncode == 0, proc.stderr


# ----------------------------------------------------------------------------- record, plot


def test_record_then_plot_shows_the_step(gd: Daemon, tmp_path: Path) -> None:
    import matplotlib.image  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    ok(gd, "enable")
    ok(gd, "jog", "1", "--alpha", "10", "--phi", "0", "--wait", "--timeout", "30")
    dest = tmp_path / "step.csv"
    rec = subprocess.Popen(
        [
            *gripperctl_argv(),
            "--socket",
            str(gd.socket),
            "record",
            "--seconds",
            "2",
            "--name",
            "e2e-step.csv",
            str(dest),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 20
        while not (gd.status()["recording"] or {}).get("active"):
            assert rec.poll() is None, rec.communicate()
            assert time.monotonic() < deadline
            time.sleep(0.05)
        # Straight through the socket: a gripperctl process may take a second to start
        # on a loaded machine, and the step must happen early in the recording.
        assert gd("jog", finger=1, alpha_deg=20, phi_deg=60)["ok"]
        out, err = rec.communicate(timeout=CMD_TIMEOUT_S)
    finally:
        if rec.poll() is None:
            rec.kill()
    assert rec.returncode == 0, (out, err)
    assert f"saved {dest}" in out
    daemon_copy = gd.tmp / "records" / "e2e-step.csv"
    assert dest.read_bytes() == daemon_copy.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step.csv"]
    with dest.open() as fh:
        rows = list(csv.DictReader(fh))
    # The recording format of record_format.py (this fails until the daemon's recorder
    # writes it: the lead's side of issue 10).
    assert list(rows[0]) == list(RECORD_COLUMNS)
    assert {float(r["finger"]) for r in rows} == {0, 1, 2}
    f1 = [r for r in rows if float(r["finger"]) == 1]
    assert float(f1[0]["alpha_target_deg"]) == pytest.approx(10.0, abs=0.01)
    assert float(f1[-1]["alpha_target_deg"]) == pytest.approx(20.0, abs=0.01)  # the step
    t = [float(r["t_s"]) for r in f1]
    assert t[0] == 0.0
    assert all(b > a for a, b in itertools.pairwise(t))  # a time axis
    # The measured column is the finger's pose, which followed the step: a mean over the
    # last 0.4 s (some 40 chatter periods), with room for any control quality.
    tail = [float(r["alpha_deg"]) for r in f1[-200:]]
    assert sum(tail) / len(tail) > 15.0
    assert {float(r["state"]) for r in rows} == {1}
    png = tmp_path / "step.png"
    assert "wrote" in ok(gd, "plot", str(dest), "-o", str(png))
    image = np.asarray(matplotlib.image.imread(str(png)))
    assert image.shape[0] > 400
    assert image.shape[1] > 1000
    rgb = image[..., :3]
    assert float(rgb.std()) > 0.05
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50


def test_recording_is_reported_finished_only_once_its_file_exists(gd: Daemon) -> None:
    """The protocol: ``active: false`` with the row count "once its file is written".

    gripperctl copies the file as soon as it sees that, so a status that says so before
    the rename would make ``gripperctl record`` fail now and then; here it is checked at
    every 5 ms until the file is there.
    """
    reply = gd("record", seconds=0.5, name="e2e-order.csv")
    assert reply["ok"] is True, reply
    path = reply["path"]
    deadline = time.monotonic() + 30
    while True:
        recording = gd.status()["recording"]
        assert recording["path"] == path
        if recording["active"] is False:
            assert os.path.exists(path), f"status says written, the file is not: {recording}"
            assert recording["rows"] > 0
            assert recording["error"] is None
            break
        assert time.monotonic() < deadline
        time.sleep(0.005)


def test_record_refusals(gd: Daemon, tmp_path: Path) -> None:
    err = refused(gd, "record", "--seconds", "100000", str(tmp_path / "r.csv"))
    assert "gripperd refused record:" in err
    err = refused(gd, "record", "--seconds", "1", "--name", "../up.csv", str(tmp_path / "r.csv"))
    assert "gripperd refused record:" in err
    err = refused(gd, "record", "--seconds", "1", str(tmp_path / "none" / "r.csv"), code=2)
    assert "does not exist" in err
    assert list(tmp_path.iterdir()) == []
