"""Each finger's own configuration (``fingers:``): what differs from ``finger:``, its channel
maps and its LVDT calibration, and the coil gains commissioning identified.

``finger:`` holds the defaults of every finger; entry ``f`` of ``fingers:`` overrides the
dynamics of finger ``f`` (the geometry and the LVDT scale stay common) and says which
physical channel is which bellow.  ``hal.model.channels.ChannelMap`` applies the maps and
the LVDT calibration once, between the backend and everything above it.
docs/commissioning.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Final

from hal.keys import optional_like, param
from hal.model.params import FingerParams
from hal.types import N_FINGERS

Triple = tuple[float, float, float]
Channels = tuple[int, int, int]

#: The FingerParams keys a finger may override: its dynamics, not the shared geometry.
OVERRIDABLE: Final = (
    "mass_kg",
    "length_m",
    "bending_stiffness_nm_per_rad",
    "damping_nms_per_rad",
    "coil_force_n",
)

#: Largest LVDT zero offset accepted [m]: beyond it the sensor is broken or unplugged.
MAX_LVDT_OFFSET_M: Final = 0.005


def _override(name: str) -> Any:
    return optional_like(FingerParams, name, doc=f"This finger's {name} (null: finger.{name})")


@dataclass(frozen=True, slots=True)
class FingerSetup:
    """One entry of ``fingers:``: the finger's overrides, channel maps and calibration."""

    mass_kg: float | None = _override("mass_kg")
    length_m: float | None = _override("length_m")
    bending_stiffness_nm_per_rad: float | None = _override("bending_stiffness_nm_per_rad")
    damping_nms_per_rad: float | None = _override("damping_nms_per_rad")
    coil_force_n: float | None = _override("coil_force_n")
    coil_channels: Channels = param(
        (1, 2, 3),
        doc="The physical coil channel (1..3) that pushes bellow 1, 2 and 3: a permutation",
        ge=1,
        le=3,
        length=3,
    )
    lvdt_channels: Channels = param(
        (1, 2, 3),
        doc="The physical LVDT channel (1..3) that measures bellow 1, 2 and 3: a permutation",
        ge=1,
        le=3,
        length=3,
    )
    lvdt_signs: Channels = param(
        (1, 1, 1),
        doc="Sign of each bellow's LVDT reading: 1, or -1 for an LVDT wired reversed",
        ge=-1,
        le=1,
        length=3,
    )
    lvdt_gain: Triple = param(
        (1.0, 1.0, 1.0),
        doc="Scale of each bellow's LVDT reading (true = gain x sign x reading - offset)",
        ge=0.5,
        le=2.0,
        length=3,
    )
    lvdt_offset_m: Triple = param(
        (0.0, 0.0, 0.0),
        doc="Each bellow's LVDT reading at rest, after sign and gain (calibrate zero)",
        unit="m",
        ge=-MAX_LVDT_OFFSET_M,
        le=MAX_LVDT_OFFSET_M,
        length=3,
    )
    coil_gains: Triple = param(
        (1.0, 1.0, 1.0),
        doc="Each bellow's coil force relative to coil_force_n (gripperd identify); "
        "control.coil_compensation equalises them",
        gt=0.2,
        le=2.0,
        length=3,
    )

    def validate(self) -> list[tuple[str, str]]:
        problems: list[tuple[str, str]] = []
        for key in ("coil_channels", "lvdt_channels"):
            value = getattr(self, key)
            if sorted(value) != [1, 2, 3]:
                problems.append(
                    (key, f"must name each channel 1, 2, 3 once (a permutation), got {list(value)}")
                )
        if any(s not in (-1, 1) for s in self.lvdt_signs):
            problems.append(("lvdt_signs", f"each must be 1 or -1, got {list(self.lvdt_signs)}"))
        return problems

    def params(self, base: FingerParams) -> FingerParams:
        """``base`` (``finger:``) with this finger's overrides."""
        given = {k: v for k in OVERRIDABLE if (v := getattr(self, k)) is not None}
        return dataclasses.replace(base, **given) if given else base

    @property
    def wiring_is_default(self) -> bool:
        """No map, sign, gain or offset: the channels pass through unchanged."""
        return (
            self.coil_channels == (1, 2, 3)
            and self.lvdt_channels == (1, 2, 3)
            and self.lvdt_signs == (1, 1, 1)
            and self.lvdt_gain == (1.0, 1.0, 1.0)
            and self.lvdt_offset_m == (0.0, 0.0, 0.0)
        )


DEFAULT_SETUP: Final = FingerSetup()


def setups_of(entries: tuple[FingerSetup, ...]) -> tuple[FingerSetup, FingerSetup, FingerSetup]:
    """``fingers:`` padded to one entry per finger (a missing one: the defaults)."""
    padded = (*entries, *(DEFAULT_SETUP,) * (N_FINGERS - len(entries)))[:N_FINGERS]
    return (padded[0], padded[1], padded[2])


def finger_params(
    base: FingerParams, entries: tuple[FingerSetup, ...]
) -> tuple[FingerParams, FingerParams, FingerParams]:
    """Each finger's parameters: ``finger:`` with its entry's overrides."""
    a, b, c = setups_of(entries)
    return (a.params(base), b.params(base), c.params(base))
