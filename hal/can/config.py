"""Configuration of the CAN link (``hal.can:``) and the checks of its bus budget.

The loop rate is ``control.rate_hz``, outside this section, so the checks that need it
are the functions ``budget_problems`` (for the top-level validation) and
``describe_budget`` (for ``gripperd check-config``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from hal.can.budget import BusBudget, bus_budget, frame_time_s
from hal.can.protocol import LAYOUTS, FrameSpec, Layout
from hal.keys import param

#: Fewest heartbeat periods a peer may stay silent before it counts as lost.
MIN_TIMEOUT_HEARTBEATS = 2
#: Fewest control periods the node's command timeout must span.
MIN_TIMEOUT_TICKS = 2


@dataclass(frozen=True, slots=True)
class CanConfig:
    """The CAN link to the gripper's electronics (backend 'can'); see docs/can-protocol.md.

    The bitrates are those the bus is configured with (SocketCAN: ``ip link set ...
    bitrate B dbitrate D``); gripperd uses them for the bus budget and for interfaces
    that set the bitrate themselves.
    """

    interface: str = param("socketcan", doc="python-can interface name (socketcan, virtual, ...)")
    channel: str = param("vcan0", doc="python-can channel (SocketCAN: the network interface)")
    bitrate: int = param(
        1_000_000, doc="Nominal (arbitration) bitrate", unit="bit/s", ge=10_000, le=1_000_000
    )
    data_bitrate: int = param(
        5_000_000,
        doc="CAN FD data-phase bitrate (layout 'fd' only)",
        unit="bit/s",
        ge=10_000,
        le=8_000_000,
    )
    layout: Layout = param(
        "classic",
        doc="Frames per tick: 'classic' (SYNC, 3 LVDT frames, COMMAND; 8-byte frames) or "
        "'fd' (CAN FD with bit-rate switching: SYNC, one 20-byte LVDT frame, COMMAND)",
    )
    heartbeat_period_s: float = param(
        0.1,
        doc="Period of gripperd's heartbeat frame (the node sends at the same period)",
        unit="s",
        ge=0.001,
        le=1,
    )
    node_timeout_s: float = param(
        0.3,
        doc="A peer whose heartbeat stays away this long is lost: gripperd faults "
        "(HEARTBEAT_TIMEOUT), the node drops its coils",
        unit="s",
        gt=0,
        le=5,
    )
    command_timeout_s: float = param(
        0.01,
        doc="The node drops its coils (IDLE, fault COMMAND_TIMEOUT, not latched) when no "
        "in-sequence COMMAND arrives for this long (the coils stay as commanded until then)",
        unit="s",
        gt=0,
        le=0.1,
    )
    max_bus_load: float = param(
        0.7,
        doc="Highest worst-case bus load (with bit stuffing) the configuration may need",
        unit="fraction",
        gt=0,
        le=1,
    )
    receive_own_messages: bool = param(
        False, doc="python-can: also receive the frames this bus sends (for tests)"
    )
    sequence_max_errors: int = param(
        5,
        doc="Signs of another sender (a frame on one's own identifier, a SYNC answered that "
        "was not sent, two different COMMANDs for one tick, a heartbeat whose SeqErrors rose) "
        "within sequence_window_ticks that latch SEQUENCE, on gripperd's side and on the "
        "node's (docs/can-protocol.md, Foreign senders)",
        ge=1,
        le=1000,
    )
    sequence_window_ticks: int = param(
        50,
        doc="Window of sequence_max_errors, in ticks (SYNCs: a late or stalled loop counts "
        "as one on time); the cause is gone after a whole window without one",
        unit="ticks",
        ge=1,
        le=100_000,
    )
    node_max_alpha_deg: float = param(
        40.0,
        doc="The node's own envelope: once the tilt it measures, or the tilt the finger "
        "would coast to with its coils off (from its rate, inertia and bending stiffness), "
        "passes this, it latches FAULT (ENVELOPE), whoever commands it; keep it beyond "
        "gripperd's (reference.max_alpha_deg + supervisor.envelope_margin_deg) and within "
        "the LVDTs' range",
        unit="deg",
        gt=0,
        le=85,
    )
    node_max_coil_on_s: float = param(
        1.0,
        doc="The node's own coil duty limit: a coil it holds on longer than this without a "
        "break latches its FAULT (COIL_DUTY); keep it above supervisor.max_coil_on_s",
        unit="s",
        gt=0,
        le=60,
    )

    @property
    def fd(self) -> bool:
        """Whether the bus must be opened in CAN FD mode."""
        return LAYOUTS[self.layout].fd

    def validate(self) -> list[tuple[str, str]]:
        """Rules between keys of this section: ``(key, message)`` pairs."""
        problems: list[tuple[str, str]] = []
        if self.node_timeout_s < MIN_TIMEOUT_HEARTBEATS * self.heartbeat_period_s:
            problems.append(
                (
                    "node_timeout_s",
                    f"{self.node_timeout_s:g} s is shorter than {MIN_TIMEOUT_HEARTBEATS} "
                    f"heartbeat periods ({MIN_TIMEOUT_HEARTBEATS * self.heartbeat_period_s:g}"
                    " s): one late heartbeat would be a fault",
                )
            )
        if self.sequence_window_ticks < self.sequence_max_errors:
            problems.append(
                (
                    "sequence_window_ticks",
                    f"{self.sequence_window_ticks} ticks hold fewer than sequence_max_errors "
                    f"({self.sequence_max_errors}): a foreign stream of one frame per tick "
                    "would never latch SEQUENCE",
                )
            )
        if self.layout == "fd" and self.data_bitrate < self.bitrate:
            problems.append(
                (
                    "data_bitrate",
                    f"{self.data_bitrate} bit/s is below the nominal bitrate "
                    f"({self.bitrate} bit/s)",
                )
            )
        return problems


def can_budget(can: CanConfig, rate_hz: float) -> BusBudget:
    """The worst-case bus budget of ``can`` at loop rate ``rate_hz`` [Hz]."""
    return bus_budget(
        can.layout,
        rate_hz,
        can.bitrate,
        can.data_bitrate,
        can.heartbeat_period_s,
        can.max_bus_load,
    )


def budget_problems(
    can: CanConfig, rate_hz: float, *, section: str = "hal.can"
) -> list[tuple[str, str]]:
    """The rules of ``can`` that need the loop rate ``rate_hz`` [Hz] (``control.rate_hz``).

    The worst-case bus load must stay within ``max_bus_load``, and the node's command
    timeout must span at least two control periods.  Keys are prefixed with ``section``.
    """
    problems: list[tuple[str, str]] = []
    b = can_budget(can, rate_hz)
    if not b.within_limit:
        problems.append((section, _over_budget(can, b)))
    min_timeout_s = MIN_TIMEOUT_TICKS / rate_hz
    if can.command_timeout_s < min_timeout_s:
        problems.append(
            (
                f"{section}.command_timeout_s",
                f"{can.command_timeout_s * 1e3:g} ms is shorter than {MIN_TIMEOUT_TICKS} "
                f"control periods at {rate_hz:g} Hz ({min_timeout_s * 1e3:g} ms)",
            )
        )
    return problems


def _over_budget(can: CanConfig, b: BusBudget) -> str:
    text = (
        f"worst-case bus load {b.load * 100:.1f} % at control.rate_hz {b.rate_hz:g} Hz "
        f"exceeds max_bus_load {b.limit * 100:g} %: layout {b.layout!r} at "
        f"{_rates(can)} takes {b.tick_s * 1e6:.1f} us per tick, heartbeats "
        f"{b.background_load * 100:.2f} %; at most {b.max_rate_hz:.0f} Hz fits"
    )
    if can.layout == "classic":
        fd = can_budget(_with_layout(can, "fd"), b.rate_hz)
        text += (
            f", layout 'fd' allows {fd.max_rate_hz:.0f} Hz at data_bitrate "
            f"{can.data_bitrate / 1e3:g} kbit/s"
        )
    return text


def describe_budget(can: CanConfig, rate_hz: float) -> list[str]:
    """Lines for ``gripperd check-config``: the link, the frames of a tick, the bus load."""
    b = can_budget(can, rate_hz)
    spec = LAYOUTS[can.layout]

    def us(frame: FrameSpec) -> str:
        return f"{frame_time_s(frame, can.bitrate, can.data_bitrate) * 1e6:.1f}"

    n_lvdt = len(spec.lvdt)
    lvdt = f"{n_lvdt} x LVDT {us(spec.lvdt[0])}" if n_lvdt > 1 else f"LVDT {us(spec.lvdt[0])}"
    verdict = "within" if b.within_limit else "EXCEEDS"
    return [
        f"can            {can.interface} {can.channel}, layout {can.layout}, {_rates(can)}",
        f"can tick       SYNC {us(spec.sync)} + {lvdt} + COMMAND {us(spec.command)} us = "
        f"{b.tick_s * 1e6:.1f} us worst case; measurement complete after "
        f"{b.measurement_s * 1e6:.1f} us + the node's response",
        f"can bus load   {b.load * 100:.1f} % at {rate_hz:g} Hz ({verdict} max_bus_load "
        f"{b.limit * 100:g} %; heartbeats {b.background_load * 100:.2f} %), "
        f"at most {b.max_rate_hz:.0f} Hz",
    ]


def _rates(can: CanConfig) -> str:
    if can.layout == "fd":
        return f"{can.bitrate / 1e3:g}/{can.data_bitrate / 1e3:g} kbit/s"
    return f"{can.bitrate / 1e3:g} kbit/s"


def _with_layout(can: CanConfig, layout: Layout) -> CanConfig:
    return replace(can, layout=layout)
