"""The CAN bus budget: worst-case frame durations, bus load of a layout, highest loop rate.

Every bit on the wire counts, inter-frame space and worst-case bit stuffing included;
e-stops, error frames and retransmissions are left to the load limit's margin.  The
derivation: docs/can-protocol.md, *Bus budget*.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from hal.can.protocol import HEARTBEATS, LAYOUTS, FrameSpec, LayoutSpec

CLASSIC_MAX_LENGTH: Final = 8
#: Bits of a classic base frame besides its data: SOF, id 11, RTR, IDE, r0, DLC 4, CRC 15,
#: CRC delimiter, ACK slot and delimiter, EOF 7, intermission 3.
CLASSIC_OVERHEAD_BITS: Final = 47
#: Of these, the bits under bit stuffing (SOF to the end of the CRC), besides the data.
CLASSIC_STUFFED_BITS: Final = 34

#: The payload lengths a CAN FD frame can have [bytes].
FD_LENGTHS: Final = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
#: Bits of a CAN FD base frame at the nominal bitrate: SOF, id 11, RRS, IDE, FDF, res,
#: BRS, then CRC delimiter, ACK slot and delimiter, EOF 7, intermission 3.
FD_NOMINAL_BITS: Final = 30
#: Most dynamic stuff bits before BRS: only SOF, the id and RRS/IDE can form runs
#: (FDF, res, BRS alternate), 14 bits, hence stuff bits after bits 5, 9 and 13 at most.
FD_NOMINAL_STUFF_BITS: Final = 3
#: Data-phase bits besides data and CRC: ESI, DLC 4, stuff count (3 bits + parity).
FD_DATA_OVERHEAD_BITS: Final = 9
#: Payload length above which CAN FD uses the 21-bit CRC (else 17 bits).
FD_CRC17_MAX_LENGTH: Final = 16


def classic_frame_bits(n_bytes: int, *, stuffing: bool = True) -> int:
    """Bits of a classic 11-bit-id frame with ``n_bytes`` of data, worst-case stuffing."""
    if not 0 <= n_bytes <= CLASSIC_MAX_LENGTH:
        raise ValueError(f"a classic CAN frame carries 0..8 bytes, got {n_bytes}")
    data = 8 * n_bytes
    stuff = (CLASSIC_STUFFED_BITS + data - 1) // 4 if stuffing else 0
    return CLASSIC_OVERHEAD_BITS + data + stuff


def fd_frame_bits(n_bytes: int, *, stuffing: bool = True) -> tuple[int, int]:
    """(nominal-rate bits, data-rate bits) of a CAN FD 11-bit-id frame with bit-rate switching.

    Worst-case dynamic stuffing when ``stuffing``; the CRC field's fixed stuff bits are
    always counted.
    """
    if n_bytes not in FD_LENGTHS:
        raise ValueError(f"a CAN FD frame carries one of {FD_LENGTHS} bytes, got {n_bytes}")
    data = 8 * n_bytes
    crc, fixed_stuff = (17, 6) if n_bytes <= FD_CRC17_MAX_LENGTH else (21, 7)
    nominal = FD_NOMINAL_BITS + (FD_NOMINAL_STUFF_BITS if stuffing else 0)
    data_phase = FD_DATA_OVERHEAD_BITS + data + crc + fixed_stuff
    if stuffing:
        data_phase += (5 + data) // 4  # the run after BRS starts at length 1
    return nominal, data_phase


def frame_time_s(
    frame: FrameSpec, bitrate_bps: float, data_bitrate_bps: float, *, stuffing: bool = True
) -> float:
    """Worst-case duration [s] of ``frame`` on the wire (``data_bitrate_bps`` for FD only)."""
    if frame.fd:
        nominal, data = fd_frame_bits(frame.length, stuffing=stuffing)
        return nominal / bitrate_bps + data / data_bitrate_bps
    return classic_frame_bits(frame.length, stuffing=stuffing) / bitrate_bps


@dataclass(frozen=True, slots=True)
class BusBudget:
    """The worst-case bus budget of one configuration.

    ``tick_s``: bus time of one tick's frames [s]; ``measurement_s``: of its SYNC and
    LVDT frames, the earliest a tick's measurement can be complete [s] (plus the node's
    response time); ``background_load``: heartbeats' share of the bus; ``load``: the whole
    worst-case share at ``rate_hz``; ``max_rate_hz``: the highest loop rate within
    ``limit``.
    """

    layout: str
    rate_hz: float
    bitrate_bps: float
    data_bitrate_bps: float
    limit: float
    tick_s: float
    measurement_s: float
    background_load: float
    load: float
    max_rate_hz: float

    @property
    def within_limit(self) -> bool:
        return self.load <= self.limit


def tick_time_s(layout: LayoutSpec, bitrate_bps: float, data_bitrate_bps: float) -> float:
    """Worst-case bus time [s] of one tick's frames."""
    return sum(frame_time_s(f, bitrate_bps, data_bitrate_bps) for f in layout.per_tick)


def background_load(bitrate_bps: float, heartbeat_period_s: float) -> float:
    """Share of the bus taken by both heartbeats (classic frames)."""
    busy_s = sum(frame_time_s(f, bitrate_bps, bitrate_bps) for f in HEARTBEATS)
    return busy_s / heartbeat_period_s


def bus_budget(
    layout: str | LayoutSpec,
    rate_hz: float,
    bitrate_bps: float,
    data_bitrate_bps: float,
    heartbeat_period_s: float,
    limit: float,
) -> BusBudget:
    """The worst-case budget of ``layout`` at loop rate ``rate_hz`` [Hz]."""
    spec = LAYOUTS[layout] if isinstance(layout, str) else layout
    if not (rate_hz > 0.0 and bitrate_bps > 0.0 and data_bitrate_bps > 0.0):
        raise ValueError("rate and bitrates must be > 0")
    tick = tick_time_s(spec, bitrate_bps, data_bitrate_bps)
    measurement = sum(
        frame_time_s(f, bitrate_bps, data_bitrate_bps) for f in (spec.sync, *spec.lvdt)
    )
    background = background_load(bitrate_bps, heartbeat_period_s)
    return BusBudget(
        layout=spec.name,
        rate_hz=rate_hz,
        bitrate_bps=bitrate_bps,
        data_bitrate_bps=data_bitrate_bps,
        limit=limit,
        tick_s=tick,
        measurement_s=measurement,
        background_load=background,
        load=background + rate_hz * tick,
        max_rate_hz=max(0.0, (limit - background) / tick),
    )
