"""Opening a python-can bus from the ``hal.can`` section, with kernel receive filters.

Any python-can interface works (socketcan, virtual, pcan, kvaser, slcan, udp_multicast,
...).  Interfaces whose bitrate the operating system sets (SocketCAN: ``ip link set can0
type can bitrate ...``; the virtual buses have none) get no bitrate argument; the others
get ``bitrate`` and, for the FD layout, ``data_bitrate``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Final

import can

from hal.can.config import CanConfig
from hal.errors import GripperdError

#: Interfaces configured outside python-can (or without a bitrate at all).
_OS_CONFIGURED: Final = frozenset({"socketcan", "virtual", "udp_multicast", "socketcand"})


class BusOpenError(GripperdError):
    """The CAN interface could not be opened; the message says which and why."""


def bus_kwargs(cfg: CanConfig, receive_ids: Iterable[int]) -> dict[str, Any]:
    """The keyword arguments of ``can.Bus`` for ``cfg``, filtering on ``receive_ids``.

    The filters keep the order of ``receive_ids`` (the busiest first): python-can's
    software filtering (``virtual``, interfaces without kernel filters) tries them in
    turn for every frame.
    """
    kwargs: dict[str, Any] = {
        "interface": cfg.interface,
        "channel": cfg.channel,
        "fd": cfg.fd,
        "receive_own_messages": cfg.receive_own_messages,
        "can_filters": [
            {"can_id": int(i), "can_mask": 0x7FF, "extended": False}
            for i in dict.fromkeys(receive_ids)  # in the caller's order, once each
        ],
    }
    if cfg.interface not in _OS_CONFIGURED:
        kwargs["bitrate"] = cfg.bitrate
        if cfg.fd:
            kwargs["data_bitrate"] = cfg.data_bitrate
    return kwargs


def open_bus(cfg: CanConfig, receive_ids: Iterable[int]) -> can.BusABC:
    """Open the configured bus, receiving only ``receive_ids`` (kernel filters where the
    interface has them) plus error frames; raise ``BusOpenError`` with the reason."""
    kwargs = bus_kwargs(cfg, receive_ids)
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise BusOpenError(
            f"cannot open CAN interface {cfg.interface!r} channel {cfg.channel!r}: {exc}"
        ) from exc
