"""The columns of a recording (the ``record`` command, ``gripperd run --trace``).

A module of its own, without numpy, because gripperctl reads it at every start.  The
first seven are those of ``gripperd simulate``'s trace.csv (``gripperd.sim.output``).
"""

from __future__ import annotations

from typing import Final

RECORD_COLUMNS: Final = (
    "t_s",
    "finger",
    "alpha_deg",
    "phi_deg",
    "alpha_ref_deg",
    "phi_ref_deg",
    "coil",
    "alpha_target_deg",
    "phi_target_deg",
    "state",
)
"""``t_s`` from the start, one row per finger per tick, measured poses and the reference
[deg], the coil fired (0: none), the target [deg], and ``state`` 1 while enabled."""
