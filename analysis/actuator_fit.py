"""The identified pressure → angle law of each channel of a run (``softhand identify``'s fit, for any run).

The data are the run's own: the control loop's pressures (samples.csv, 100 Hz; frames.csv's pressures at
the frames when there is no samples.csv) and the reconstructed angles (frames.csv: θ of a finger, φ of a
palm actuator; frames where the finger was not reconstructed are left out). Nothing of the simulator's
truth is read. A channel is fitted only when its pressure moved by at least ``MIN_SWEEP_KPA`` and enough
frames saw its angle; the others get a note saying why not.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from actuation import ActuationError, SaturatingBacklashLaw, nominal_laws
from actuation.errors import TooFewFrames
from actuation.identify import (
    ChannelFit,
    ChannelSweep,
    fit_channel,
    partner_channels,
    seen_enough,
    sensitivity,
)
from analysis.runfolder import RunData
from kinematics.names import CHANNELS, FINGERS

#: A channel whose pressure moved less than this (kPa) over the run is not fitted: no loop to fit.
MIN_SWEEP_KPA = 20.0


@dataclass(frozen=True)
class LawFits:
    """The fits of a run, by channel, and for every channel not fitted the reason (``notes``); ``short``
    the channels among those that had too few camera frames (a slower sweep would give them more)."""

    fits: dict[str, ChannelFit]
    notes: dict[str, str]
    nominal: dict[str, SaturatingBacklashLaw]
    short: frozenset[str] = frozenset()

    def sensitivity(self, channel: str) -> float:
        """The fitted law's bending per kPa at low pressure relative to the nominal law's."""
        return sensitivity(self.fits[channel].law, self.nominal[channel])


def channel_sweep(run: RunData, channel: str) -> ChannelSweep:
    """The data of ``channel`` in ``run``: its pressures over time, its reconstructed angle per frame (a
    finger's only where enough views saw its tip), and its partners' angles and pressures per frame."""
    s = run.samples
    if s is not None and np.isfinite(s[f"{channel}_pressure_kpa"]).sum() >= 2:
        t, p = s["time_s"], s[f"{channel}_pressure_kpa"]
    else:
        t, p = run.time_s, run.pressure_kpa[channel]
    partners = tuple((fitted_angle(run, c), run.pressure_kpa[c]) for c in partner_channels(channel))
    return ChannelSweep(channel, t, p, frame_times(run), fitted_angle(run, channel), partners)


def frame_times(run: RunData) -> np.ndarray:
    """Each frame's time (N,) s for the fit: its exposure where the camera stamped it (frames.csv's
    exposure_s), else its arrival less the stamped frames' median delay; the arrival (time_s) alone where
    fewer than half the frames are stamped (another camera, an older run folder). Timed by arrival, a frame
    is late by the rendering, coding and transport, by an amount that varies with the machine's load, and
    the fit's one camera delay cannot take the variation out: in a sweep it reads as hysteresis."""
    t, exp = run.time_s, run.exposure_s
    if exp is None or np.isfinite(exp).sum() < 0.5 * max(1, np.isfinite(t).sum()):
        return t
    stamped = np.isfinite(exp) & np.isfinite(t)
    return np.where(np.isfinite(exp), exp, t - float(np.median(t[stamped] - exp[stamped])))


def fitted_angle(run: RunData, channel: str) -> np.ndarray:
    """The angle (frames,) degrees a channel's law is fitted to: a finger's θ, NaN in frames where fewer
    views than the fit asks saw its tip (actuation.identify.seen_enough), a palm actuator's φ."""
    if channel in FINGERS:
        return seen_enough(run.theta_deg[channel], run.views.get(channel))
    return np.asarray(run.phi_deg[channel], float)


def fit_run(
    run: RunData,
    channels: Iterable[str] = CHANNELS,
    *,
    ranges_kpa: Mapping[str, tuple[float, float]] | None = None,
) -> LawFits:
    """The law of each of ``channels`` fitted from ``run``, starting from the nominal laws; ``ranges_kpa``
    the pressure range each law is valid over (default: the pressures the channel saw)."""
    nominal = nominal_laws()
    fits: dict[str, ChannelFit] = {}
    notes: dict[str, str] = {}
    short: set[str] = set()
    for c in channels:
        data = channel_sweep(run, c)
        p = data.pressure_kpa[np.isfinite(data.pressure_kpa)]
        if p.size == 0 or float(np.ptp(p)) < MIN_SWEEP_KPA:
            moved = float(np.ptp(p)) if p.size else 0.0
            notes[c] = f"the pressure moved {moved:.0f} kPa (< {MIN_SWEEP_KPA:.0f}): no loop to fit"
            continue
        try:
            fits[c] = fit_channel(data, nominal[c], range_kpa=(ranges_kpa or {}).get(c))
        except TooFewFrames as exc:
            notes[c] = str(exc)
            short.add(c)
        except ActuationError as exc:
            notes[c] = str(exc)
    return LawFits(fits, notes, nominal, frozenset(short))
