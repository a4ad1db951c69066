"""One control cycle's I/O with the rig: read → interlocks → (the caller's program) → shape → control → write,
or hold the rig vented.

The one piece of the controller with a deadline. It knows the rig (through the roles of :mod:`hal.roles`),
the interlocks (:class:`controller.safety.SafetyMonitor`) and the control law
(:class:`controller.control.ChannelController`), and nothing of the runner: plain arrays and
:class:`~controller.safety.Trip` in and out, problems returned as :class:`Notice` for the caller to log.
Pressures are gauge kPa, arrays (9,) in :data:`kinematics.names.CHANNELS` order, times
``time.monotonic_ns()``.

Reading before writing: the reading that is judged is the fresh one of this cycle, and a write is sent
only after the interlocks have passed it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controller.control import ChannelController
from controller.errors import ControllerError
from controller.safety import SafetyMonitor, Trip
from hal.errors import HalError, LinkLost
from hal.roles import DigitalOutput, Rig
from kinematics.names import CHANNELS

N = len(CHANNELS)


@dataclass(frozen=True)
class Notice:
    """A problem worth a log line; ``key`` groups repeats (a read failing every cycle) for rate limiting."""

    key: str
    message: str


@dataclass
class Reading:
    """This cycle's measurement: ``kpa`` (9,) or None (the read failed), ``trip`` when the interlocks (or a
    lost link) call for a vent, ``notices`` to log."""

    kpa: np.ndarray | None
    trip: Trip | None = None
    notices: list[Notice] = field(default_factory=list)

    @property
    def measured(self) -> np.ndarray:
        """(9,) kPa, NaN without a reading."""
        return self.kpa if self.kpa is not None else np.full(N, np.nan)


@dataclass
class Actuation:
    """What was commanded: ``command`` (9,) kPa after limits and slew (zeros when vented), ``outputs`` (9,)
    kPa written to the valve board (zeros when vented), ``trip`` when the write failed."""

    command: np.ndarray
    outputs: np.ndarray
    trip: Trip | None = None
    notices: list[Notice] = field(default_factory=list)


class ControlCycle:
    """The rig I/O of the control loop. ``link_errors`` counts failed reads and writes; ``last_kpa`` is the
    last successful reading and ``last_read_ok`` whether the latest read succeeded (for clearing a fault)."""

    def __init__(self, rig: Rig, safety: SafetyMonitor, controller: ChannelController) -> None:
        self.rig = rig
        self.safety = safety
        self.controller = controller
        self.command = np.zeros(N)  # the shaped command of the last cycle: where the slew limit starts
        self.vent_ok = False
        self.link_errors = 0
        self.last_kpa: np.ndarray | None = None
        self.last_read_ok = False

    def reset(self, controller: ChannelController) -> None:
        """A new trial: commands start from zero, with the trial's control law."""
        self.controller = controller
        self.command = np.zeros(N)

    # -- the cycle ---------------------------------------------------------------------------------
    def read(self, now_ns: int) -> Reading:
        """Read all nine pressures and check them. A lost link trips at once; another failed read is a
        missing reading, which trips only once the sensor timeout passes."""
        reading = Reading(None)
        try:
            reading.kpa = np.asarray(self.rig.read_pressures().kpa, dtype=float)
        except (LinkLost, OSError) as exc:  # OSError: a socket error the driver did not classify
            reading.trip = Trip(f"link lost: {exc}")
        except HalError as exc:
            reading.notices.append(Notice("read", f"pressure read failed: {exc}"))
        self.last_read_ok = reading.kpa is not None
        if reading.kpa is not None:
            self.last_kpa = reading.kpa
        else:
            self.link_errors += 1
        check = self.safety.reading(now_ns, reading.kpa)
        reading.trip = reading.trip or check
        return reading

    def actuate(
        self, target: np.ndarray, measured: np.ndarray, dt: float, *, regulate: bool, vented: bool
    ) -> Actuation:
        """Shape ``target`` (9,) kPa (limits, slew over ``dt`` s), run the control law on ``measured`` when
        ``regulate`` (else pass the command through), and write it; or, ``vented``, keep the rig vented."""
        self.command = self.safety.shape(target, self.command, dt)
        if vented:
            self.command = np.zeros(N)
            return Actuation(self.command, np.zeros(N), notices=self.hold_vented())
        outputs = self.controller.update(self.command, measured, dt) if regulate else self.command.copy()
        act = Actuation(self.command, outputs)
        try:
            self.rig.write_setpoints(outputs)
        except (LinkLost, OSError) as exc:
            self.link_errors += 1
            act.trip = Trip(f"link lost: {exc}")
        except HalError as exc:
            self.link_errors += 1
            act.trip = Trip(f"setpoint write refused: {exc}")
        return act

    def pulse_trigger(self) -> list[Notice]:
        """One pulse on the rig's trigger output (the camera), if it has one."""
        trigger: DigitalOutput | None = getattr(self.rig, "trigger", None)
        if trigger is None:
            return []
        try:
            trigger.pulse()
        except (HalError, OSError) as exc:
            return [Notice("trigger", f"trigger pulse failed: {exc}")]
        return []

    def prepare_trial(self) -> list[str]:
        """Before a trial: clear a latched device-watchdog trip, release the vent (raises
        :class:`ControllerError` if refused), switch the pump on. Returns what is worth a log line."""
        said = []
        try:
            if self.rig.read_status().watchdog_tripped:
                self.rig.clear_trip()
                said.append("cleared a latched device-watchdog trip before starting")
        except (HalError, OSError):
            pass  # rigs without a status register
        self.release_vent()
        try:
            self.rig.set_pump(True)
        except (HalError, OSError) as exc:
            said.append(f"pump not switched on: {exc}")
        return said

    # -- venting -----------------------------------------------------------------------------------
    def vent(self) -> list[Notice]:
        """Open every channel to atmosphere; a failed command is reported (the device watchdog vents)."""
        try:
            self.rig.vent(True)
            self.vent_ok = True
        except (HalError, OSError) as exc:
            self.vent_ok = False
            return [Notice("vent", f"vent command failed ({exc}); the device watchdog vents the rig")]
        return []

    def vent_direct(self) -> None:
        """Vent from any thread, whatever goes wrong (close, e-stop without a loop, the loop watchdog)."""
        try:
            self.rig.vent(True)
            self.vent_ok = True
        except Exception:  # the last resort must not raise; the device watchdog vents the rig
            self.vent_ok = False

    def release_vent(self) -> None:
        """Close the vent so setpoints take effect; raises :class:`ControllerError` when the rig refuses."""
        try:
            self.rig.vent(False)
            self.vent_ok = False
        except (HalError, OSError) as exc:
            raise ControllerError(f"cannot release the vent: {exc}") from exc

    def hold_vented(self) -> list[Notice]:
        """In a vented state: vent until confirmed, then feed the device watchdog."""
        if not self.vent_ok:
            return self.vent()
        try:
            self.rig.feed_watchdog()
        except (HalError, OSError):
            self.vent_ok = False
        return []
