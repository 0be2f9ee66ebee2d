"""One control tick, read -> control -> supervise -> write: what the daemon, ``gripperd
simulate`` and ``gripperd latency-test`` all run (docs/architecture.md)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable

from gripperd.control.gripper import GripperController
from gripperd.safety.supervisor import Supervisor
from hal.backend import Backend
from hal.errors import HalError, HalFaultError, HalTimeoutError
from hal.model.channels import ChannelMap
from hal.types import N_FINGERS, CoilCommand, Measurement


class ControlTick:
    """The tick callable the fixed-rate loop runs: owns the measurement and command buffers.

    Nothing is allocated per tick: the measurement and the command are filled in place.
    With ``channels``, the measurement holds each bellow's calibrated LVDT right after the
    read, and the command is on bellows until the write maps it to physical channels.
    A read timeout counts as a stale tick and a HAL fault trips the supervisor: the coils
    go off and the loop goes on, faulted; the next successful read tells the supervisor
    that the HAL's cause is gone.  Any other error propagates to the caller, which must
    leave the coils off; ``Backend.close`` does that.

    ``enabled`` False (the daemon's *disabled* state): positions are read and the
    controller runs (its estimators keep up with the fingers), but every coil is off and
    each finger's reference follows its measured pose.

    ``open_loop`` set (an open-loop scenario's coils, filled by its driver): those coils
    are written instead of the controller's choice.  The controller still steps, on a
    command of its own, so that the measured tilts the supervisor checks keep up.
    """

    __slots__ = (
        "backend",
        "channels",
        "clock",
        "command",
        "controller",
        "enabled",
        "measurement",
        "open_loop",
        "physical",
        "proposed",
        "raw",
        "supervisor",
        "written",
    )

    def __init__(
        self,
        backend: Backend,
        controller: GripperController,
        supervisor: Supervisor,
        clock: Callable[[], float] | None = None,
        channels: ChannelMap | None = None,
    ) -> None:
        """``clock``: the loop's clock, to check just before the write that the tick did
        not stall since its deadline (None: no check, for ticks without a schedule).
        ``channels``: the channel maps and LVDT calibration of ``fingers:`` (None: the
        physical channels are the bellows)."""
        self.backend = backend
        self.channels = channels
        #: The command on the physical coil channels, when ``channels`` maps them.
        self.physical = CoilCommand()
        self.clock = clock
        self.controller = controller
        self.supervisor = supervisor
        self.measurement = Measurement()
        #: What the backend reads into: the measurement itself without ``channels``, else
        #: its own buffer, corrected into ``measurement`` only when a read succeeds (a
        #: read that fails half way never leaves physical readings in the measurement).
        self.raw = self.measurement if channels is None else Measurement()
        self.command = CoilCommand()
        self.enabled = True
        self.open_loop: CoilCommand | None = None
        #: The controller's own choice while ``open_loop`` is set (not written).
        self.proposed = CoilCommand()
        #: The coils of the last command written (what the status shows: ``command`` is
        #: being filled while a tick runs, so another thread may see it half done).
        self.written = [0] * N_FINGERS

    def start(self, timeout_s: float = 1.0) -> None:
        """Read a first measurement and start every finger from it, holding its pose.

        The first read may wait longer than a tick's (``timeout_s``): a node that has just
        seen the link come up needs a moment to answer.
        """
        self.backend.read(self.raw, timeout_s)
        if self.channels is not None:
            self.channels.correct(self.raw, self.measurement)
        self.controller.reset(self.measurement)

    def _coils_off(self) -> None:
        """Command every coil off; a link too broken to take it is left to the node's timeout."""
        self.command.all_off()
        with contextlib.suppress(HalError):
            self.backend.write(self.command)
        written = self.written
        written[0] = written[1] = written[2] = 0

    def __call__(self, k: int, deadline_s: float) -> bool:  # noqa: ARG002 - loop's signature
        m, cmd, sup = self.measurement, self.command, self.supervisor
        try:
            self.backend.read(self.raw)
        except HalTimeoutError:
            # No fresh position: no coil this tick; stale_ticks of these latch a fault.
            sup.check_measurement(m, False)
            sup.sensors_lost()
            self._coils_off()
            return True
        except HalFaultError as exc:
            sup.trip_hal(exc.code, exc.message)  # latched; the cause held until a read
            sup.sensors_lost()
            self._coils_off()
            return True
        channels = self.channels
        if channels is not None:
            channels.correct(self.raw, m)
        sup.hal_ok()
        sup.check_measurement(m, True)
        open_loop = self.open_loop
        if open_loop is None:
            self.controller.step(m, cmd)
        else:
            self.controller.step(m, self.proposed)
            _copy_command(open_loop, cmd)
        if not self.enabled:
            cmd.all_off()
            self.controller.follow_measured()
        fingers = self.controller.fingers
        sup.check_fingers(fingers)
        sup.check_sensors(fingers, m)
        sup.check_command(cmd)
        clock = self.clock
        if clock is not None:
            sup.check_write(clock() - deadline_s)
        sup.apply(cmd)  # coils off while a fault is latched
        try:
            if channels is None:
                self.backend.write(cmd)
            else:
                channels.to_physical(cmd, self.physical)
                self.backend.write(self.physical)
        except HalFaultError as exc:  # e.g. the link went down between read and write
            sup.trip_hal(exc.code, exc.message)
            self._coils_off()
            return True
        coil, written = cmd.coil, self.written
        written[0], written[1], written[2] = coil[0], coil[1], coil[2]
        return True


def _copy_command(src: CoilCommand, dst: CoilCommand) -> None:
    """``dst`` := ``src``, in place."""
    coil, ff = dst.coil, dst.force_fraction
    src_coil, src_ff = src.coil, src.force_fraction
    coil[0], coil[1], coil[2] = src_coil[0], src_coil[1], src_coil[2]
    ff[0], ff[1], ff[2] = src_ff[0], src_ff[1], src_ff[2]
