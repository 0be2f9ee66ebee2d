"""The safety supervisor: each cause trips, keeps the coils off, latches and resets only
once the cause is gone."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gripperd.control.config import ControlConfig, ReferenceConfig
from gripperd.control.finger import FingerController
from gripperd.estimation.config import EstimatorConfig, InputFilterConfig
from gripperd.safety.config import SupervisorConfig
from gripperd.safety.supervisor import Fault, Supervisor
from hal.errors import HalFault
from hal.model.kinematics import tilt_from_polar
from hal.model.lvdt import bellows_from_tilt_exact
from hal.model.params import FingerParams
from hal.types import CoilCommand, Measurement

DT = 5e-4
FINGER = FingerParams()


def _sup(**kw: float) -> Supervisor:
    return Supervisor(SupervisorConfig(**kw), DT, math.radians(35.0))  # type: ignore[arg-type]


def _measurement(alpha_deg: float = 10.0, phi_deg: float = 0.0, seq: int = 1) -> Measurement:
    m = Measurement()
    p = tilt_from_polar(math.radians(alpha_deg), math.radians(phi_deg))
    z = bellows_from_tilt_exact(FINGER.lever_arm_m, FINGER.joint_offset_m, *p)
    for f in range(3):
        for i in range(3):
            m.lvdt_m[3 * f + i] = z[i] * FINGER.area_ratio
    m.seq = seq
    return m


@given(st.floats(min_value=0.0, max_value=35.0), st.floats(min_value=-180.0, max_value=180.0))
def test_real_poses_in_the_envelope_never_trip(alpha: float, phi: float) -> None:
    """The default range and consistency limits admit every pose of the exact geometry."""
    sup = _sup()
    sup.check_measurement(_measurement(alpha, phi), fresh=True)
    assert not sup.faulted, sup.message


def test_stale_measurements_trip_after_the_configured_ticks_and_reset_when_fresh() -> None:
    sup = _sup(stale_ticks=3)
    m = _measurement(seq=1)
    sup.check_measurement(m, fresh=True)
    sup.check_measurement(m, fresh=True)  # same seq: not fresh
    sup.check_measurement(m, fresh=False)
    assert not sup.faulted
    sup.check_measurement(m, fresh=False)
    assert sup.fault is Fault.MEASUREMENT_STALE
    assert not sup.reset()  # still stale
    sup.check_measurement(_measurement(seq=2), fresh=True)
    assert sup.faulted  # latched until reset
    assert sup.reset()
    assert not sup.faulted


@pytest.mark.parametrize(
    ("value", "fault"),
    [
        (math.nan, Fault.MEASUREMENT_INVALID),
        (math.inf, Fault.MEASUREMENT_INVALID),
        (0.02, Fault.MEASUREMENT_RANGE),
    ],
)
def test_bad_readings_trip(value: float, fault: Fault) -> None:
    sup = _sup()
    m = _measurement()
    m.lvdt_m[4] = value
    sup.check_measurement(m, fresh=True)
    assert sup.fault is fault
    assert "finger 1" in sup.message
    assert not sup.reset()
    sup.check_measurement(_measurement(seq=2), fresh=True)
    assert sup.reset()


def test_inconsistent_lvdts_trip() -> None:
    sup = _sup()
    m = _measurement()
    m.lvdt_m[0] += 0.003  # one LVDT 3 mm off: the three no longer describe one tilt
    sup.check_measurement(m, fresh=True)
    assert sup.fault is Fault.MEASUREMENT_INCONSISTENT


def test_envelope() -> None:
    sup = _sup()
    inside = tilt_from_polar(math.radians(30.0), 1.0)
    outside = tilt_from_polar(math.radians(36.0), 1.0)
    sup.check_envelope([inside, inside, inside])
    assert not sup.faulted
    sup.check_envelope([inside, outside, inside])
    assert sup.fault is Fault.ENVELOPE
    assert "finger 1" in sup.message
    assert not sup.reset()
    sup.check_envelope([inside, inside, inside])
    assert sup.reset()


def test_coil_duty_limit() -> None:
    sup = _sup(max_coil_on_s=0.01)  # 20 ticks at 2 kHz
    cmd = CoilCommand()
    cmd.coil[2] = 3
    for _ in range(19):
        sup.check_command(cmd)
    assert not sup.faulted
    sup.check_command(cmd)
    assert sup.fault is Fault.COIL_DUTY
    sup.apply(cmd)
    assert cmd.coil == [0, 0, 0]
    sup.check_command(cmd)  # coils now off: the cause is gone
    assert sup.reset()


def test_switching_coils_never_trip_the_duty_limit() -> None:
    sup = _sup(max_coil_on_s=0.01)
    cmd = CoilCommand()
    for k in range(1000):
        cmd.coil[0] = 1 + k % 3
        sup.check_command(cmd)
    assert not sup.faulted


def test_first_fault_is_kept_and_coils_stay_off_while_latched() -> None:
    sup = _sup()
    sup.trip("bus_off: the CAN controller went bus-off")
    m = _measurement()
    m.lvdt_m[0] = math.nan
    sup.check_measurement(m, fresh=True)
    assert sup.fault is Fault.EXTERNAL
    assert sup.message.startswith("bus_off")
    cmd = CoilCommand()
    cmd.coil[:] = [1, 2, 3]
    sup.apply(cmd)
    assert cmd.coil == [0, 0, 0]


def test_external_fault_resets_only_after_its_cause_is_gone() -> None:
    sup = _sup()
    sup.trip("estop: operator")
    assert not sup.reset()
    sup.cause_gone()
    assert sup.reset()
    cmd = CoilCommand()
    cmd.coil[:] = [1, 2, 3]
    sup.apply(cmd)
    assert cmd.coil == [1, 2, 3]


def test_missed_deadlines_trip_at_the_budget_within_the_window() -> None:
    sup = _sup(max_overruns=5, overrun_window_s=0.1)  # 200 ticks at 2 kHz
    k = 0
    for _ in range(2):  # two overruns of two missed deadlines each: 4, within budget
        sup.check_schedule(k, 0.0)
        k += 3
    sup.check_schedule(k, 0.0)
    assert not sup.faulted
    for _ in range(500):  # on schedule for longer than the window
        k += 1
        sup.check_schedule(k, 0.0)
    k += 3
    sup.check_schedule(k, 0.0)  # two more, but the first four are out of the window
    assert not sup.faulted
    k += 4
    sup.check_schedule(k, 0.0)  # three more: five within 0.1 s
    assert sup.fault is Fault.OVERRUN
    assert "5 missed deadlines" in sup.message  # budget 5
    assert not sup.reset()  # the cause holds for a whole window after the last one
    for _ in range(200):
        k += 1
        sup.check_schedule(k, 0.0)
    assert not sup.reset()
    k += 1
    sup.check_schedule(k, 0.0)
    assert sup.reset()


def test_one_long_overrun_counts_every_deadline_it_missed() -> None:
    """The budget counts missed deadlines, not overrun events: one freeze of 100 ticks is
    100 missed deadlines (it was counted as one overrun before)."""
    sup = _sup(max_overruns=50, max_stall_s=1.0)
    sup.check_schedule(0, 0.0)
    sup.check_schedule(101, 0.0)
    assert sup.fault is Fault.OVERRUN


def test_a_budget_of_one_trips_on_the_first_missed_deadline() -> None:
    sup = _sup(max_overruns=1)
    sup.check_schedule(0, 0.0)
    sup.check_schedule(1, 0.0)
    assert not sup.faulted
    sup.check_schedule(3, 0.0)
    assert sup.fault is Fault.OVERRUN


def test_a_stall_latches_before_the_tick_writes_anything() -> None:
    sup = _sup(max_stall_s=0.05, max_overruns=100_000)
    sup.check_schedule(0, 0.0)
    sup.check_schedule(1, 0.049)  # late, within the bound
    assert not sup.faulted
    sup.check_schedule(2, 0.051)
    assert sup.fault is Fault.STALL
    assert "0.051 s" in sup.message
    cmd = CoilCommand()
    cmd.coil[:] = [1, 2, 3]
    sup.apply(cmd)
    assert cmd.coil == [0, 0, 0]
    assert sup.causes() == ["schedule"]
    for k in range(3, 2004):  # a whole window on time: the cause is gone
        sup.check_schedule(k, 0.0)
    assert sup.reset()


def test_reset_blocked_ignores_what_the_reset_itself_releases() -> None:
    sup = _sup()
    sup.estop("e-stop from the control socket")
    assert sup.cause_active
    assert not sup.reset_blocked
    sup.trip_hal(HalFault.NODE_ESTOP_REMOTE, "the node is in ESTOP")
    assert not sup.reset_blocked  # the reset's ESTOP CLEAR releases the node's
    sup.trip_hal(HalFault.NODE_LEAK, "the node is in FAULT (LEAK)")
    assert sup.reset_blocked


def test_hal_faults_hold_until_a_read_succeeds_and_estops_are_estops() -> None:
    sup = _sup()
    sup.trip_hal(HalFault.HEARTBEAT_TIMEOUT, "no heartbeat from the node for 0.3 s")
    assert sup.fault is Fault.HAL
    assert sup.message.startswith("heartbeat_timeout: ")
    assert not sup.reset()
    assert sup.causes() == ["hal"]
    sup.hal_ok()
    assert sup.reset()
    for code in (HalFault.ESTOP, HalFault.NODE_ESTOP_LOCAL, HalFault.NODE_ESTOP_REMOTE):
        sup = _sup()
        sup.trip_hal(code, "stop")
        assert sup.fault is Fault.ESTOP


def test_an_operators_estop_holds_until_released() -> None:
    sup = _sup()
    sup.estop("e-stop from the control socket")
    assert sup.fault is Fault.ESTOP
    assert not sup.reset()
    sup.release_estop()
    assert sup.reset()


def test_the_duty_count_restarts_while_faulted() -> None:
    sup = _sup(max_coil_on_s=0.01)
    cmd = CoilCommand()
    cmd.coil[0] = 1
    for _ in range(20):
        sup.check_command(cmd)
    assert sup.fault is Fault.COIL_DUTY
    sup.check_command(cmd)  # the controller still wants the coil: apply() forces it off
    sup.apply(cmd)
    assert cmd.coil == [0, 0, 0]
    assert sup.reset()  # the coil is off, so the cause is gone


# -- sensor faults the model lets us see (issue 10, defect 7) ------------------------------
def _controllers() -> list[FingerController]:
    """Three controllers; check_sensors reads their measured tilts, which ``_sensed`` sets
    from the exact inverse (the controllers themselves do not step)."""
    parts = (ControlConfig(), ReferenceConfig(), EstimatorConfig(), InputFilterConfig())
    return [FingerController(FINGER, *parts) for _ in range(3)]


def _sensed(sup: Supervisor, m: Measurement, fingers: list[FingerController], k: int) -> None:
    """One tick as the loop runs it: the schedule, the inverse, the sensor checks."""
    from hal.model.lvdt import ExactInverse  # noqa: PLC0415

    inverse = ExactInverse(FINGER.lever_arm_m, FINGER.joint_offset_m, 2)
    sup.check_schedule(k, 0.0)
    for f, fc in enumerate(fingers):
        z = [m.lvdt_m[3 * f + i] / FINGER.area_ratio for i in range(3)]
        fc.p1, fc.p2 = inverse.tilt(*z)
    sup.check_sensors(fingers, m)


@pytest.mark.parametrize("dt", [5e-4, 1e-3, 2e-3])
def test_a_differential_lvdt_offset_is_seen_as_a_jump(dt: float) -> None:
    """The issue's case: [1, -0.5, -0.5] mm on one finger held at 20 deg moved its measured
    alpha to 21.2 deg with no fault.  It is invisible in any one sample (it looks like a
    tilt), but no coil can move a finger 1.5 deg in one tick."""
    sup = Supervisor(SupervisorConfig(), dt, math.radians(35.0), FINGER)
    fingers = _controllers()
    for k in range(20):
        _sensed(sup, _measurement(20.0, 0.0, seq=k + 1), fingers, k)
    assert not sup.faulted
    m = _measurement(20.0, 0.0, seq=21)
    for i, offset_mm in enumerate((1.0, -0.5, -0.5)):
        m.lvdt_m[i] += offset_mm * 1e-3
    sup.check_measurement(m, True)
    assert not sup.faulted  # in range, consistent: a single sample cannot tell
    _sensed(sup, m, fingers, 20)
    assert sup.fault is Fault.MEASUREMENT_JUMP
    assert "finger 0" in sup.message
    assert math.degrees(math.hypot(fingers[0].p1, fingers[0].p2)) > 21.0  # what it would hold


def test_a_common_mode_offset_below_the_instant_check_is_seen_over_time() -> None:
    """0.3 mm on every LVDT of a finger: 0.9 mm of sum, inside the 2 mm instant check."""
    sup = Supervisor(SupervisorConfig(), DT, math.radians(35.0), FINGER)
    fingers = _controllers()
    ramp = 400  # the offset creeps in over 0.2 s: no jump
    for k in range(1000):
        m = _measurement(25.0, 40.0, seq=k + 1)
        for i in range(3):
            m.lvdt_m[6 + i] += 0.3e-3 * min(1.0, k / ramp)
        sup.check_measurement(m, True)
        _sensed(sup, m, fingers, k)
        if sup.faulted:
            break
    assert sup.fault is Fault.MEASUREMENT_INCONSISTENT
    assert "finger 2" in sup.message
    assert "common mode" in sup.message
