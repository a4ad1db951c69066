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
from hal.errors import HalError, LinkError, LinkLost
from hal.roles import DigitalOutput, Rig, RigStatus
from kinematics.names import CHANNELS

N = len(CHANNELS)
#: How often the status bits are read with a request of their own while the rig is commanded, ns (a
#: rig whose readings carry them, the valve board's READ, has them every cycle for free).
STATUS_PERIOD_NS = 50_000_000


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
        # the device's own status while the rig is commanded (item: a device that trips is a fault)
        self.writing = False  # the last actuate wrote setpoints (not vented)
        self.feeding = True  # False while a FAULT is latched: the device watchdog is left to starve
        self._status_due_ns = 0  # when the status bits are next read with a request of their own
        self._status_readable = True  # False once the rig says it has no status register

    def reset(self, controller: ChannelController) -> None:
        """A new trial: commands start from zero, with the trial's control law."""
        self.controller = controller
        self.command = np.zeros(N)

    # -- the cycle ---------------------------------------------------------------------------------
    def read(self, now_ns: int) -> Reading:
        """Read all nine pressures and check them. A lost link trips at once; another failed read is a
        missing reading, which trips only once the sensor timeout passes."""
        reading = Reading(None)
        status = None
        try:
            sample = self.rig.read_pressures()
            reading.kpa = np.asarray(sample.kpa, dtype=float)
            status = getattr(sample, "status", None)
            if self.writing:
                status = self._status(now_ns, status)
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
        reading.trip = reading.trip or check or (device_trip(status) if self.writing else None)
        return reading

    def _status(self, now_ns: int, status: RigStatus | None) -> RigStatus | None:
        """The status bits of this cycle: the reading's, else a request of their own every
        :data:`STATUS_PERIOD_NS` (a rig without a status register is not asked again)."""
        if status is not None or not self._status_readable or now_ns < self._status_due_ns:
            return status
        self._status_due_ns = now_ns + STATUS_PERIOD_NS
        try:
            return self.rig.read_status()
        except LinkLost:
            raise
        except LinkError:
            return None  # a bad or refused reply: asked again next period
        except HalError:
            self._status_readable = False  # no [status] register: nothing to watch
            return None

    def actuate(
        self, target: np.ndarray, measured: np.ndarray, dt: float, *, regulate: bool, vented: bool
    ) -> Actuation:
        """Shape ``target`` (9,) kPa (limits, slew over ``dt`` s), run the control law on ``measured`` when
        ``regulate`` (else pass the command through), and write it; or, ``vented``, keep the rig vented."""
        self.command = self.safety.shape(target, self.command, dt)
        self.writing = not vented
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
        self._status_due_ns = 0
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

    def withhold_watchdog(self) -> None:
        """A FAULT latched: stop feeding the device watchdog, retries and reconnections included, so a
        device the vent did not reach vents itself within its timeout (until :meth:`release_vent`)."""
        self.feeding = False
        self.rig.withhold_watchdog()

    def release_vent(self) -> None:
        """Close the vent so setpoints take effect (the device watchdog fed again; a latched device
        trip cleared first, or the setpoints would not act); raises :class:`ControllerError` when the
        rig refuses."""
        self.feeding = True
        self.rig.resume_watchdog()
        try:
            if self.rig.read_status().watchdog_tripped:
                self.rig.clear_trip()
        except LinkLost as exc:
            raise ControllerError(f"cannot release the vent: {exc}") from exc
        except (HalError, OSError):
            pass  # rigs without a status register
        try:
            self.rig.vent(False)
            self.vent_ok = False
        except (HalError, OSError) as exc:
            raise ControllerError(f"cannot release the vent: {exc}") from exc

    def hold_vented(self) -> list[Notice]:
        """In a vented state: vent until confirmed, then feed the device watchdog."""
        if not self.vent_ok:
            return self.vent()
        if not self.feeding:
            return []  # a FAULT latched: the device watchdog is left to trip (docs/safety.md)
        try:
            self.rig.feed_watchdog()
        except (HalError, OSError):
            self.vent_ok = False
        return []


def device_trip(status: RigStatus | None) -> Trip | None:
    """A trip when the device reports it has vented by itself: its watchdog tripped or a relief valve
    opened (the status bits of rig.toml's ``[status]``)."""
    if status is None:
        return None
    if status.watchdog_tripped:
        return Trip(
            f"device watchdog tripped (status bit watchdog_tripped, word {status.raw}): the device "
            "vented itself; check the link and the loop timing",
            "status:watchdog_tripped",
        )
    if status.relief_open:
        return Trip(
            f"relief valve open (status bit relief_open, word {status.raw}): a chamber passed the "
            "relief pressure; check the supply and the setpoints",
            "status:relief_open",
        )
    return None
