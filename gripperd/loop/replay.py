"""A backend that replays recorded LVDT samples and drops every command: the tick without I/O.

``gripperd latency-test`` times the daemon's tick (``ControlTick``) with it, so that no
gripper is touched.  The samples are replayed forward, then backward, and so on: the
turn at either end is as smooth as the recording, so the supervisor sees no jump there.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from hal.backend import Backend, BackendContext
from hal.types import CoilCommand, Measurement


class ReplayBackend(Backend):
    """Serves ``samples`` (nine LVDT displacements [m] each) one per read, never blocking."""

    def __init__(
        self, samples: Sequence[Sequence[float]], period_s: float, read_timeout_s: float = 0.01
    ) -> None:
        super().__init__(read_timeout_s)
        if len(samples) < 2:
            raise ValueError(f"a replay needs at least 2 samples, got {len(samples)}")
        self._samples = [list(s) for s in samples]
        self._period_s = period_s
        self._i = 0
        self._step = 1
        self._seq = 0
        self.commands = 0  # commands received (and dropped)

    @classmethod
    def create(cls, section: Any, context: BackendContext) -> ReplayBackend:  # noqa: ARG003
        """Not from a configuration: a replay is built from recorded samples."""
        raise TypeError("ReplayBackend is built from recorded samples, not from hal.<name>:")

    def _open(self) -> None:
        self._i, self._step, self._seq = 0, 1, 0

    def _read(self, out: Measurement, timeout_s: float) -> bool:  # noqa: ARG002 - never waits
        i = self._i
        out.lvdt_m[:] = self._samples[i]
        seq = self._seq + 1
        self._seq = seq
        out.seq = seq
        out.t_s = seq * self._period_s
        j = i + self._step
        if not 0 <= j < len(self._samples):
            self._step = -self._step
            j = i + self._step
        self._i = j
        return True

    def _write(self, command: CoilCommand) -> None:  # noqa: ARG002 - dropped
        self.commands += 1

    def _close(self) -> None:
        pass
