"""The real entry points, end to end: gripperd simulate, gripperd run, make run."""

from __future__ import annotations

import itertools
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.daemon_harness import GRIPPERD, ROOT, merge_sections, run_gripperd

pytestmark = pytest.mark.process


def private_sim_config(tmp: Path, **sections: dict[str, object]) -> Path:
    """config/sim.yaml with its socket and recordings in ``tmp`` (and ``sections``
    merged in): the shipped socket path is one per machine, and another run of the suite
    may be using it right now."""
    data = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    data["control_socket"] = {"path": str(tmp / "ctl.sock"), "group": None, "mode": 0o600}
    data["record"] = {"directory": str(tmp / "records")}
    path = tmp / "sim.yaml"
    path.write_text(yaml.safe_dump(merge_sections(data, sections)))
    return path


def test_simulate_writes_trace_summary_and_plot(tmp_path: Path) -> None:
    out = tmp_path / "step"
    r = run_gripperd(
        "simulate",
        "--config",
        "config/sim.yaml",
        "--scenario",
        "config/scenarios/step.yaml",
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    header = (out / "trace.csv").read_text().splitlines()[0].split(",")
    for col in ("t_s", "finger", "alpha_deg", "phi_deg", "alpha_ref_deg", "phi_ref_deg", "coil"):
        assert col in header
    data = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    assert set(np.unique(data["finger"])) == {0.0, 1.0, 2.0}
    assert set(np.unique(data["coil"])) <= {0.0, 1.0, 2.0, 3.0}
    # the final pose is the step's target
    last = data[data["t_s"] == data["t_s"].max()]
    assert np.allclose(last["alpha_deg"], 20.0, atol=1.0)
    assert np.allclose(last["phi_deg"], 60.0, atol=3.0)
    summary = json.loads((out / "summary.json").read_text())
    for f in ("0", "1", "2"):
        fs = summary["fingers"][f]
        assert set(fs) >= {"settling_time_s", "rms_error_deg", "max_error_deg", "switching_rate_hz"}
        assert fs["settling_time_s"] < 0.15
    png = (out / "plot.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(png) > 20_000
    # What each time figure is (issue 10: "in 0.14 s" was the loop of a 6.9 s command).
    timing = summary["timing"]
    assert set(timing) == {"load_s", "loop_s", "trace_s", "plot_s", "command_s"}
    assert timing["loop_s"] == summary["wall_s"]
    parts = timing["load_s"] + timing["loop_s"] + timing["trace_s"] + timing["plot_s"]
    assert parts <= timing["command_s"]
    line = r.stdout.splitlines()[0]
    assert line.startswith(f"simulated {summary['duration_s']:.3f} s of gripper time: ")
    assert f"the loop took {timing['loop_s']:.2f} s" in line
    assert f"the command {timing['command_s']:.2f} s after start-up (load " in line
    assert f"plot {timing['plot_s']:.2f} s)" in line
    assert "simulate: " not in r.stderr  # a second of work: no progress lines in a log


def test_simulate_shows_progress_on_a_terminal(tmp_path: Path) -> None:
    import pexpect  # type: ignore[import-untyped]  # noqa: PLC0415

    argv = ["simulate", "--config", "config/sim.yaml", "--no-plot", "--out", str(tmp_path)]
    argv += ["--scenario", "config/scenarios/step.yaml"]
    for quiet in (False, True):
        child = pexpect.spawn(
            GRIPPERD[0],
            [*GRIPPERD[1:], *argv, *(["--quiet"] if quiet else [])],
            cwd=ROOT,
            encoding="utf-8",
            timeout=120,
        )
        child.expect(pexpect.EOF)
        child.close()
        assert child.exitstatus == 0, child.before
        shown = re.search(r"\rsimulate: 0\.0 / \d+\.\d s \(0 %\), \? left\x1b\[K", child.before)
        assert (shown is None) == quiet, child.before
        assert "simulated " in child.before


@pytest.mark.parametrize("name", ["circle.yaml", "centre.yaml", "open_loop.yaml"])
def test_shipped_scenarios_run(tmp_path: Path, name: str) -> None:
    r = run_gripperd(
        "simulate",
        "--config",
        "config/sim.yaml",
        "--scenario",
        f"config/scenarios/{name}",
        "--out",
        str(tmp_path),
        "--no-plot",
    )
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "trace.csv").exists()


def test_bad_scenario_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("duration_s: 1\nevents:\n  - {t_s: 0.1, finger: 4, alpha_deg: 10}\n")
    r = run_gripperd(
        "simulate", "--config", "config/sim.yaml", "--scenario", str(bad), "--out", str(tmp_path)
    )
    assert r.returncode == 78  # EX_CONFIG, like a configuration file
    assert r.stderr.strip() == f"{bad}:3: events[0].finger: must be one of 'all', 0, 1, 2, got 4"


def test_run_for_a_duration_starts_and_stops_with_coils_off(tmp_path: Path) -> None:
    r = run_gripperd("run", "--config", str(private_sim_config(tmp_path)), "--duration", "0.5")
    assert r.returncode == 0, r.stderr
    events = [json.loads(line) for line in r.stderr.splitlines() if line.startswith("{")]
    names = [e["event"] for e in events]
    assert names.index("control_socket_listening") < names.index("started")
    started = events[names.index("started")]
    assert started["state"] == "disabled"  # coils off until an operator enables
    assert names[-1] == "stopped"
    stopped = events[-1]
    assert stopped["coils"] == "off"
    assert stopped["ticks"] >= 900  # 0.5 s at 2 kHz, give or take the last tick


def _wait_for(proc: subprocess.Popen[str], text: str, timeout: float) -> str:
    assert proc.stderr is not None
    seen = ""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        seen += line
        if text in line:
            return seen
    raise AssertionError(f"{text!r} not seen within {timeout} s; got:\n{seen}")


def test_sigterm_stops_run_cleanly(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [*GRIPPERD, "run", "--config", str(private_sim_config(tmp_path))],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        _wait_for(proc, '"started"', 60)
        time.sleep(0.3)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    assert proc.returncode == 0
    assert '"stopped"' in err
    assert '"coils": "off"' in err
    assert "Traceback" not in err


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_run_starts_and_ctrl_c_stops_it_cleanly(tmp_path: Path) -> None:
    """`make run` as the README says; Ctrl-C is SIGINT to the terminal's process group."""
    venv = Path(sys.prefix)
    env = {**os.environ, "VENV": str(venv)}
    stamp = venv / ".installed-run"  # what `make run` needs (`make venv` makes it too)
    if not stamp.exists():
        pytest.skip(f"{venv} was not made by `make venv`; make run would reinstall it")
    proc = subprocess.Popen(
        ["make", "--no-print-directory", "run", f"CONFIG={private_sim_config(tmp_path)}"],
        cwd=ROOT,
        env=env,
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        _wait_for(proc, '"started"', 120)
        time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert '"stopped"' in err
    assert '"coils": "off"' in err
    assert "Traceback" not in err


@pytest.mark.skipif(shutil.which("setpriv") is None, reason="util-linux setpriv is not installed")
def test_refused_realtime_setup_is_one_warning_and_gripperd_runs(tmp_path: Path) -> None:
    """Without capabilities SCHED_FIFO and mlockall are refused: one warning, then it runs."""
    cfg = private_sim_config(
        tmp_path,
        realtime={"sched_fifo_priority": 80, "lock_memory": True},
        loop={"sleep": "sleep"},
    )
    r = subprocess.run(
        [
            "setpriv",
            "--inh-caps=-all",
            "--bounding-set=-all",
            *GRIPPERD,
            "run",
            "--config",
            str(cfg),
            "--duration",
            "0.3",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        check=False,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert r.returncode == 0, r.stderr
    events = [json.loads(line) for line in r.stderr.splitlines() if line.startswith("{")]
    # One warning for the set-up (overruns, which depend on the machine's load, aside).
    warnings = [e for e in events if e["level"] == "warning" and e["event"] != "overruns"]
    assert [e["event"] for e in warnings] == ["realtime_refused"]
    assert "SCHED_FIFO priority 80 refused" in warnings[0]["summary"]
    assert "mlockall" in warnings[0]["summary"]
    assert events[-1]["event"] == "stopped"


def test_run_speaks_the_systemd_notify_protocol(tmp_path: Path) -> None:
    """READY=1 once positions are read, WATCHDOG=1 from the loop, STOPPING=1 at the end."""
    import socket  # noqa: PLC0415

    path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    sock.settimeout(0.2)
    env = {**os.environ, "NOTIFY_SOCKET": str(path), "WATCHDOG_USEC": "200000"}
    proc = subprocess.Popen(
        [*GRIPPERD, "run", "--config", str(private_sim_config(tmp_path)), "--duration", "1.0"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    messages: list[str] = []
    received: list[float] = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            messages.append(sock.recv(4096).decode())
            received.append(time.monotonic())
        except TimeoutError:
            if proc.poll() is not None:
                break
    proc.wait(timeout=30)
    sock.close()
    assert proc.returncode == 0
    kinds = [m.split("\n")[0].split("=")[0] for m in messages]
    assert kinds[0] == "READY"
    assert "STATUS=disabled" in messages[0]  # the state an operator would see
    assert kinds[-1] == "STOPPING"
    # Pings from the loop's progress, at most one per 0.1 s (half of WATCHDOG_USEC): over
    # the one-second run (longer on a loaded machine, never shorter) a few, never a burst.
    pings = [t for t, k in zip(received, kinds, strict=True) if k == "WATCHDOG"]
    assert len(pings) >= 3
    gaps = [b - a for a, b in itertools.pairwise(pings)]
    assert min(gaps) > 0.09 - 0.02  # the datagrams' own delivery jitter aside


def test_simulate_without_matplotlib_skips_only_the_plot(tmp_path: Path) -> None:
    code = (
        "import sys; sys.modules['matplotlib'] = None; from gripperd.commands.main import main; "
        f"sys.exit(main(['simulate', '--config', 'config/sim.yaml', '--scenario', "
        f"'config/scenarios/step.yaml', '--out', {str(tmp_path)!r}]))"
    )
    r = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert "plot.png skipped: plots need matplotlib" in r.stdout
    assert (tmp_path / "trace.csv").exists()
    assert not (tmp_path / "plot.png").exists()


def test_bad_measurement_trips_the_supervisor_and_the_coils_stay_off(tmp_path: Path) -> None:
    """An LVDT reading out of range (a 30 mm pickup) latches a fault: one event, coils off."""
    cfg = private_sim_config(tmp_path, hal={"sim": {"disturbance_amplitude_m": 0.03}})
    trace = tmp_path / "t.csv"
    r = run_gripperd("run", "--config", str(cfg), "--duration", "0.5", "--trace", str(trace))
    assert r.returncode == 0, r.stderr
    events = [json.loads(line) for line in r.stderr.splitlines() if line.startswith("{")]
    faults = [e for e in events if e["event"] == "fault"]
    assert len(faults) == 1
    assert faults[0]["code"] == "measurement_range"
    data = np.genfromtxt(trace, delimiter=",", names=True)
    # from the tick after the trip on, no coil fires on any finger
    assert np.all(data["coil"][data["t_s"] > 0.05] == 0)
