"""The columns of a recording (the ``record`` command, ``gripperd run --trace``).

A module of its own, without numpy, because gripperctl reads it at every start.  One row
per finger per tick; docs/control-protocol.md (``record``) says what each column holds.
"""

from __future__ import annotations

from typing import Final

RECORD_COLUMNS: Final = (
    "t_s",
    "lateness_us",
    "finger",
    "state",
    "alpha_deg",
    "phi_deg",
    "x_deg",
    "y_deg",
    "alpha_ref_deg",
    "phi_ref_deg",
    "x_ref_deg",
    "y_ref_deg",
    "alpha_target_deg",
    "phi_target_deg",
    "x_target_deg",
    "y_target_deg",
    "coil",
    "p1_rate_per_s",
    "p2_rate_per_s",
    "s1_per_s",
    "s2_per_s",
    "lvdt1_mm",
    "lvdt2_mm",
    "lvdt3_mm",
)
"""``t_s``: the tick's deadline on the monotonic clock, from the recording's first one;
``lateness_us``: how late that tick started; ``state`` 1 while enabled; the measured pose,
the reference and the target as alpha/phi and in the tilt plane x/y [deg] (phi empty below
``gripperd.display.PHI_MIN_ALPHA_DEG``); the coil fired (0: none); the estimated rate of
the tilt vector and the sliding vector [1/s], as the controller saw them; the raw LVDT
readings [mm]."""

RECORD_BYTES_PER_TICK: Final = 8 * (3 + 14 * 3)
"""Memory a recording takes per tick: three float64 per tick (deadline, lateness, state)
and fourteen per finger (pose, reference and target tilt vectors, coil, rate estimate,
sliding vector, three LVDTs).  ``record.max_seconds`` times the rate times this is
allocated once, at start-up."""
