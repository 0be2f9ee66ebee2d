"""The wire protocol: the DBC (read by cantools) and hal.can agree, both ways.

cantools is the independent reference: whatever the precompiled ``struct`` codec packs,
cantools must decode to the same values from ``config/gripper.dbc``, and whatever
cantools encodes from the DBC, the codec must decode.
"""

from __future__ import annotations

import functools
import itertools
import math
from pathlib import Path
from typing import Any

import cantools
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hal.can import protocol as p
from hal.can.codec import (
    EvidenceWindow,
    FrameError,
    SeqStatus,
    SequenceTracker,
    decode_command,
    decode_estop,
    decode_heartbeat,
    decode_lvdt_all,
    decode_lvdt_finger,
    decode_sync,
    encode_command,
    encode_estop,
    encode_heartbeat,
    encode_lvdt_all,
    encode_lvdt_finger,
    encode_sync,
    fault_name,
    seq_age,
    status_invalid,
    status_state,
    to_counts,
)
from hal.model.params import FingerParams
from hal.types import CoilCommand, Measurement

DBC = Path(__file__).resolve().parent.parent / "config" / "gripper.dbc"
COUNTS_PER_M = FingerParams().lvdt_counts_per_m
M_PER_COUNT = 1.0 / COUNTS_PER_M

seqs = st.integers(0, 255)
states = st.sampled_from(list(p.NodeState))
faults = st.sampled_from(list(p.FaultCode))
valid_counts = st.integers(-p.LVDT_MAX_COUNTS, p.LVDT_MAX_COUNTS)
any_counts = st.one_of(valid_counts, st.just(p.LVDT_INVALID))


@functools.cache
def _db() -> Any:
    """The DBC, loaded once (hypothesis examples cannot take function-scoped fixtures)."""
    return cantools.database.load_file(DBC, strict=True)


@pytest.fixture
def db() -> Any:
    return _db()


def _raw(db: Any, frame_id: int, data: bytes) -> dict[str, Any]:
    return dict(db.decode_message(frame_id, data, decode_choices=False, scaling=False))


def _command(coil: list[int], force: list[float]) -> CoilCommand:
    cmd = CoilCommand()
    cmd.coil[:] = coil
    cmd.force_fraction[:] = force
    return cmd


# -- the DBC and protocol.py describe the same frames -----------------------------------------


def test_dbc_has_exactly_the_protocol_frames(db: Any) -> None:
    assert sorted(m.frame_id for m in db.messages) == [f.frame_id for f in p.FRAMES]
    for frame in p.FRAMES:
        msg = db.get_message_by_frame_id(frame.frame_id)
        assert msg.name == frame.name == p.FrameId(frame.frame_id).name
        assert msg.length == frame.length
        assert msg.is_fd == frame.fd
        assert not msg.is_extended_frame
        assert msg.senders == [frame.sender]


def test_fd_frames_switch_bit_rate(db: Any) -> None:
    for frame in p.FRAMES:
        attrs = db.get_message_by_frame_id(frame.frame_id).dbc.attributes
        if frame.fd:
            assert attrs["CANFD_BRS"].value == 1
        assert ("VFrameFormat" in attrs) == frame.fd


def test_priorities_estop_sync_command_lvdt_heartbeat() -> None:
    order = [
        (p.ESTOP_GRIPPERD, p.ESTOP_NODE),
        (p.SYNC, p.SYNC_FD),
        (p.COMMAND, p.COMMAND_FD),
        (p.LVDT_F0, p.LVDT_F1, p.LVDT_F2, p.LVDT_FD),
        p.HEARTBEATS,
    ]
    for higher, lower in itertools.pairwise(order):
        assert max(f.frame_id for f in higher) < min(f.frame_id for f in lower)


def test_layouts() -> None:
    assert [f.name for f in p.CLASSIC.per_tick] == [
        "SYNC",
        "LVDT_F0",
        "LVDT_F1",
        "LVDT_F2",
        "COMMAND",
    ]
    assert [f.name for f in p.FD.per_tick] == ["SYNC_FD", "LVDT_FD", "COMMAND_FD"]
    assert all(not f.fd for f in p.CLASSIC.per_tick)
    assert all(f.fd for f in p.FD.per_tick)
    assert all(f.length <= 8 for f in p.FRAMES if not f.fd)


def _table(db: Any, frame: str, signal: str) -> dict[int, str]:
    choices = db.get_message_by_name(frame).get_signal_by_name(signal).choices
    return {int(k): str(v) for k, v in choices.items()}


def test_enumerations_match_the_dbc_value_tables(db: Any) -> None:
    states = {s.value: s.name for s in p.NodeState}
    fault_codes = {f.value: f.name for f in p.FaultCode}
    actions = {a.value: a.name for a in p.EStopAction}
    assert {k: dict(v) for k, v in db.dbc.value_tables.items()} == {
        "NodeState": states,
        "FaultCode": fault_codes,
        "Coil": {0: "NONE", 1: "COIL_1", 2: "COIL_2", 3: "COIL_3"},
        "EStopAction": actions,
    }
    for frame in ("HEARTBEAT_GRIPPERD", "HEARTBEAT_NODE"):
        assert _table(db, frame, "State") == states
        assert _table(db, frame, "Fault") == fault_codes
    for frame in ("ESTOP_GRIPPERD", "ESTOP_NODE"):
        assert _table(db, frame, "Action") == actions
        assert _table(db, frame, "Fault") == fault_codes
    for frame in ("LVDT_F0", "LVDT_F1", "LVDT_F2", "LVDT_FD"):
        assert _table(db, frame, "NodeState") == states


def test_dbc_lvdt_scale_is_the_default_sensitivity(db: Any) -> None:
    for msg in db.messages:
        for sig in msg.signals:
            if "_Lvdt" in sig.name:
                assert sig.unit == "m"
                assert sig.scale == pytest.approx(M_PER_COUNT, rel=1e-12)
                assert sig.is_signed
                assert sig.length == 16
                assert dict(sig.choices) == {p.LVDT_INVALID: "INVALID"}


# -- codec against cantools, both ways ---------------------------------------------------------


@pytest.mark.slow
@given(seq=st.integers(0, 10_000))
def test_sync(seq: int) -> None:
    db = _db()
    for frame in (p.SYNC, p.SYNC_FD):
        data = encode_sync(seq)
        assert _raw(db, frame.frame_id, data) == {"Seq": seq % 256}
        assert decode_sync(db.encode_message(frame.frame_id, {"Seq": seq % 256})) == seq % 256


@pytest.mark.slow
@given(
    seq=seqs,
    coil=st.lists(st.integers(0, 3), min_size=3, max_size=3),
    force=st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3),
)
def test_command_encode_is_what_cantools_decodes(
    seq: int, coil: list[int], force: list[float]
) -> None:
    db = _db()
    data = encode_command(seq, _command(coil, force))
    for frame in (p.COMMAND, p.COMMAND_FD):
        raw = _raw(db, frame.frame_id, data)
        phys = db.decode_message(frame.frame_id, data, decode_choices=False)
        assert raw["Seq"] == seq
        for f in range(3):
            assert raw[f"F{f}_Coil"] == coil[f]
            assert abs(raw[f"F{f}_Force"] - force[f] * 255) <= 0.5
            assert phys[f"F{f}_Force"] == pytest.approx(force[f] * 100, abs=100 / 255 / 2 + 1e-9)


@pytest.mark.slow
@given(
    seq=seqs,
    coil=st.lists(st.integers(0, 3), min_size=3, max_size=3),
    level=st.lists(st.integers(0, 255), min_size=3, max_size=3),
)
def test_command_cantools_encode_is_what_codec_decodes(
    seq: int, coil: list[int], level: list[int]
) -> None:
    db = _db()
    values = {"Seq": seq}
    for f in range(3):
        values[f"F{f}_Coil"] = coil[f]
        values[f"F{f}_Force"] = level[f]
    data = db.encode_message(p.COMMAND.frame_id, values, scaling=False)
    out = CoilCommand()
    assert decode_command(data, out) == seq
    assert out.coil == coil
    assert out.force_fraction == [x / 255 for x in level]
    assert encode_command(seq, out) == data  # and back, bit for bit


@pytest.mark.slow
@given(seq=seqs, state=states, counts=st.lists(valid_counts, min_size=9, max_size=9))
def test_lvdt_finger_both_ways(seq: int, state: p.NodeState, counts: list[int]) -> None:
    db = _db()
    lvdt_m = [c * M_PER_COUNT for c in counts]
    out = Measurement()
    for f, frame in enumerate(p.CLASSIC.lvdt):
        data = encode_lvdt_finger(seq, state, f, lvdt_m, COUNTS_PER_M)
        raw = _raw(db, frame.frame_id, data)
        assert [raw[f"F{f}_Lvdt{i}"] for i in range(3)] == counts[3 * f : 3 * f + 3]
        assert (raw["Seq"], raw["NodeState"], raw["LvdtInvalid"]) == (seq, state, 0)
        phys = db.decode_message(frame.frame_id, data)
        assert phys[f"F{f}_Lvdt0"] == pytest.approx(lvdt_m[3 * f], abs=1e-12)
        assert phys["NodeState"] == state.name
        back = db.encode_message(frame.frame_id, raw, scaling=False)
        assert back == data
        s, status = decode_lvdt_finger(back, f, out, M_PER_COUNT)
        assert (s, status_state(status), status_invalid(status)) == (seq, state, False)
    assert out.lvdt_m == lvdt_m  # exact: the sim's quantised readings pass unchanged


@pytest.mark.slow
@given(seq=seqs, state=states, counts=st.lists(valid_counts, min_size=9, max_size=9))
def test_lvdt_fd_both_ways(seq: int, state: p.NodeState, counts: list[int]) -> None:
    db = _db()
    lvdt_m = [c * M_PER_COUNT for c in counts]
    data = encode_lvdt_all(seq, state, lvdt_m, COUNTS_PER_M)
    assert len(data) == p.LVDT_FD.length
    raw = _raw(db, p.LVDT_FD.frame_id, data)
    assert [raw[f"F{k // 3}_Lvdt{k % 3}"] for k in range(9)] == counts
    assert (raw["Seq"], raw["NodeState"], raw["LvdtInvalid"]) == (seq, state, 0)
    back = db.encode_message(p.LVDT_FD.frame_id, raw, scaling=False)
    assert back == data
    out = Measurement()
    s, status = decode_lvdt_all(back, out, M_PER_COUNT)
    assert (s, status_state(status), status_invalid(status)) == (seq, state, False)
    assert out.lvdt_m == lvdt_m


@pytest.mark.slow
@given(counts=st.lists(any_counts, min_size=9, max_size=9), state=states)
def test_invalid_readings_set_the_flag_and_a_flagged_frame_is_all_nan(
    counts: list[int], state: p.NodeState
) -> None:
    db = _db()
    lvdt_m = [math.nan if c == p.LVDT_INVALID else c * M_PER_COUNT for c in counts]
    out_fd, out_classic = Measurement(), Measurement()
    _, status = decode_lvdt_all(
        encode_lvdt_all(7, state, lvdt_m, COUNTS_PER_M), out_fd, M_PER_COUNT
    )
    any_invalid = p.LVDT_INVALID in counts
    assert status_invalid(status) == any_invalid
    assert status_state(status) == state
    for k in range(9):  # the FD frame flagged: no reading of it is a measurement
        assert math.isnan(out_fd.lvdt_m[k]) == any_invalid
        if not any_invalid:
            assert out_fd.lvdt_m[k] == counts[k] * M_PER_COUNT
    for f in range(3):
        data = encode_lvdt_finger(7, state, f, lvdt_m, COUNTS_PER_M)
        decoded = db.decode_message(p.CLASSIC.lvdt[f].frame_id, data)
        for i in range(3):
            invalid = counts[3 * f + i] == p.LVDT_INVALID
            assert (decoded[f"F{f}_Lvdt{i}"] == "INVALID") == invalid
        _, status = decode_lvdt_finger(data, f, out_classic, M_PER_COUNT)
        finger_invalid = p.LVDT_INVALID in counts[3 * f : 3 * f + 3]
        assert status_invalid(status) == finger_invalid
        for i in range(3):
            assert math.isnan(out_classic.lvdt_m[3 * f + i]) == finger_invalid


@pytest.mark.slow
@given(seq=seqs, state=states, counts=st.lists(valid_counts, min_size=9, max_size=9))
def test_a_frame_flagged_invalid_is_no_measurement_whatever_its_readings(
    seq: int, state: p.NodeState, counts: list[int]
) -> None:
    """The flag alone (readings that look valid) makes the frame's readings NaN."""
    db = _db()
    out = Measurement()
    for f, frame in enumerate(p.CLASSIC.lvdt):
        values = {f"F{f}_Lvdt{i}": counts[3 * f + i] for i in range(3)}
        values |= {"Seq": seq, "LvdtInvalid": 1, "NodeState": int(state)}
        data = db.encode_message(frame.frame_id, values, scaling=False)
        s, status = decode_lvdt_finger(data, f, out, M_PER_COUNT)
        assert (s, status_state(status), status_invalid(status)) == (seq, state, True)
        assert all(math.isnan(x) for x in out.lvdt_m[3 * f : 3 * f + 3])
    values = {f"F{k // 3}_Lvdt{k % 3}": counts[k] for k in range(9)}
    values |= {"Seq": seq, "LvdtInvalid": 1, "NodeState": int(state)}
    data = db.encode_message(p.LVDT_FD.frame_id, values, scaling=False)
    out = Measurement()
    assert decode_lvdt_all(data, out, M_PER_COUNT)[0] == seq
    assert all(math.isnan(x) for x in out.lvdt_m)


def test_decoder_flags_a_sentinel_the_node_did_not_flag() -> None:
    data = bytes([0x00, 0x80, 0, 0, 0, 0, 5, p.NodeState.ACTIVE << 4])  # flag bit clear
    out = Measurement()
    seq, status = decode_lvdt_finger(data, 1, out, M_PER_COUNT)
    assert seq == 5
    assert status_invalid(status)
    assert status_state(status) == p.NodeState.ACTIVE
    assert all(math.isnan(x) for x in out.lvdt_m[3:6])


def test_counts_saturate_to_invalid() -> None:
    assert to_counts(0.016383, COUNTS_PER_M) == 32766
    assert to_counts(32767.4 * M_PER_COUNT, COUNTS_PER_M) == 32767
    assert to_counts(32767.6 * M_PER_COUNT, COUNTS_PER_M) == p.LVDT_INVALID
    assert to_counts(-0.02, COUNTS_PER_M) == p.LVDT_INVALID
    assert to_counts(math.nan, COUNTS_PER_M) == p.LVDT_INVALID
    assert to_counts(-2.5 * M_PER_COUNT, COUNTS_PER_M) == -2


@pytest.mark.slow
@given(state=states, fault=faults, counter=st.integers(0, 1000), errors=st.integers(0, 1000))
def test_heartbeat_both_ways(
    state: p.NodeState, fault: p.FaultCode, counter: int, errors: int
) -> None:
    db = _db()
    data = encode_heartbeat(state, fault, counter, errors)
    for frame in p.HEARTBEATS:
        decoded = db.decode_message(frame.frame_id, data)
        assert decoded["State"] == state.name
        assert decoded["Fault"] == fault.name
        assert (decoded["Counter"], decoded["SeqErrors"]) == (counter % 256, errors % 256)
        back = db.encode_message(frame.frame_id, decoded)
        hb = decode_heartbeat(back)
        assert hb.state is state
        assert tuple(hb) == (state, fault, counter % 256, errors % 256)


@pytest.mark.slow
@given(
    action=st.sampled_from(list(p.EStopAction)),
    fault=faults,
    counter=st.integers(0, 999),
    challenge=st.integers(0, 999),
)
def test_estop_both_ways(
    action: p.EStopAction, fault: p.FaultCode, counter: int, challenge: int
) -> None:
    db = _db()
    data = encode_estop(action, fault, counter, challenge)
    assert len(data) == p.ESTOP_LENGTH
    for frame in (p.ESTOP_GRIPPERD, p.ESTOP_NODE):
        decoded = db.decode_message(frame.frame_id, data)
        assert (decoded["Action"], decoded["Fault"]) == (action.name, fault.name)
        assert (decoded["Counter"], decoded["Challenge"]) == (counter % 256, challenge % 256)
        assert decode_estop(db.encode_message(frame.frame_id, decoded)) == (
            action,
            fault,
            counter % 256,
            challenge % 256,
        )


def test_a_three_byte_estop_of_the_first_protocol_version_is_malformed() -> None:
    with pytest.raises(FrameError, match="ESTOP payload must be 4 bytes, got 3"):
        decode_estop(bytes([p.EStopAction.CLEAR, 0, 1]))


def test_unknown_fault_code_is_kept() -> None:
    hb = decode_heartbeat(bytes([p.NodeState.FAULT, 200, 1, 0]))
    assert hb.fault == 200
    assert fault_name(hb.fault) == "UNKNOWN_200"
    assert fault_name(p.FaultCode.LEAK) == "LEAK"


@pytest.mark.parametrize(
    ("coil", "force"),
    [
        ([4, 0, 0], [1.0] * 3),
        ([0, -1, 0], [1.0] * 3),
        ([1, 2, 3], [1.01, 0, 0]),
        ([1, 2, 3], [0, math.nan, 0]),
        ([1, 2, 3], [0, 0, -0.1]),
    ],
)
def test_encode_command_refuses_what_the_frame_cannot_carry(
    coil: list[int], force: list[float]
) -> None:
    with pytest.raises(FrameError, match=r"coil must be 0\.\.3"):
        encode_command(0, _command(coil, force))


def test_decoders_refuse_wrong_lengths_and_values() -> None:
    m, cmd = Measurement(), CoilCommand()
    with pytest.raises(FrameError, match="LVDT payload must be 8 bytes, got 7"):
        decode_lvdt_finger(bytes(7), 0, m, M_PER_COUNT)
    with pytest.raises(FrameError, match="LVDT_FD payload must be 20 bytes, got 24"):
        decode_lvdt_all(bytes(24), m, M_PER_COUNT)
    with pytest.raises(FrameError, match="COMMAND payload must be 5 bytes"):
        decode_command(bytes(8), cmd)
    with pytest.raises(FrameError, match="reserved coil bits"):
        decode_command(bytes([0, 0x40, 0, 0, 0]), cmd)
    with pytest.raises(FrameError, match="SYNC payload must be 1 bytes"):
        decode_sync(b"")
    with pytest.raises(FrameError, match="unknown node state 9"):
        decode_heartbeat(bytes([9, 0, 0, 0]))
    with pytest.raises(FrameError, match="unknown action 2"):
        decode_estop(bytes([2, 0, 0, 0]))
    with pytest.raises(FrameError, match=r"fault code must be 0\.\.255"):
        encode_heartbeat(p.NodeState.IDLE, 256, 0)


def test_encode_sync_allocates_nothing() -> None:
    assert encode_sync(3) is encode_sync(259)


# -- sequence counters ---------------------------------------------------------------------------


def test_sequence_tracker_classifies() -> None:
    t = SequenceTracker()
    assert t.classify(10) is SeqStatus.OK  # the first one is the reference
    assert t.classify(11) is SeqStatus.OK
    assert t.classify(11) is SeqStatus.REPEATED
    assert t.classify(14) is SeqStatus.LOST
    assert t.missed == 2
    assert t.classify(12) is SeqStatus.STALE  # older than the last accepted (14)
    assert t.last == 14
    assert t.classify(15) is SeqStatus.OK
    assert t.missed == 0
    assert (t.lost_total, t.stale_total, t.repeated_total) == (2, 1, 1)


def test_sequence_tracker_wraps_at_255() -> None:
    t = SequenceTracker()
    t.classify(254)
    assert t.classify(255) is SeqStatus.OK
    assert t.classify(0) is SeqStatus.OK
    assert t.classify(255) is SeqStatus.STALE
    assert t.classify(3) is SeqStatus.LOST
    assert t.missed == 2  # 1 and 2
    t.reset()
    t.classify(250)
    assert t.classify(4) is SeqStatus.LOST  # 251..255, 0..3
    assert t.missed == 9


@pytest.mark.slow
@given(last=seqs, step=st.integers(0, 255))
def test_sequence_tracker_rule(last: int, step: int) -> None:
    t = SequenceTracker()
    t.classify(last)
    status = t.classify((last + step) % 256)
    if step == 0:
        assert status is SeqStatus.REPEATED
    elif step == 1:
        assert status is SeqStatus.OK
    elif step <= 128:
        assert status is SeqStatus.LOST
        assert t.missed == step - 1
    else:
        assert status is SeqStatus.STALE
        assert seq_age(last, (last + step) % 256) == 256 - step
    accepted = status not in (SeqStatus.REPEATED, SeqStatus.STALE)
    assert t.last == (last + step if accepted else last) % 256


def test_sender_restart_resyncs_after_three_counting_frames() -> None:
    t = SequenceTracker(resync_after=3)
    for s in range(100, 121):
        t.classify(s)
    assert t.classify(0) is SeqStatus.STALE  # the node rebooted and counts from 0
    assert t.classify(1) is SeqStatus.STALE
    assert t.classify(2) is SeqStatus.RESYNC
    assert t.classify(3) is SeqStatus.OK
    assert t.resync_total == 1


@pytest.mark.parametrize("ahead", [2, 3])
def test_a_stream_overtaken_by_a_stray_counter_resyncs_when_it_reaches_it(ahead: int) -> None:
    """A stray frame ``ahead`` of the live counter: the live stream, stale after it, must
    not read REPEATED when it reaches the stray's value (a forged heartbeat at live + 3
    kept the real ones out for four periods and timed the watchdog out)."""
    t = SequenceTracker(resync_after=3)
    t.classify(10)
    assert t.classify(10 + ahead) is SeqStatus.LOST  # the stray
    verdicts = [t.classify(s) for s in range(11, 11 + ahead)]
    assert SeqStatus.REPEATED not in verdicts
    assert verdicts[-1] is (SeqStatus.RESYNC if ahead == 3 else SeqStatus.STALE)
    assert t.classify(11 + ahead) is SeqStatus.OK
    assert t.last == 11 + ahead


def test_scattered_stale_frames_do_not_resync() -> None:
    t = SequenceTracker(resync_after=3)
    t.classify(120)
    for s in (5, 9, 3, 7, 40, 2):
        assert t.classify(s) is SeqStatus.STALE
    assert t.last == 120


def test_a_frozen_counter_is_never_accepted() -> None:
    t = SequenceTracker()
    t.classify(42)
    assert all(t.classify(42) is SeqStatus.REPEATED for _ in range(1000))


def test_seq_age() -> None:
    assert seq_age(5, 5) == 0
    assert seq_age(5, 4) == 1
    assert seq_age(0, 255) == 1
    assert seq_age(1, 254) == 3


# -- evidence of foreign senders -----------------------------------------------------------------


def test_evidence_window_trips_on_max_events_within_the_window() -> None:
    w = EvidenceWindow(max_events=3, window=10)  # ticks
    assert not w.add(100)
    assert not w.add(101)
    assert not w.add(120)  # the first is 20 ticks old: only two within the window
    assert not w.add(125)
    assert w.add(129)  # 120, 125, 129
    assert w.active(130)
    assert w.add(130)
    assert w.active(139)  # 9 ticks after the last event: still held
    assert not w.active(140)  # a whole window without one: the cause is gone
    assert not w.tripped
    assert w.total == 6


def test_evidence_window_counts_several_events_at_once_and_resets() -> None:
    w = EvidenceWindow(max_events=5, window=50)
    assert not w.add(1, 4)
    assert w.add(1, 1)
    w.reset()
    assert not w.active(1)
    assert not w.add(1, 0)  # nothing happened
    assert w.add(2, 200)  # more than the ring holds at once
    assert w.total == 205


def test_evidence_window_of_one_event_trips_on_the_first() -> None:
    w = EvidenceWindow(max_events=1, window=1)
    assert w.add(0)
    with pytest.raises(ValueError, match="max_events"):
        EvidenceWindow(0, 1)
    with pytest.raises(ValueError, match="window"):
        EvidenceWindow(1, 0)
