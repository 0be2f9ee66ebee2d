"""``calibrate wiring``: which bellow each coil pushes, from the LVDTs' answer to pulses.

From rest, a short push of bellow ``b`` tilts the finger along its torque direction
``tau_b``, and each bellow's displacement follows ``tau_b . tau_i``: ``+1`` for bellow
``b``, ``-1/2`` for the two others (times the size of the move).  Each coil's pulse is
matched against these three patterns: the best one names the bellow it pushes (its sign:
reversed), no motion means a dead coil, and a pattern whose three displacements do not
sum to zero names an LVDT that reads reversed.  docs/commissioning.md (Wiring).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import product
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import NDArray

from gripperd.calibration.recording import FingerRecord, Recording
from hal.model.geometry import TORQUE_DIRECTIONS
from hal.types import COILS_PER_FINGER

Array = NDArray[np.float64]
Fix = Literal["auto", "coils", "lvdts"]
Status = Literal["ok", "swapped", "reversed", "dead", "unclear", "missing"]

#: The displacement pattern of each bellow's push, ``tau_b . tau_i``, normalised.
PATTERNS: Final = np.array(
    [[tb[0] * ti[0] + tb[1] * ti[1] for ti in TORQUE_DIRECTIONS] for tb in TORQUE_DIRECTIONS]
) / math.sqrt(1.5)
#: A pulse matches a pattern when their correlation is at least this.
MIN_MATCH: Final = 0.95
#: The three displacements of a tilt sum to zero; beyond this fraction of their size an
#: LVDT reads reversed.
MAX_COMMON_MODE: Final = 0.2
#: Ticks of rest before a pulse averaged as its baseline.
BASELINE_S: Final = 0.02


@dataclass(frozen=True)
class CoilVerdict:
    """One coil (by the bellow it should push, 1..3): ``status`` ok, swapped (it pushes
    ``pushes``), reversed (it pulls ``pushes``), dead or unclear; ``move_deg``: the
    tilt its pulse gave; ``match``: the correlation with the pattern it matched."""

    coil: int
    status: Status
    pushes: int | None
    move_deg: float
    match: float

    def text(self, swapped_with: int | None) -> str:
        if self.status == "ok":
            return "OK"
        if self.status == "dead":
            return f"dead: no motion ({self.move_deg:.2f} deg)"
        if self.status == "missing":
            return "not pulsed (no pulse found in the recording)"
        if self.status == "unclear":
            return f"unclear: its motion matches no bellow (best {self.match:.2f})"
        if self.status == "reversed":
            where = "its own bellow" if self.pushes == self.coil else f"bellow {self.pushes}"
            return f"reversed: it pulls {where} (swap its two leads: it cannot push)"
        other = f" (swapped with coil {swapped_with})" if swapped_with else ""
        return f"pushes bellow {self.pushes}{other}"


@dataclass(frozen=True)
class FingerWiring:
    """One finger's verdict: each coil's, the bellows whose LVDT reads reversed, the
    relation coil -> bellow pushed (``relation[k - 1]``, None where unknown)."""

    finger: int
    coils: tuple[CoilVerdict, ...]
    lvdt_reversed: tuple[int, ...]
    relation: tuple[int | None, ...]

    @property
    def ok(self) -> bool:
        return not self.lvdt_reversed and all(c.status == "ok" for c in self.coils)

    @property
    def permuted(self) -> bool:
        """Coils push other bellows than their own: coils or LVDTs are swapped."""
        return any(c.status == "swapped" for c in self.coils)

    def problems(self) -> list[str]:
        """Why no map can fix this finger (empty: a map can, or nothing is wrong)."""
        out = []
        for c in self.coils:
            if c.status in ("reversed", "dead", "unclear", "missing"):
                out.append(f"finger {self.finger} coil {c.coil}: {c.text(None)}")
        known = [b for b in self.relation if b is not None]
        if not out and len(set(known)) != len(known):
            out.append(f"finger {self.finger}: two coils push the same bellow: check by hand")
        return out

    def lines(self) -> list[str]:
        inverse = {b: k for k, b in enumerate(self.relation, 1) if b is not None}
        out = [
            f"finger {self.finger} coil {c.coil}: {c.text(inverse.get(c.coil))}"
            f"  [move {c.move_deg:.2f} deg, match {c.match:.3f}]"
            for c in self.coils
        ]
        out += [f"finger {self.finger} LVDT of bellow {b}: reversed" for b in self.lvdt_reversed]
        return out


def pulse_starts(record: FingerRecord) -> dict[int, int]:
    """The tick each coil (1..3) is first switched on in one finger's record."""
    starts: dict[int, int] = {}
    for i in record.switch_ons():
        starts.setdefault(int(record.coil[i]), int(i))
    return starts


def pulse_moves(rec: Recording, finger: int, window_s: float) -> dict[int, tuple[Array, float]]:
    """Per coil pulsed: the bellows' displacement at the largest move of the measured
    tilt within ``window_s`` of the pulse start, from the mean of the ``BASELINE_S``
    before it, and that move [deg]."""
    period = rec.period_s
    n_base = max(1, round(BASELINE_S / period))
    n_win = max(2, round(window_s / period))
    r = rec.fingers[finger]
    z, xy = r.lvdt_m, r.xy_deg
    out = {}
    for coil, start in pulse_starts(r).items():
        if start < n_base:
            continue
        span = slice(start - n_base, start)
        move = np.linalg.norm(xy[start : start + n_win] - xy[span].mean(axis=0), axis=1)
        peak = int(np.nanargmax(move)) if np.any(np.isfinite(move)) else 0
        dz = z[start + peak] - z[span].mean(axis=0)
        out[coil] = (dz, float(move[peak]))
    return out


def analyse_finger(
    rec: Recording, finger: int, *, min_move_deg: float, window_s: float = 0.15
) -> FingerWiring:
    """The wiring of ``finger`` from its pulses in ``rec``: a pulse that moves the
    measured tilt less than ``min_move_deg`` is a dead coil."""
    moves = pulse_moves(rec, finger, window_s)
    tilts = {k: move for k, (_, move) in moves.items()}
    alive = {k: moves[k][0] for k in moves if tilts[k] >= min_move_deg}
    signs = _lvdt_signs(list(alive.values()))
    verdicts: list[CoilVerdict] = []
    relation: list[int | None] = []
    for k in range(1, COILS_PER_FINGER + 1):
        if k not in moves:
            verdicts.append(CoilVerdict(k, "missing", None, 0.0, 0.0))
            relation.append(None)
            continue
        if k not in alive:
            verdicts.append(CoilVerdict(k, "dead", None, tilts[k], 0.0))
            relation.append(None)
            continue
        dz = alive[k] * signs
        corr = PATTERNS @ dz / float(np.linalg.norm(dz))
        b = int(np.argmax(np.abs(corr)))
        match = float(corr[b])
        if abs(match) < MIN_MATCH:
            verdicts.append(CoilVerdict(k, "unclear", None, tilts[k], abs(match)))
            relation.append(None)
            continue
        status: Status = "reversed" if match < 0 else ("ok" if b + 1 == k else "swapped")
        verdicts.append(CoilVerdict(k, status, b + 1, tilts[k], abs(match)))
        relation.append(b + 1)
    flipped = tuple(i + 1 for i in range(COILS_PER_FINGER) if signs[i] < 0)
    return FingerWiring(finger, tuple(verdicts), flipped, tuple(relation))


def _lvdt_signs(moves: Sequence[Array]) -> Array:
    """The LVDT signs that make every move a tilt (its displacements sum to zero), with as
    many moves as possible pushing (not pulling) and as few LVDTs flipped as possible;
    all ones when no hypothesis is clearly better."""
    ones = np.ones(COILS_PER_FINGER)
    if not moves:
        return ones
    best: tuple[float, int, int] | None = None
    chosen = ones
    for signs in product((1.0, -1.0), repeat=COILS_PER_FINGER):
        s = np.array(signs)
        common = max(abs(float(np.sum(m * s))) / float(np.linalg.norm(m)) for m in moves)
        pushes = sum(float(np.max(PATTERNS @ (m * s))) > 0 for m in moves)
        key = (round(common, 2), -pushes, int(np.sum(s < 0)))
        if best is None or key < best:
            best, chosen = key, s
    assert best is not None
    if best[0] > MAX_COMMON_MODE:
        return ones  # no sign hypothesis explains the moves: leave them unclear
    return chosen


def proposal(
    wiring: FingerWiring, in_force: dict[str, Any], fix: Fix = "auto"
) -> dict[str, Any] | None:
    """The finger's maps that fix ``wiring``, from those in force (``status``'s
    ``calibration.fingers[f]``); None when nothing is to change.  ``fix``: which cables
    a swap is blamed on (the pulses cannot tell a swapped pair of coils from a swapped
    pair of LVDTs: docs/commissioning.md); ``auto``: the one that leaves fewer maps away
    from 1, 2, 3 (the gripper as built), the coils on a tie."""
    if wiring.problems():
        raise ValueError("; ".join(wiring.problems()))
    if wiring.ok:
        return None
    if fix == "auto":
        options = [_remapped(wiring, in_force, "coils"), _remapped(wiring, in_force, "lvdts")]
        return min(options, key=_maps_changed)
    return _remapped(wiring, in_force, fix)


def _maps_changed(setup: dict[str, Any]) -> int:
    return sum(list(setup[k]) != [1, 2, 3] for k in ("coil_channels", "lvdt_channels"))


def _remapped(wiring: FingerWiring, in_force: dict[str, Any], fix: Fix) -> dict[str, Any]:
    coils = list(in_force["coil_channels"])
    coil_gains = list(in_force["coil_gains"])
    lvdt = list(in_force["lvdt_channels"])
    signs = list(in_force["lvdt_signs"])
    gain = list(in_force["lvdt_gain"])
    offset = list(in_force["lvdt_offset_m"])
    for b in wiring.lvdt_reversed:
        signs[b - 1] = -signs[b - 1]
        offset[b - 1] = -offset[b - 1]
    rho = [int(b) for b in wiring.relation if b is not None]
    if fix == "coils":
        inverse = {b: k for k, b in enumerate(rho, 1)}
        # Bellow b's coil is the one logical coil inverse[b] was: its channel, its gain.
        coils = [coils[inverse[b] - 1] for b in range(1, COILS_PER_FINGER + 1)]
        coil_gains = [coil_gains[inverse[b] - 1] for b in range(1, COILS_PER_FINGER + 1)]
    else:
        lvdt, signs, gain, offset = (
            [v[rho[i] - 1] for i in range(COILS_PER_FINGER)] for v in (lvdt, signs, gain, offset)
        )
    return {
        "coil_channels": coils,
        "lvdt_channels": lvdt,
        "lvdt_signs": signs,
        "lvdt_gain": gain,
        "lvdt_offset_m": offset,
        "coil_gains": coil_gains,
    }


def analyse(
    rec: Recording, *, min_move_deg: float, fingers: Sequence[int] = ()
) -> list[FingerWiring]:
    """Every finger pulsed in ``rec`` (or those of ``fingers``)."""
    which = fingers or sorted(rec.fingers)
    return [analyse_finger(rec, f, min_move_deg=min_move_deg) for f in which]
