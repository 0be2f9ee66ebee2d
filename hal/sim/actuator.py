"""The simulated voice-coil actuators: dead time, per-coil gain error, first-order lag.

Real actuators have a gain error per coil (it scales each ``tau_i`` without turning it),
a first-order lag of about a millisecond and a sample of dead time (docs/design.md).  This
module holds the first two and the lag's constants; the lag itself is integrated exactly
by the plant (``hal.sim.plant``), inside each step.

Dead time is counted in control ticks.  A command written after read ``k`` would, without
dead time, act over the next period (read ``k + 1``); with ``N`` ticks of dead time it acts
over read ``k + 1 + N``.  The last command written in a tick wins, and it is held
(zero-order hold) until another one is written.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np

from hal.types import COILS_PER_FINGER, N_FINGERS, CoilCommand

GainTable = tuple[tuple[float, float, float], ...]

#: Stream number of the gain draw in the seeded generators (see ``seeded_rng``).
GAIN_STREAM: Final = 0


def seeded_rng(seed: int, stream: int) -> np.random.Generator:
    """An independent, reproducible generator for one use (``stream``) of the ``seed``."""
    return np.random.default_rng([seed, stream])


def lag_decay(dt_s: float, lag_s: float) -> float:
    """``exp(-dt / lag)``: how much of a force error is left after ``dt`` [s] (0: no lag)."""
    if lag_s <= 0.0:
        return 0.0
    return math.exp(-dt_s / lag_s)


def draw_gain_factors(seed: int, error_max: float) -> GainTable:
    """Gain factor of each coil (per finger, per coil), uniform in ``[1 - e, 1 + e]``."""
    if not 0.0 <= error_max < 1.0:
        raise ValueError(f"coil gain error must be in [0, 1), got {error_max}")
    if error_max == 0.0:
        return tuple((1.0, 1.0, 1.0) for _ in range(N_FINGERS))
    draw = seeded_rng(seed, GAIN_STREAM).uniform(
        1.0 - error_max, 1.0 + error_max, (N_FINGERS, COILS_PER_FINGER)
    )
    return tuple((float(g[0]), float(g[1]), float(g[2])) for g in draw)


def check_gain_table(gains: GainTable) -> GainTable:
    """``gains`` as plain floats, after checking its shape (3 x 3) and signs (> 0)."""
    if len(gains) != N_FINGERS or any(len(g) != COILS_PER_FINGER for g in gains):
        raise ValueError(f"gain factors must be {N_FINGERS} x {COILS_PER_FINGER}, got {gains}")
    out = tuple((float(g[0]), float(g[1]), float(g[2])) for g in gains)
    if not all(x > 0.0 and math.isfinite(x) for g in out for x in g):
        raise ValueError(f"gain factors must be finite and > 0, got {gains}")
    return out


#: A held command: the coils of fingers 0, 1, 2, then their force levels.
Held = tuple[int, int, int, float, float, float]

_OFF: Final[Held] = (0, 0, 0, 0.0, 0.0, 0.0)


class Actuators:
    """The coils of the three fingers: command hold, dead-time line and gains.

    ``write`` holds a command; ``advance`` (once per control tick, before the plant steps)
    moves the dead-time line and sets ``coil[f]`` (0 = none, 1..3) and ``force_n[f]``, the
    force [N] that finger ``f``'s firing coil is driven towards during this tick
    (commanded level x rated force x that coil's gain factor).
    """

    __slots__ = (
        "_gains",
        "_held",
        "_line",
        "_pos",
        "coil",
        "coil_force_n",
        "dead_time_ticks",
        "force_n",
    )

    def __init__(self, coil_force_n: float, gains: GainTable, dead_time_ticks: int) -> None:
        if not coil_force_n > 0.0:
            raise ValueError(f"coil force must be > 0 N, got {coil_force_n}")
        if dead_time_ticks < 0:
            raise ValueError(f"dead time must be >= 0 ticks, got {dead_time_ticks}")
        if N_FINGERS != 3:  # ``Held`` and the unrolled code below
            raise NotImplementedError("the simulated actuators are written for three fingers")
        self.coil_force_n = coil_force_n
        self.dead_time_ticks = dead_time_ticks
        self._gains = check_gain_table(gains)
        self._held = _OFF
        self._line = [_OFF] * dead_time_ticks
        self._pos = 0
        self.coil = [0] * N_FINGERS
        self.force_n = [0.0] * N_FINGERS

    @property
    def gains(self) -> GainTable:
        """Gain factor of each coil: ``gains[finger][coil - 1]``."""
        return self._gains

    @property
    def held(self) -> Held:
        """The command written last: ``(coil_0, coil_1, coil_2, level_0, level_1, level_2)``."""
        return self._held

    def reset(self) -> None:
        """Every coil off, the dead-time line empty."""
        self._held = _OFF
        self._line = [_OFF] * self.dead_time_ticks
        self._pos = 0
        self.coil[:] = [0] * N_FINGERS
        self.force_n[:] = [0.0] * N_FINGERS

    def write(self, command: CoilCommand) -> None:
        """Hold ``command`` until the next write; it enters the dead-time line at ``advance``.

        Raises ``ValueError`` for a coil outside 0..3 or a level outside [0, 1] (or NaN).
        """
        c0, c1, c2 = command.coil
        l0, l1, l2 = command.force_fraction
        n = COILS_PER_FINGER
        if not (
            0 <= c0 <= n
            and 0 <= c1 <= n
            and 0 <= c2 <= n
            and 0.0 <= l0 <= 1.0
            and 0.0 <= l1 <= 1.0
            and 0.0 <= l2 <= 1.0
        ):
            raise ValueError(
                f"coil command out of range: coil {command.coil} (0..{n}), "
                f"force_fraction {command.force_fraction} ([0, 1])"
            )
        self._held = (c0, c1, c2, l0, l1, l2)

    def advance(self) -> None:
        """One control tick: the command due now leaves the line, the held one enters it."""
        due = self._held
        line = self._line
        if line:
            pos = self._pos
            due, line[pos] = line[pos], due
            pos += 1
            self._pos = 0 if pos == len(line) else pos
        c0, c1, c2, l0, l1, l2 = due
        g0, g1, g2 = self._gains
        rated = self.coil_force_n
        coil, force = self.coil, self.force_n
        coil[0], coil[1], coil[2] = c0, c1, c2
        force[0] = l0 * rated * g0[c0 - 1] if c0 else 0.0
        force[1] = l1 * rated * g1[c1 - 1] if c1 else 0.0
        force[2] = l2 * rated * g2[c2 - 1] if c2 else 0.0
