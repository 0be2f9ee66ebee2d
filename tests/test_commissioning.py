"""Commissioning against a simulated gripper that is wrong in known ways (hal.sim.fingers):
calibrate zero's offsets, calibrate wiring's verdicts and the maps that fix them.

The recordings are made by the daemon's own parts, batch: the control tick on the sim,
the daemon's ``Pulse`` firing the coils, each tick stored as ``record`` stores it.  The
end-to-end runs through gripperd and gripperctl are in tests/test_commissioning_e2e.py.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from gripperd import compose
from gripperd.batch.metrics import summarize_finger
from gripperd.calibration import file as calfile
from gripperd.calibration.recording import FingerRecord, Recording
from gripperd.calibration.wiring import analyse, proposal
from gripperd.calibration.zero import zero_offsets
from gripperd.daemon.pulse import Pulse
from gripperd.display import plane_deg
from gripperd.errors import ConfigError
from gripperd.loop.tick import ControlTick
from gripperd.scenario.format import load_scenario
from gripperd.schema import GripperdConfig, load_config_text
from tests.conftest import ROOT

COUNT_M = 1.0 / 2.0e6  # one LVDT count (finger.lvdt_counts_per_m)
LEVEL, PULSE_S, SETTLE_S = 0.2, 0.01, 0.8


def config(sim_fingers: list[dict[str, Any]] | None = None, **sim: Any) -> GripperdConfig:
    """config/sim.yaml at rest (every finger straight), with ``hal.sim`` changes."""
    data = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    data["hal"]["sim"]["initial_pose_deg"] = [[0, 0], [0, 0], [0, 0]]
    data["hal"]["sim"].update(sim)
    if sim_fingers is not None:
        data["hal"]["sim"]["fingers"] = sim_fingers
    return load_config_text(yaml.safe_dump(data))


def record(cfg: GripperdConfig, pulses: list[tuple[int, int]], lead_s: float = 0.3) -> Recording:
    """What ``record`` would store while ``calibrate wiring`` pulses ``pulses`` (finger,
    coil) every ``SETTLE_S`` after ``lead_s`` of rest (no pulses: a rest recording)."""
    tick = ControlTick(
        compose.sim_backend(cfg),
        compose.controller(cfg),
        compose.supervisor(cfg),
        None,
        compose.channels(cfg),
    )
    tick.backend.open()
    tick.start()
    tick.enabled = False
    rate = cfg.control.rate_hz
    pulse = Pulse(rate, cfg.calibration.max_pulse_level, cfg.calibration.max_pulse_s)
    n = round((lead_s + len(pulses) * SETTLE_S + 0.2) * rate)
    due = {round((lead_s + i * SETTLE_S) * rate): p for i, p in enumerate(pulses)}
    lvdt, xy, coil = np.zeros((3, n, 3)), np.zeros((3, n, 2)), np.zeros((3, n), dtype=np.int64)
    enabled = np.zeros(n)
    for k in range(n):
        if k in due:
            pulse.start(tick, *due[k], LEVEL, PULSE_S)
        tick(k, 0.0)
        enabled[k] = tick.enabled
        if pulse.left:
            pulse.after_tick(tick, tick.supervisor.fault is None, False)
        assert tick.supervisor.fault is None, tick.supervisor.message
        for f, fc in enumerate(tick.controller.fingers):
            lvdt[f, k] = tick.measurement.lvdt_m[3 * f : 3 * f + 3]
            xy[f, k] = plane_deg(fc.p1, fc.p2)
            coil[f, k] = tick.written[f]
    return Recording(
        Path("batch.csv"),
        1.0 / rate,
        {f: FingerRecord(f, coil[f], lvdt[f], xy[f], enabled) for f in range(3)},
    )


ALL_PULSES = [(f, k) for f in range(3) for k in (1, 2, 3)]


def statuses(cfg: GripperdConfig) -> list[list[str]]:
    return [[c.status for c in w.coils] for w in analyse(record(cfg, ALL_PULSES), min_move_deg=0.3)]


# -- zero ------------------------------------------------------------------------------------


def test_zero_recovers_injected_offsets_within_two_counts() -> None:
    injected = [[20e-6, -35e-6, 7.5e-6], [0.0, 12e-6, -50e-6], [-3e-6, 0.0, 41e-6]]
    cfg = config([{"lvdt_offset_m": o} for o in injected])
    result = zero_offsets(
        record(cfg, [], lead_s=2.0), [[0.0] * 3] * 3, max_spread_m=10e-6, max_offset_m=500e-6
    )
    assert result.problems == ()
    error_counts = np.abs(np.array(result.offset_m) - np.array(injected)) / COUNT_M
    assert error_counts.max() <= 2.0, error_counts


def test_zero_adds_to_the_offsets_in_force() -> None:
    """With the configuration's offsets subtracted, what is left is measured and added."""
    cfg = config([{"lvdt_offset_m": [30e-6, 0.0, 0.0]}])
    cfg = dataclasses.replace(
        cfg, fingers=(dataclasses.replace(cfg.setups[0], lvdt_offset_m=(10e-6, 0.0, 0.0)),)
    )
    in_force = [s.lvdt_offset_m for s in cfg.setups]
    result = zero_offsets(
        record(cfg, [], lead_s=2.0), in_force, max_spread_m=10e-6, max_offset_m=500e-6
    )
    assert abs(result.offset_m[0][0] - 30e-6) <= 2 * COUNT_M


def test_zero_refuses_a_moving_finger_and_an_unplugged_lvdt() -> None:
    moving = config(initial_pose_deg=[[0, 0], [8, 30], [0, 0]])  # finger 1 still relaxing
    result = zero_offsets(
        record(moving, [], lead_s=2.0), [[0.0] * 3] * 3, max_spread_m=10e-6, max_offset_m=500e-6
    )
    assert any("finger 1" in p and "moves" in p for p in result.problems), result.problems
    assert not any("finger 0" in p or "finger 2" in p for p in result.problems)
    # (An offset beyond about 0.6 mm latches the supervisor's common-mode check first.)
    broken = config([{}, {}, {"lvdt_offset_m": [0.0, 0.3e-3, 0.0]}])
    result = zero_offsets(
        record(broken, [], lead_s=1.0), [[0.0] * 3] * 3, max_spread_m=10e-6, max_offset_m=100e-6
    )
    assert result.problems == (result.problems[0],)
    assert "finger 2 bellow 2: offset 300 um is beyond 100 um" in result.problems[0]


# -- wiring ------------------------------------------------------------------------------------


WRONG_PERMUTATIONS = [p for p in itertools.permutations((1, 2, 3)) if p != (1, 2, 3)]


@pytest.mark.parametrize("bellows", WRONG_PERMUTATIONS)
def test_wiring_flags_each_wrong_permutation_of_a_fingers_coils(bellows: tuple[int, ...]) -> None:
    cfg = config([{}, {"coil_bellows": list(bellows)}])
    found = analyse(record(cfg, ALL_PULSES), min_move_deg=0.3)
    assert [c.status for c in found[0].coils] == ["ok"] * 3
    assert [c.status for c in found[2].coils] == ["ok"] * 3
    # Physical channel j (what bellow j's coil is wired to) pushes bellow bellows[j - 1].
    assert found[1].relation == bellows
    for c in found[1].coils:
        assert c.status == ("ok" if bellows[c.coil - 1] == c.coil else "swapped")


def test_wiring_flags_a_reversed_coil_a_dead_coil_and_swapped_lvdts() -> None:
    cfg = config(
        [
            {"coil_reversed": [False, True, False]},
            {"coil_dead": [False, False, True]},
            {"lvdt_bellows": [1, 3, 2]},
        ]
    )
    found = analyse(record(cfg, ALL_PULSES), min_move_deg=0.3)
    assert [c.status for c in found[0].coils] == ["ok", "reversed", "ok"]
    assert found[0].coils[1].pushes == 2
    assert [c.status for c in found[1].coils] == ["ok", "ok", "dead"]
    assert [c.status for c in found[2].coils] == ["ok", "swapped", "swapped"]
    assert found[0].problems()
    assert found[1].problems()
    assert not found[2].problems()
    with pytest.raises(ValueError, match="reversed"):
        proposal(found[0], _in_force(cfg, 0))


def test_wiring_flags_an_lvdt_that_reads_reversed() -> None:
    cfg = config([{"lvdt_reversed": [False, False, True]}])
    cfg = dataclasses.replace(
        cfg, supervisor=dataclasses.replace(cfg.supervisor, common_mode_deg=10.0)
    )
    (found,) = analyse(record(cfg, [(0, 1), (0, 2), (0, 3)]), min_move_deg=0.3, fingers=[0])
    assert found.lvdt_reversed == (3,)
    assert [c.status for c in found.coils] == ["ok"] * 3
    fix = proposal(found, _in_force(cfg, 0))
    assert fix is not None
    assert fix["lvdt_signs"] == [1, 1, -1]


@pytest.mark.parametrize("seed", range(1, 21))
def test_wiring_raises_no_false_alarm_on_a_correct_gripper(seed: int) -> None:
    """Noise (2 um), quantisation, mains pickup and coil gains +-30 % drawn from the seed."""
    cfg = config(seed=seed, coil_gain_error_max=0.3, disturbance_amplitude_m=1e-6)
    assert statuses(cfg) == [["ok"] * 3] * 3


def _in_force(cfg: GripperdConfig, f: int) -> dict[str, Any]:
    s = cfg.setups[f]
    return {k: list(getattr(s, k)) for k in calfile.IN_FORCE}


def steady_rms_deg(cfg: GripperdConfig, scenario: str = "step.yaml") -> float:
    """The worst finger's steady RMS error [deg] of ``scenario`` (gripperd simulate's)."""
    result = compose.run_scenario(cfg, load_scenario(ROOT / "config" / "scenarios" / scenario))
    assert result.fault is None, result.fault
    rms = [summarize_finger(result, f).rms_error_deg for f in range(3)]
    assert all(r is not None for r in rms), rms
    return max(float(r) for r in rms if r is not None)


def test_applied_maps_make_a_miswired_gripper_hold_a_step_like_a_correct_one() -> None:
    wrong = config([{"coil_bellows": [2, 3, 1]}, {"coil_bellows": [1, 3, 2]}, {}])
    found = analyse(record(wrong, ALL_PULSES), min_move_deg=0.3)
    fixes = [proposal(w, _in_force(wrong, w.finger)) for w in found]
    assert fixes[2] is None
    # Stored as calibrate wiring --apply stores them, loaded as gripperd run loads them.
    layout = calfile.layout_of(wrong.control.rate_hz, wrong.hal.backend, wrong.setups)
    cal = calfile.updated(
        None, "wiring", fixes, "test", layout=layout, config_sha256="", now_utc="now"
    )
    fixed = dataclasses.replace(wrong, fingers=cal.over(wrong.setups))
    correct = config()
    rms_fixed, rms_correct = steady_rms_deg(fixed), steady_rms_deg(correct)
    assert math.isfinite(rms_fixed)
    assert rms_fixed <= 1.2 * rms_correct, (rms_fixed, rms_correct)


# -- coil-gain compensation --------------------------------------------------------------------

GAINS = [1.3, 0.7, 1.0]


def gains_config(
    truth: list[float],
    *,
    seed: int,
    ki: float | None = None,
    accel_rad_s2: float = 30.0,
    **control: Any,
) -> GripperdConfig:
    """config/sim.yaml's step (noise on) with every finger's coil gains ``truth``, known
    to the configuration as identified (``fingers[f].coil_gains``).  The reference's
    acceleration is what the weakest coil's authority leaves (the load check's)."""
    data = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    data["hal"]["sim"].update(seed=seed, coil_gain_errors=[truth] * 3)
    data["reference"] = {"max_accel_rad_s2": accel_rad_s2}
    data["fingers"] = [{"coil_gains": truth}] * 3
    if ki is not None:
        control["integral_gain_per_s2"] = ki
    data["control"].update(control)
    return load_config_text(yaml.safe_dump(data))


def test_compensated_gains_hold_a_step_within_20_percent_of_ideal_gains() -> None:
    """The shipped controller (integral on): the mean over seeds of the worst finger's
    steady RMS, with gains (1.3, 0.7, 1.0) compensated, against ideal gains."""
    seeds = (1, 2, 3)
    ideal = np.mean([steady_rms_deg(gains_config([1.0] * 3, seed=s)) for s in seeds])
    comp = np.mean([steady_rms_deg(gains_config(GAINS, seed=s)) for s in seeds])
    assert config().control.integral_gain_per_s2 > 0  # the shipped variant
    assert comp <= 1.2 * ideal, (comp, ideal)


@pytest.mark.parametrize(("ki", "force_fraction"), [(0.0, 1.0), (400.0, 1.0), (0.0, 0.6)])
def test_a_compensated_finger_is_an_ideal_finger_at_the_torque_it_can_give(
    ki: float, force_fraction: float
) -> None:
    """Equal torques: with gains g compensated, every coil pushes with min(force_fraction,
    min(g)) of the rated force, so the run is the ideal-gain run at that force fraction,
    tick for tick (integral off and on).  With headroom (force_fraction 0.6 below the
    weakest coil's 0.7) that is the ideal run itself: compensation then loses nothing."""
    accel = 3.0 if force_fraction < 1.0 else 30.0  # what the smaller torque leaves
    comp = gains_config(GAINS, seed=1, ki=ki, accel_rad_s2=accel, force_fraction=force_fraction)
    ideal = gains_config(
        [1.0] * 3, seed=1, ki=ki, accel_rad_s2=accel, force_fraction=min(force_fraction, *GAINS)
    )
    a = compose.run_scenario(comp, load_scenario(ROOT / "config" / "scenarios" / "step.yaml"))
    b = compose.run_scenario(ideal, load_scenario(ROOT / "config" / "scenarios" / "step.yaml"))
    np.testing.assert_array_equal(a.coil, b.coil)
    np.testing.assert_allclose(a.tilt, b.tilt, rtol=0, atol=1e-9)


# -- pulses in the daemon ----------------------------------------------------------------------


def test_an_enable_during_a_pulse_ends_it_and_drives_the_coils(tmp_path: Path) -> None:
    """The pulse ends on the state change, and the tick drives the coils as enabled says
    (it once went back to coils off, the daemon reporting enabled)."""
    from gripperd.commands.run import _daemon  # noqa: PLC0415
    from gripperd.daemon import shared as sh  # noqa: PLC0415
    from gripperd.daemon.sdnotify import Notifier  # noqa: PLC0415

    base = config()
    base = dataclasses.replace(
        base, calibration=dataclasses.replace(base.calibration, file=str(tmp_path / "c.yaml"))
    )
    cfg, store = compose.calibrated(base)
    shared = sh.SharedRegion(cfg.loop.stats_window, 0)
    d = _daemon(cfg, None, None, Notifier(None), shared, None, compose.daemon_setup(cfg, store))
    with d.tick.backend:
        d.tick.start()
        d.started()
        reply = d.apply({"cmd": "pulse", "finger": 0, "coil": 1, "level": 0.2, "seconds": 0.02})
        assert reply is not None
        assert reply == {"ok": True, "finger": 0, "coil": 1, "ticks": 40}
        for k in range(3):
            d(k, time.monotonic())
        assert d.tick.written[0] == 1
        assert d.apply({"cmd": "enable"}) == {"ok": True, "state": "enabled"}
        d(3, time.monotonic())
        assert d.tick.open_loop is None
        assert d.tick.enabled
        jogged = d.apply({"cmd": "jog", "finger": 1, "alpha_deg": 15.0, "phi_deg": 0.0})
        assert jogged is not None
        assert jogged["ok"] is True
        fired = set()
        for k in range(4, 200):
            d(k, time.monotonic())
            fired.add(d.tick.written[1])
        assert fired - {0}, "finger 1's coils never fired while enabled"
        d.stopped()


def _fixed(wrong: GripperdConfig, fix: str) -> GripperdConfig:
    found = analyse(record(wrong, ALL_PULSES), min_move_deg=0.3)
    fixes = [proposal(w, _in_force(wrong, w.finger), fix) for w in found]  # type: ignore[arg-type]
    layout = calfile.layout_of(wrong.control.rate_hz, wrong.hal.backend, wrong.setups)
    cal = calfile.updated(None, "wiring", fixes, "t", layout=layout, config_sha256="", now_utc="t")
    return dataclasses.replace(wrong, fingers=cal.over(wrong.setups))


def test_an_lvdt_fix_composes_with_the_maps_offsets_and_gains_in_force() -> None:
    """Finger 1's LVDTs 2 and 3 swapped on a configuration whose maps already move them
    (a cyclic map and offsets in force): --fix lvdts restores the true frame, so the
    finger reads its true tilt again, the offsets following their LVDTs."""
    truth = [{}, {"lvdt_bellows": [1, 3, 2], "lvdt_offset_m": [10e-6, 0.0, -20e-6]}, {}]
    wrong = config(truth)
    in_force = dataclasses.replace(
        wrong.setups[1], lvdt_channels=(1, 3, 2), lvdt_offset_m=(10e-6, -20e-6, 0.0)
    )
    # The configuration already knows the swap: the finger is right; undo it by hand.
    right = dataclasses.replace(wrong, fingers=(wrong.setups[0], in_force, wrong.setups[2]))
    assert statuses(right)[1] == ["ok"] * 3
    mixed = dataclasses.replace(
        in_force, lvdt_channels=(1, 2, 3), lvdt_offset_m=(10e-6, 0.0, -20e-6)
    )
    wrong = dataclasses.replace(wrong, fingers=(wrong.setups[0], mixed, wrong.setups[2]))
    assert statuses(wrong)[1] == ["ok", "swapped", "swapped"]
    fixed = _fixed(wrong, "lvdts")
    assert fixed.setups[1].lvdt_channels == (1, 3, 2)
    assert fixed.setups[1].lvdt_offset_m == pytest.approx((10e-6, -20e-6, 0.0))
    assert fixed.setups[1].coil_channels == (1, 2, 3)


def test_a_coil_fix_carries_each_coils_identified_gain() -> None:
    """Coil channels 1 and 2 swapped; the gains identified before (per bellow, as the
    coils were named then) must follow the coils to their new bellows."""
    wrong = config([{"coil_bellows": [2, 1, 3]}])
    named = dataclasses.replace(wrong.setups[0], coil_gains=(1.2, 0.8, 1.0))
    wrong = dataclasses.replace(wrong, fingers=(named, *wrong.setups[1:]))
    fixed = _fixed(wrong, "coils")
    assert fixed.setups[0].coil_channels == (2, 1, 3)
    assert fixed.setups[0].coil_gains == (0.8, 1.2, 1.0)


@pytest.mark.parametrize(
    ("step", "entry", "needle"),
    [
        (
            "zero",
            {"coil_channels": [2, 1, 3]},
            "step zero writes lvdt_offset_m, not 'coil_channels'",
        ),
        ("zero", {"lvdt_offset_m": [[[0.0]]]}, "a number or a list of up to 3 numbers"),
        ("zero", {"lvdt_offset_m": [0.0] * 400}, "a number or a list of up to 3 numbers"),
        ("zero", {"lvdt_offset_m": [True, 0.0, 0.0]}, "a number or a list of up to 3 numbers"),
        ("zero", {"lvdt_offset_m": [1.0, 0.0, 0.0]}, "lvdt_offset_m"),
        ("wiring", {"coil_channels": [1, 1, 3]}, "must name each channel 1, 2, 3 once"),
        (
            "identify",
            {"coil_gains": [0.3, 1.0, 1.0]},
            "with its weakest coil at 0.3 of coil_force_n",
        ),
    ],
)
def test_the_store_refuses_bad_steps_by_name(
    tmp_path: Path, step: str, entry: dict[str, Any], needle: str
) -> None:
    base = config()
    base = dataclasses.replace(
        base, calibration=dataclasses.replace(base.calibration, file=str(tmp_path / "c.yaml"))
    )
    _, store = compose.calibrated(base)
    with pytest.raises(ValueError, match=re.escape(needle)):
        store.store(step, [entry], "t")  # type: ignore[arg-type]
    assert not (tmp_path / "c.yaml").exists()
    assert "<calibration>" not in needle


def test_a_hand_written_file_without_its_header_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "c.yaml"
    path.write_text("fingers:\n  - {lvdt_offset_m: [1.0e-5, 0, 0]}\n")
    base = config()
    base = dataclasses.replace(
        base, calibration=dataclasses.replace(base.calibration, file=str(path))
    )
    with pytest.raises(ConfigError, match="not written by gripperd"):
        compose.calibrated(base)


@pytest.mark.parametrize(
    ("fragment", "report", "code", "needle"),
    [
        ("fingers: [1, 2]\n", None, 2, "fingers[0] is not a mapping of figures"),
        ("fingers: [[1]]\n", None, 2, "fingers[0] is not a mapping of figures"),
        ("just text\n", None, 2, "has no fingers: list"),
        ("fingers:\n  - {coil_gains: [1, 1, 1]}\n", None, 1, "cannot tell whether the fit"),
        (
            "fingers:\n  - {coil_gains: [1, 1, 1]}\n",
            {"fingers": [{"finger": 0, "trustworthy": False}]},
            1,
            "did not find finger(s) 0 trustworthy",
        ),
    ],
)
def test_calibrate_identify_refuses_bad_or_untrusted_fragments(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    fragment: str,
    report: dict[str, Any] | None,
    code: int,
    needle: str,
) -> None:
    """Refused before any daemon is asked (the socket here does not exist)."""
    import json  # noqa: PLC0415

    from gripperd.gripperctl.main import main  # noqa: PLC0415

    path = tmp_path / "identified.yaml"
    path.write_text(fragment)
    if report is not None:
        (tmp_path / "identify.json").write_text(json.dumps(report))
    assert (
        main(["--socket", str(tmp_path / "none.sock"), "calibrate", "identify", str(path)]) == code
    )
    err = capsys.readouterr().err
    assert needle in err
    assert "Traceback" not in err
