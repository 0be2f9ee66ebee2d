"""The simulated voice-coil actuators: dead time, per-coil gain error, first-order lag.

Real actuators have a gain error per coil (it scales each ``tau_i`` without turning it),
a first-order lag of about a millisecond and a sample of dead time (docs/design.md).  This
module holds the first two and the lag's constants; the lag itself is integrated exactly
by the plant (``hal.sim.plant``), inside each step.  A finger may be wired wrong
(``hal.sim.fingers``): a commanded channel then drives another bellow, pulls, or nothing.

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


#: Per finger, per physical coil channel 1..3, the bellow (1..3) it drives and its sign:
#: +1 as configured, -1 reversed (it pulls), 0 dead.
ChannelTable = tuple[tuple[int, int, int], ...]
SignTable = tuple[tuple[float, float, float], ...]
NOMINAL_BELLOWS: Final[ChannelTable] = ((1, 2, 3),) * N_FINGERS
NOMINAL_SIGNS: Final[SignTable] = ((1.0, 1.0, 1.0),) * N_FINGERS


#: A held command: the coils of fingers 0, 1, 2, then their force levels.
Held = tuple[int, int, int, float, float, float]

_OFF: Final[Held] = (0, 0, 0, 0.0, 0.0, 0.0)


class Actuators:
    """The coils of the three fingers: command hold, dead-time line and gains.

    ``write`` holds a command; ``advance`` (once per control tick, before the plant steps)
    moves the dead-time line and sets ``coil[f]``, the bellow (0 = none, 1..3) finger
    ``f``'s firing channel drives, and ``force_n[f]``, the force [N] it is driven towards
    during this tick: commanded level x rated force x that channel's gain factor x its sign
    (-1 reversed: negative, 0 dead).  Correctly wired, the bellow is the channel commanded.

    ``finger_force_n``: the rated force of each finger (default ``coil_force_n`` for all);
    ``bellows`` and ``signs``: per finger and channel (``ChannelTable``, ``SignTable``).
    """

    __slots__ = (
        "_bellow",
        "_drive",
        "_gains",
        "_held",
        "_line",
        "_pos",
        "_rated",
        "coil",
        "coil_force_n",
        "dead_time_ticks",
        "force_n",
    )

    def __init__(
        self,
        coil_force_n: float,
        gains: GainTable,
        dead_time_ticks: int,
        *,
        finger_force_n: tuple[float, ...] | None = None,
        bellows: ChannelTable = NOMINAL_BELLOWS,
        signs: SignTable = NOMINAL_SIGNS,
    ) -> None:
        rated = (coil_force_n,) * N_FINGERS if finger_force_n is None else finger_force_n
        if not (coil_force_n > 0.0 and len(rated) == N_FINGERS and all(r > 0.0 for r in rated)):
            raise ValueError(f"coil force must be > 0 N, got {coil_force_n}, {rated}")
        if dead_time_ticks < 0:
            raise ValueError(f"dead time must be >= 0 ticks, got {dead_time_ticks}")
        if N_FINGERS != 3:  # ``Held`` and the unrolled code below
            raise NotImplementedError("the simulated actuators are written for three fingers")
        if len(bellows) != N_FINGERS or any(sorted(b) != [1, 2, 3] for b in bellows):
            raise ValueError(f"each finger's coil bellows must be a permutation of 1..3: {bellows}")
        if len(signs) != N_FINGERS or any(
            len(s) != COILS_PER_FINGER or not all(x in (-1.0, 0.0, 1.0) for x in s) for s in signs
        ):
            raise ValueError(f"coil signs must be 3 x 3 of +1, -1 or 0, got {signs}")
        self.coil_force_n = coil_force_n
        self.dead_time_ticks = dead_time_ticks
        self._gains = check_gain_table(gains)
        self._rated = (float(rated[0]), float(rated[1]), float(rated[2]))
        # Indexed by the commanded channel 0..3 (0 = none): the bellow driven (0 for a dead
        # channel) and gain x sign, so that ``advance`` needs no branch and the default
        # wiring computes exactly today's level x rated x gain.
        self._bellow = tuple(
            (0, *(b if x else 0 for b, x in zip(bs, sg, strict=True)))
            for bs, sg in zip(bellows, signs, strict=True)
        )
        self._drive = tuple(
            (0.0, *(g * x for g, x in zip(gs, sg, strict=True)))
            for gs, sg in zip(self._gains, signs, strict=True)
        )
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
        g0, g1, g2 = self._drive
        b0, b1, b2 = self._bellow
        r0, r1, r2 = self._rated
        coil, force = self.coil, self.force_n
        coil[0], coil[1], coil[2] = b0[c0], b1[c1], b2[c2]
        force[0] = l0 * r0 * g0[c0]
        force[1] = l1 * r1 * g1[c1]
        force[2] = l2 * r2 * g2[c2]
