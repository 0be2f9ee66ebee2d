"""Physical channels to bellows and back: the maps and LVDT calibration of ``fingers:``.

``correct`` turns the nine physical LVDT readings of a ``Measurement`` into each
bellow's calibrated displacement, ``z[b] = gain[b] sign[b] raw[lvdt_channel[b]] -
offset[b]``; ``to_physical`` turns a command on bellows into one on physical coil
channels.  Applied once, by the control tick, between the backend and everything above
it (controller, supervisor, recordings).  docs/commissioning.md.
"""

from __future__ import annotations

from collections.abc import Sequence

from hal.model.fingers import FingerSetup
from hal.types import COILS_PER_FINGER, N_FINGERS, CoilCommand, Measurement


class ChannelMap:
    """The channel maps and LVDT calibration of the three fingers (``FingerSetup``)."""

    __slots__ = ("_coil_channel", "_lvdt_index", "_offset", "_scale")

    def __init__(self, setups: Sequence[FingerSetup]) -> None:
        if len(setups) != N_FINGERS:
            raise ValueError(f"need {N_FINGERS} finger setups, got {len(setups)}")
        lvdt_index: list[int] = []
        scale: list[float] = []
        offset: list[float] = []
        coil_channel = [0] * (N_FINGERS * (COILS_PER_FINGER + 1))
        for f, s in enumerate(setups):
            for b in range(COILS_PER_FINGER):
                lvdt_index.append(COILS_PER_FINGER * f + s.lvdt_channels[b] - 1)
                scale.append(float(s.lvdt_gain[b]) * float(s.lvdt_signs[b]))
                offset.append(float(s.lvdt_offset_m[b]))
                coil_channel[(COILS_PER_FINGER + 1) * f + b + 1] = s.coil_channels[b]
        self._lvdt_index = lvdt_index
        self._scale = scale
        self._offset = offset
        self._coil_channel = coil_channel  # per finger: [0, channel of bellow 1, 2, 3]

    def correct(self, raw: Measurement, out: Measurement) -> None:
        """``out``: ``raw`` (physical readings [m]) as each bellow's calibrated displacement."""
        lvdt, out_lvdt = raw.lvdt_m, out.lvdt_m
        index, scale, offset = self._lvdt_index, self._scale, self._offset
        for i in range(N_FINGERS * COILS_PER_FINGER):
            out_lvdt[i] = scale[i] * lvdt[index[i]] - offset[i]
        out.t_s = raw.t_s
        out.seq = raw.seq

    def to_physical(self, command: CoilCommand, out: CoilCommand) -> None:
        """``out``: ``command`` (a coil per finger, by bellow) on the physical channels."""
        channel = self._coil_channel
        coil, out_coil = command.coil, out.coil
        n = COILS_PER_FINGER + 1
        for f in range(N_FINGERS):
            out_coil[f] = channel[n * f + coil[f]]
        ff, out_ff = command.force_fraction, out.force_fraction
        out_ff[0], out_ff[1], out_ff[2] = ff[0], ff[1], ff[2]


def channel_map(setups: Sequence[FingerSetup]) -> ChannelMap | None:
    """The map of ``setups``, or None when every finger's channels pass through unchanged."""
    if all(s.wiring_is_default for s in setups):
        return None
    return ChannelMap(setups)
