"""What crosses the HAL seam every tick: one measurement in, one command out.

Both are allocated once by the loop and filled in place (no allocation per tick).
Fingers and linear motors are 0-based: ``lvdt_m[3 * finger + i]``, ``coil[finger]``.
"""

from __future__ import annotations

from typing import Final

N_FINGERS: Final = 3
COILS_PER_FINGER: Final = 3


class Measurement:
    """One sample of the nine LVDTs, filled in place by ``Backend.read``.

    ``lvdt_m[3 * finger + i]`` is the displacement [m] of linear motor ``i`` (0-based) of
    ``finger`` (0-based), measured at the control bellow.  ``t_s`` is the sampling time [s]
    on the backend's clock; ``seq`` counts samples.
    """

    __slots__ = ("lvdt_m", "seq", "t_s")

    def __init__(self) -> None:
        self.lvdt_m: list[float] = [0.0] * (N_FINGERS * COILS_PER_FINGER)
        self.t_s = 0.0
        self.seq = 0


class CoilCommand:
    """One-hot coil choice per finger: ``coil[f]`` is 0 (none) or 1..3, with a force level.

    ``force_fraction[f]`` in [0, 1] scales the coil's rated force.  A finger can never have
    two coils on: the type holds one coil index per finger.
    """

    __slots__ = ("coil", "force_fraction")

    def __init__(self) -> None:
        self.coil: list[int] = [0] * N_FINGERS
        self.force_fraction: list[float] = [1.0] * N_FINGERS

    def all_off(self) -> None:
        for f in range(N_FINGERS):
            self.coil[f] = 0
