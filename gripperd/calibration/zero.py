"""``calibrate zero``: each LVDT's reading at rest, from a recording of relaxed fingers.

With the coils off the bellows relax the finger to the straight pose, where every
bellow's displacement is zero: what an LVDT reads there is its offset.  The mean over
the recording, added to the offset in force, is the new one.  A finger that moves (a
spread or a drift beyond ``max_spread_m``) or an offset beyond ``max_offset_m`` (a
broken or unplugged sensor) is refused.  docs/commissioning.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gripperd.calibration.recording import Recording
from hal.types import COILS_PER_FINGER, N_FINGERS


@dataclass(frozen=True)
class ZeroResult:
    """Per finger and bellow: the mean reading [m], its spread and drift [m], the new
    offset [m]; ``problems``: why it cannot be stored (empty: it can)."""

    mean_m: tuple[tuple[float, ...], ...]
    spread_m: tuple[tuple[float, ...], ...]
    drift_m: tuple[tuple[float, ...], ...]
    offset_m: tuple[tuple[float, ...], ...]
    samples: int
    problems: tuple[str, ...]


def zero_offsets(
    rec: Recording,
    offsets_in_force_m: Sequence[Sequence[float]],
    *,
    max_spread_m: float,
    max_offset_m: float,
) -> ZeroResult:
    """The offsets the recording ``rec`` of relaxed fingers measures (see the module)."""
    problems: list[str] = []
    fingers = [rec.fingers[f] for f in range(N_FINGERS) if f in rec.fingers]
    if len(fingers) != N_FINGERS:
        problems.append("the recording does not hold every finger")
    if any(np.any(r.enabled != 0.0) or np.any(r.coil != 0) for r in fingers):
        problems.append("a coil fired during the recording: the fingers were not relaxed")
    n = min((r.ticks for r in fingers), default=0)
    quarter = max(1, n // 4)
    means, spreads, drifts, offsets = [], [], [], []
    for f, r in enumerate(fingers):
        z = r.lvdt_m
        mean = z.mean(axis=0)
        spread = z.std(axis=0)
        drift = np.abs(z[-quarter:].mean(axis=0) - z[:quarter].mean(axis=0))
        new = [float(offsets_in_force_m[f][b]) + float(mean[b]) for b in range(COILS_PER_FINGER)]
        for b in range(COILS_PER_FINGER):
            where = f"finger {f} bellow {b + 1}"
            if not math.isfinite(float(mean[b])):
                problems.append(f"{where}: no reading (NaN): is the LVDT plugged in?")
            elif spread[b] > max_spread_m or drift[b] > max_spread_m:
                problems.append(
                    f"{where}: the finger moves (spread {spread[b] * 1e6:.1f} um, drift "
                    f"{drift[b] * 1e6:.1f} um > {max_spread_m * 1e6:g} um): wait until it "
                    "rests, and keep the gripper still"
                )
            elif abs(new[b]) > max_offset_m:
                problems.append(
                    f"{where}: offset {new[b] * 1e6:.0f} um is beyond {max_offset_m * 1e6:g} "
                    "um: a broken or unplugged LVDT, or a finger that is not straight"
                )
        means.append(tuple(float(x) for x in mean))
        spreads.append(tuple(float(x) for x in spread))
        drifts.append(tuple(float(x) for x in drift))
        offsets.append(tuple(new))
    return ZeroResult(
        tuple(means), tuple(spreads), tuple(drifts), tuple(offsets), n, tuple(problems)
    )
