"""Support of the HAL tests (this module holds no tests): what crosses the seam."""

from __future__ import annotations

from hal.types import CoilCommand


def coil_command(*coils: int, level: float = 1.0) -> CoilCommand:
    """A command firing ``coils[f]`` of finger ``f`` (0: none) at ``level`` of full force."""
    cmd = CoilCommand()
    for f, c in enumerate(coils):
        cmd.coil[f] = c
        cmd.force_fraction[f] = level
    return cmd
