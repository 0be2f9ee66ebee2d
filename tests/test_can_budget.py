"""The CAN bus budget: frame lengths against published figures and against bit-level
stuffing of real frames, the load and rate limits, the configuration's refusal."""

from __future__ import annotations

import dataclasses

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gripperd.config.loader import load_text
from gripperd.errors import ConfigError
from hal.can import budget as b
from hal.can import protocol as p
from hal.can.config import CanConfig, budget_problems, describe_budget

# -- an independent reference: the bits of real frames, stuffed bit by bit ------------------


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def _crc15(bits: list[int]) -> int:
    crc = 0
    for bit in bits:
        nxt = bit ^ (crc >> 14 & 1)
        crc = crc << 1 & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def _stuff_count(bits: list[int], run: int = 0, level: int = -1) -> int:
    """Stuff bits a transmitter inserts into ``bits`` (a stuff bit counts in the next run)."""
    count = 0
    for bit in bits:
        run = run + 1 if bit == level else 1
        level = bit
        if run == 5:
            count += 1
            level, run = 1 - bit, 1
    return count


def _greedy_payload(head: list[int], n_bytes: int, run: int = 0, level: int = -1) -> bytes:
    """The payload that stuffs most after ``head``: each data bit repeats the line level."""
    for bit in head:
        run = run + 1 if bit == level else 1
        level = bit
        if run == 5:
            level, run = 1 - bit, 1
    out = []
    for _ in range(n_bytes):
        byte = 0
        for _ in range(8):
            bit = level
            byte = byte << 1 | bit
            run += 1
            if run == 5:
                level, run = 1 - bit, 1
        out.append(byte)
    return bytes(out)


def _classic_stuffed_bits(frame_id: int, data: bytes) -> int:
    head = [0, *_bits(frame_id, 11), 0, 0, 0, *_bits(len(data), 4)]  # SOF id RTR IDE r0 DLC
    body = head + [bit for byte in data for bit in _bits(byte, 8)]
    stuffed = body + _bits(_crc15(body), 15)
    return len(stuffed) + _stuff_count(stuffed) + 1 + 2 + 7 + 3  # CRC del, ACK, EOF, IFS


def _fd_arbitration(frame_id: int) -> list[int]:
    return [0, *_bits(frame_id, 11), 0, 0, 1, 0, 1]  # SOF id RRS IDE FDF res BRS


def _fd_data_stuff(esi: int, dlc: int, data: bytes) -> int:
    """Dynamic stuff bits after BRS (recessive, the run has length 1 there)."""
    bits = [esi, *_bits(dlc, 4)] + [bit for byte in data for bit in _bits(byte, 8)]
    return _stuff_count(bits, run=1, level=1)


# -- classic frames ----------------------------------------------------------------------------


def test_classic_8_bytes_published_figures() -> None:
    assert b.classic_frame_bits(8, stuffing=False) == 111
    assert b.classic_frame_bits(8) == 135
    assert round(1_000_000 / b.classic_frame_bits(8)) == 7407
    assert round(500_000 / b.classic_frame_bits(8)) == 3704


def test_classic_formula_by_hand() -> None:
    # 47 + 8n + floor((34 + 8n - 1) / 4)
    assert [b.classic_frame_bits(n) for n in range(9)] == [55, 65, 75, 85, 95, 105, 115, 125, 135]


@given(
    frame_id=st.integers(0, 0x7FF),
    data=st.binary(min_size=0, max_size=8),
)
def test_classic_worst_case_bounds_real_frames(frame_id: int, data: bytes) -> None:
    assert _classic_stuffed_bits(frame_id, data) <= b.classic_frame_bits(len(data))


@pytest.mark.slow
def test_classic_worst_case_is_nearly_reached() -> None:
    # Every id with the payload that repeats the line level (a stuff bit every four data
    # bits): the published bound ignores the fixed control bits and the CRC, which nobody
    # chooses, so it stays 4 bits (3 %) above the worst real frame.
    worst = max(
        _classic_stuffed_bits(i, _greedy_payload([0, *_bits(i, 11), 0, 0, 0, 1, 0, 0, 0], 8))
        for i in range(0x800)
    )
    assert worst == b.classic_frame_bits(8) - 4


# -- CAN FD frames -----------------------------------------------------------------------------


def test_fd_64_bytes_at_1_and_5_mbit_s() -> None:
    frame = p.FrameSpec("X", 0x100, 64, True, "NODE")
    worst_us = b.frame_time_s(frame, 1e6, 5e6) * 1e6
    best_us = b.frame_time_s(frame, 1e6, 5e6, stuffing=False) * 1e6
    assert 140.0 <= worst_us <= 170.0  # the figure usually quoted: roughly 140-170 us
    assert worst_us == pytest.approx(33 + 678 / 5)
    assert best_us == pytest.approx(30 + 549 / 5)  # 139.8 us: no dynamic stuff bit


def test_fd_bits_by_hand() -> None:
    # nominal 30 + 3 stuff; data 1 + 4 + 8n + 4 + CRC + fixed stuff + floor((5 + 8n) / 4)
    assert b.fd_frame_bits(1) == (33, 1 + 4 + 8 + 4 + 17 + 6 + 3)
    assert b.fd_frame_bits(16) == (33, 1 + 4 + 128 + 4 + 17 + 6 + 33)
    assert b.fd_frame_bits(20) == (33, 1 + 4 + 160 + 4 + 21 + 7 + 41)
    assert b.fd_frame_bits(20, stuffing=False) == (30, 1 + 4 + 160 + 4 + 21 + 7)


def test_fd_arbitration_stuff_bound_over_every_id() -> None:
    counts = [_stuff_count(_fd_arbitration(i)) for i in range(0x800)]
    assert max(counts) == b.FD_NOMINAL_STUFF_BITS  # reached, never exceeded


@pytest.mark.slow
@given(esi=st.integers(0, 1), data=st.binary(min_size=0, max_size=64))
def test_fd_data_stuff_bound_holds_for_real_payloads(esi: int, data: bytes) -> None:
    n = max(x for x in b.FD_LENGTHS if x <= len(data))
    data = data[:n]
    dlc = b.FD_LENGTHS.index(n)
    assert _fd_data_stuff(esi, dlc, data) <= (5 + 8 * n) // 4


def test_fd_data_stuff_bound_is_nearly_reached() -> None:
    for n in (1, 5, 20, 64):
        dlc = b.FD_LENGTHS.index(n)
        payload = _greedy_payload([1, *_bits(dlc, 4)], n, run=1, level=1)  # after BRS: ESI 1
        assert (5 + 8 * n) // 4 - 1 <= _fd_data_stuff(1, dlc, payload) <= (5 + 8 * n) // 4


def test_invalid_lengths_are_refused() -> None:
    with pytest.raises(ValueError, match=r"0\.\.8 bytes"):
        b.classic_frame_bits(9)
    with pytest.raises(ValueError, match="CAN FD frame carries one of"):
        b.fd_frame_bits(9)


def test_protocol_fd_lengths_are_valid_fd_lengths() -> None:
    assert all(f.length in b.FD_LENGTHS for f in p.FRAMES if f.fd)


# -- the budget of the layouts ------------------------------------------------------------------


def test_classic_at_1_khz_1_mbit_s() -> None:
    budget = b.bus_budget("classic", 1000.0, 1e6, 5e6, 0.1, 0.7)
    assert budget.tick_s == pytest.approx((65 + 3 * 135 + 105) * 1e-6)
    assert budget.measurement_s == pytest.approx((65 + 3 * 135) * 1e-6)
    assert budget.background_load == pytest.approx(2 * 95e-6 / 0.1)
    assert budget.load == pytest.approx(0.575 + 0.0019)
    assert budget.max_rate_hz == pytest.approx((0.7 - 0.0019) / 575e-6)  # 1214 Hz
    assert budget.within_limit


def test_fd_at_1_and_5_mbit_s() -> None:
    budget = b.bus_budget("fd", 2000.0, 1e6, 5e6, 0.1, 0.7)
    assert budget.tick_s == pytest.approx((41.6 + 80.6 + 49.6) * 1e-6)
    assert round(budget.max_rate_hz) == 4063
    assert budget.load == pytest.approx(0.0019 + 2000 * 171.8e-6)


def test_fd_without_bit_rate_switching_gains_little() -> None:
    fd = b.bus_budget("fd", 1000.0, 1e6, 1e6, 0.1, 0.7)
    classic = b.bus_budget("classic", 1000.0, 1e6, 1e6, 0.1, 0.7)
    assert classic.max_rate_hz < fd.max_rate_hz < 1.5 * classic.max_rate_hz


@pytest.mark.slow
@given(
    layout=st.sampled_from(["classic", "fd"]),
    bitrate=st.sampled_from([125e3, 250e3, 500e3, 1e6]),
    factor=st.sampled_from([1, 2, 4, 5, 8]),
    limit=st.floats(0.1, 1.0),
)
def test_the_load_at_the_max_rate_is_the_limit(
    layout: str, bitrate: float, factor: int, limit: float
) -> None:
    ref = b.bus_budget(layout, 1.0, bitrate, bitrate * factor, 0.1, limit)
    at_max = b.bus_budget(layout, ref.max_rate_hz, bitrate, bitrate * factor, 0.1, limit)
    assert at_max.load == pytest.approx(limit)
    half = b.bus_budget(layout, 500.0, bitrate / 2, bitrate * factor / 2, 0.1, limit)
    full = b.bus_budget(layout, 500.0, bitrate, bitrate * factor, 0.1, limit)
    assert half.load == pytest.approx(2 * full.load)


# -- the configuration --------------------------------------------------------------------------


def test_refusal_gives_the_numbers() -> None:
    (problem,) = budget_problems(CanConfig(), 2000.0)
    key, message = problem
    assert key == "hal.can"
    for figure in ("115.2 %", "2000 Hz", "70 %", "575.0 us per tick", "0.19 %", "1214 Hz"):
        assert figure in message
    assert "layout 'fd' allows 4063 Hz" in message


def test_limits_and_layouts_accepted_and_refused() -> None:
    assert budget_problems(CanConfig(), 1000.0) == []
    assert budget_problems(CanConfig(layout="fd"), 2000.0) == []
    assert budget_problems(CanConfig(layout="fd"), 4000.0) == []
    (problem,) = budget_problems(CanConfig(layout="fd"), 4100.0)
    assert "at most 4063 Hz fits" in problem[1]
    assert "layout 'fd' allows" not in problem[1]
    (problem,) = budget_problems(CanConfig(max_bus_load=0.5), 1000.0, section="can")
    assert problem[0] == "can"
    assert "57.7 %" in problem[1]
    assert "exceeds max_bus_load 50 %" in problem[1]
    assert budget_problems(CanConfig(bitrate=500_000), 600.0) == []
    assert budget_problems(CanConfig(bitrate=500_000), 700.0) != []


def test_command_timeout_must_span_two_ticks() -> None:
    can = CanConfig(layout="fd", command_timeout_s=0.0009)
    (problem,) = budget_problems(can, 2000.0)
    assert problem == (
        "hal.can.command_timeout_s",
        "0.9 ms is shorter than 2 control periods at 2000 Hz (1 ms)",
    )


def test_describe_budget() -> None:
    lines = describe_budget(CanConfig(), 1000.0)
    assert lines[0] == "can            socketcan vcan0, layout classic, 1000 kbit/s"
    assert "SYNC 65.0 + 3 x LVDT 135.0 + COMMAND 105.0 us = 575.0 us" in lines[1]
    assert "measurement complete after 470.0 us" in lines[1]
    assert "57.7 % at 1000 Hz (within max_bus_load 70 %" in lines[2]
    assert lines[2].endswith("at most 1214 Hz")
    fd = describe_budget(CanConfig(layout="fd"), 5000.0)
    assert "1000/5000 kbit/s" in fd[0]
    assert "SYNC 41.6 + LVDT 80.6 + COMMAND 49.6 us = 171.8 us" in fd[1]
    assert "EXCEEDS max_bus_load" in fd[2]


def test_section_rules() -> None:
    assert CanConfig().validate() == []
    assert CanConfig().fd is False
    assert CanConfig(layout="fd").fd is True
    (problem,) = CanConfig(node_timeout_s=0.15).validate()
    assert problem[0] == "node_timeout_s"
    assert "2 heartbeat periods (0.2 s)" in problem[1]
    (problem,) = CanConfig(layout="fd", data_bitrate=500_000).validate()
    assert problem[0] == "data_bitrate"
    assert CanConfig(layout="classic", data_bitrate=500_000).validate() == []


def test_section_loads_from_yaml_with_bounds() -> None:
    can = load_text(CanConfig, "layout: fd\nbitrate: 500000\ndata_bitrate: 2000000\n", "t.yaml")
    assert can == dataclasses.replace(
        CanConfig(), layout="fd", bitrate=500_000, data_bitrate=2_000_000
    )
    with pytest.raises(ConfigError) as info:
        load_text(CanConfig, "layout: xl\nmax_bus_load: 1.5\nnode_timeout_s: 0.1\n", "t.yaml")
    assert [str(x) for x in info.value.problems] == [
        "t.yaml:1: layout: must be one of 'classic', 'fd', got 'xl'",
        "t.yaml:2: max_bus_load: must be <= 1, got 1.5",
        "t.yaml:3: node_timeout_s: 0.1 s is shorter than 2 heartbeat periods (0.2 s): "
        "one late heartbeat would be a fault",
    ]
