"""The whole commissioning flow through the real entry points: ``gripperd run`` on a
simulated gripper that is wrong in known ways, ``gripperctl calibrate zero`` and
``wiring --apply``, a restart with the calibration in force, and the refusals."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.daemon_harness import Daemon, daemon_config, run_gripperd, running
from tests.test_gripperctl_support import gripperctl_argv

pytestmark = pytest.mark.process

COUNT_M = 1.0 / 2.0e6
OFFSETS_M = [[30e-6, -20e-6, 0.0], [0.0, 0.0, 0.0], [0.0, 15e-6, -40e-6]]


def ctl(d: Daemon, *argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*gripperctl_argv(), "--socket", str(d.socket), *argv],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def miswired(tmp: Path, **sections: Any) -> dict[str, Any]:
    """A gripper at rest with LVDT noise, coil gains, LVDT offsets and finger 0's coils 1
    and 2 swapped (hal.sim.fingers: the test knows; gripperd does not)."""
    sim = {
        "initial_pose_deg": [[0, 0], [0, 0], [0, 0]],
        "lvdt_noise_m": 2e-6,
        "coil_gain_error_max": 0.2,
        "fingers": [
            {"coil_bellows": [2, 1, 3], "lvdt_offset_m": OFFSETS_M[0]},
            {},
            {"lvdt_offset_m": OFFSETS_M[2]},
        ],
    }
    return daemon_config(tmp, hal={"sim": sim}, **sections)


def test_zero_wiring_apply_restart_hold(tmp_path: Path) -> None:
    config = miswired(tmp_path)
    calibration = tmp_path / "calibration.yaml"  # beside record.directory
    with running(tmp_path, config) as d:
        proc = ctl(d, "calibrate", "zero")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        stored = yaml.safe_load(calibration.read_text())
        for f in range(3):
            for b in range(3):
                got = stored["fingers"][f]["lvdt_offset_m"][b]
                assert abs(got - OFFSETS_M[f][b]) <= 2 * COUNT_M, (f, b, got)
        proc = ctl(d, "calibrate", "wiring", "--apply")  # on offsets not in force yet
        assert proc.returncode == 2, proc.stdout + proc.stderr
        assert "restart gripperd first" in proc.stderr
        reply = d("calibrate", step="zero", fingers=[{"lvdt_offset_m": [0.0] * 3}], summary="again")
        assert reply["ok"] is False
        assert "not in force yet: restart gripperd first" in reply["error"]
    with running(tmp_path, config) as d:
        proc = ctl(d, "calibrate", "wiring")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "finger 0 coil 1: pushes bellow 2 (swapped with coil 2)" in proc.stdout
        assert "finger 0 coil 2: pushes bellow 1 (swapped with coil 1)" in proc.stdout
        assert "finger 0 coil 3: OK" in proc.stdout
        assert "finger 1 coil 1: OK" in proc.stdout
        assert "not stored" in proc.stdout
        proc = ctl(d, "calibrate", "wiring", "--apply")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert "takes effect when gripperd starts again" in proc.stdout
        status = ctl(d, "status").stdout
        assert "in force at the next start" in status
    stored = yaml.safe_load(calibration.read_text())
    assert stored["fingers"][0]["coil_channels"] == [2, 1, 3]
    for f in range(3):  # the offsets zero measured are kept by wiring
        got = stored["fingers"][f]["lvdt_offset_m"]
        assert all(abs(g - t) <= 2 * COUNT_M for g, t in zip(got, OFFSETS_M[f], strict=True))
    assert [s["step"] for s in stored["calibration"]["steps"]] == ["wiring", "zero"]
    with running(tmp_path, config) as d:
        assert d.status()["calibration"]["in_force"].startswith("written ")
        assert ctl(d, "enable").returncode == 0
        for f in range(3):
            assert ctl(d, "jog", str(f), "--alpha", "12", "--phi", "60").returncode == 0
        # A finger whose coils 1 and 2 push each other's bellow never settles: it trips.
        d.wait_for(lambda s: all(f["settled"] for f in s["fingers"]), timeout_s=30)
        assert d.status()["fault"] is None
        proc = ctl(d, "calibrate", "zero")
        assert proc.returncode == 2
        assert "needs the daemon disabled" in proc.stderr


def test_a_calibration_of_another_layout_is_refused_at_start(tmp_path: Path) -> None:
    config = miswired(tmp_path)
    with running(tmp_path, config) as d:
        assert ctl(d, "calibrate", "zero").returncode == 0
    other = dict(config, control={"rate_hz": 1000})
    path = tmp_path / "other.yaml"
    path.write_text(yaml.safe_dump(other))
    proc = run_gripperd("run", "--config", str(path), "--duration", "1")
    assert proc.returncode == 78, proc.stderr
    assert "calibration refused: it was measured with control.rate_hz 500" in proc.stderr
    assert f"mv {tmp_path / 'calibration.yaml'}" in proc.stderr


def test_zero_refuses_while_a_finger_moves_and_stores_nothing(tmp_path: Path) -> None:
    config = miswired(tmp_path)
    config["hal"]["sim"]["initial_pose_deg"] = [[0, 0], [12, 30], [0, 0]]  # relaxing
    with running(tmp_path, config) as d:
        proc = ctl(d, "calibrate", "zero", "--seconds", "0.5")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "zero refused, nothing stored" in proc.stderr
    assert "finger 1 bellow 1: the finger moves" in proc.stderr
    assert not (tmp_path / "calibration.yaml").exists()


def test_pulses_are_bounded_by_the_daemon(tmp_path: Path) -> None:
    with running(tmp_path, miswired(tmp_path)) as d:
        reply = d("pulse", finger=0, coil=1, level=0.9, seconds=0.01)
        assert reply["ok"] is False
        assert "calibration.max_pulse_level" in reply["error"]
        reply = d("pulse", finger=0, coil=1, level=0.2, seconds=1.0)
        assert "calibration.max_pulse_s" in reply["error"]
        assert d("enable")["ok"] is True
        reply = d("pulse", finger=0, coil=1, level=0.2, seconds=0.01)
        assert "only while disabled" in reply["error"]


def test_excite_identify_and_store_the_figures(tmp_path: Path) -> None:
    """The daemon's excitation, identified offline, stored through the daemon: the coil
    gains of the simulated gripper (the test's truth) come back within 10 %."""
    gains = [[1.0, 1.0, 1.0], [1.2, 0.8, 1.0], [1.0, 1.0, 0.85]]
    config = daemon_config(
        tmp_path,
        hal={
            "sim": {
                "initial_pose_deg": [[0, 0]] * 3,
                "lvdt_noise_m": 2e-6,
                "coil_gain_errors": gains,
            }
        },
        reference={"max_accel_rad_s2": 20},
    )
    with running(tmp_path, config) as d:
        proc = ctl(d, "calibrate", "excite", str(tmp_path / "excite.csv"))
        assert proc.returncode == 0, proc.stdout + proc.stderr
        out = tmp_path / "identify"
        run = run_gripperd(
            "identify", "--config", str(d.config_path), str(tmp_path / "excite.csv"),
            "--force-level", "0.5", "--out", str(out), "--no-plot", "--quiet",
        )  # fmt: skip
        assert run.returncode in (0, 1), run.stdout + run.stderr  # 1: late ticks only
        fragment = yaml.safe_load((out / "identified.yaml").read_text())
        for f in range(3):
            got = fragment["fingers"][f]["coil_gains"]
            assert all(abs(g - t) <= 0.1 * t for g, t in zip(got, gains[f], strict=True)), got
        proc = ctl(d, "calibrate", "identify", str(out / "identified.yaml"))
        assert proc.returncode == 0, proc.stdout + proc.stderr
    stored = yaml.safe_load((tmp_path / "calibration.yaml").read_text())
    assert stored["fingers"][1]["coil_gains"] == fragment["fingers"][1]["coil_gains"]
