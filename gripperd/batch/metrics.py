"""Control-quality figures of a simulation: settling, errors, switching (numpy, after the run)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from gripperd.batch.simulation import SimResult

Array = NDArray[np.float64]

#: Settling band of the summary (issue #2: "settling time to 1 deg").
SETTLE_BAND_DEG = 1.0
#: "After settling" starts this many sliding time constants 1/c after the settling instant:
#: on the sliding surface the error decays as exp(-c t), so 3/c leaves 5 % of the arrival
#: transient and the RMS and max errors describe the steady regime, not the last degree.
STEADY_AFTER_TIME_CONSTANTS = 3.0


def tip_angle_deg(p: Array, q: Array) -> Array:
    """Angle [deg] between the finger directions of tilt vectors ``p`` and ``q`` (..., 2)."""
    cp = np.sqrt(np.clip(1.0 - np.sum(p * p, axis=-1), 0.0, None))
    cq = np.sqrt(np.clip(1.0 - np.sum(q * q, axis=-1), 0.0, None))
    up = np.stack([p[..., 1], -p[..., 0], cp], axis=-1)
    uq = np.stack([q[..., 1], -q[..., 0], cq], axis=-1)
    cross = np.linalg.norm(np.cross(up, uq), axis=-1)
    dot = np.sum(up * uq, axis=-1)
    out: Array = np.degrees(np.arctan2(cross, dot))
    return out


@dataclass(frozen=True)
class FingerSummary:
    """Figures of one finger.  Errors are tip-direction angles, in degrees."""

    settling_time_s: float | None  # after the finger's last target change, to 1 deg
    rms_error_deg: float | None  # to the target, from 3/c after the settling instant
    max_error_deg: float | None
    tracking_rms_deg: float  # to the reference, over the whole run
    tracking_max_deg: float
    switching_rate_hz: float  # coil changes per second
    coil_on_fraction: float  # share of ticks with a coil firing

    def as_dict(self) -> dict[str, float | None]:
        return asdict(self)


def _settling(t: Array, err: Array, t0: float, band: float) -> tuple[float | None, int | None]:
    after = t >= t0 - 1e-12
    idx = np.flatnonzero(after)
    if idx.size == 0:
        return None, None
    outside = np.flatnonzero(err[idx] >= band)
    if outside.size == 0:
        return 0.0, int(idx[0])
    last_out = int(idx[outside[-1]])
    if last_out + 1 >= len(t):
        return None, None
    return float(t[last_out + 1] - t0), last_out + 1


def summarize_finger(result: SimResult, finger: int) -> FingerSummary:
    t = result.t_s
    coil = result.coil[:, finger]
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    changes = int(np.count_nonzero(np.diff(coil)))
    switching = changes / duration if duration > 0 else 0.0
    on_fraction = float(np.count_nonzero(coil)) / max(1, len(coil))
    track = tip_angle_deg(result.tilt[:, finger], result.tilt_ref[:, finger])
    settle_s: float | None = None
    rms: float | None = None
    peak: float | None = None
    if result.mode == "closed_loop":
        err = tip_angle_deg(result.tilt[:, finger], result.tilt_target[:, finger])
        steps = result.step_times_s[finger]
        t0 = steps[-1] if steps else float(t[0])
        settle_s, i0 = _settling(t, err, t0, SETTLE_BAND_DEG)
        if i0 is not None:
            steady = t >= t[i0] + STEADY_AFTER_TIME_CONSTANTS / result.c_per_s
            tail = err[steady]
            if tail.size:
                rms = float(np.sqrt(np.mean(tail * tail)))
                peak = float(np.max(tail))
    return FingerSummary(
        settling_time_s=settle_s,
        rms_error_deg=rms,
        max_error_deg=peak,
        tracking_rms_deg=float(np.sqrt(np.mean(track * track))),
        tracking_max_deg=float(np.max(track)),
        switching_rate_hz=switching,
        coil_on_fraction=on_fraction,
    )


def summarize(result: SimResult) -> dict[str, object]:
    """The ``summary.json`` content: per finger figures plus run information."""
    fingers = {str(f): summarize_finger(result, f).as_dict() for f in range(result.coil.shape[1])}
    return {
        "mode": result.mode,
        "rate_hz": result.rate_hz,
        "duration_s": float(result.t_s[-1]) if len(result.t_s) else 0.0,
        "ticks": len(result.t_s),
        "wall_s": result.wall_s,
        "realtime_factor": result.realtime_factor
        if math.isfinite(result.realtime_factor)
        else None,
        "settle_band_deg": SETTLE_BAND_DEG,
        "steady_after_settling_s": STEADY_AFTER_TIME_CONSTANTS / result.c_per_s,
        "fault": None if result.fault is None else result.fault.as_dict(),
        "fingers": fingers,
    }
