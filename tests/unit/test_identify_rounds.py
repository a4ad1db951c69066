"""``softhand identify``'s rounds: a channel with too few camera frames is marked short by the fit, and a
second, slower sweep's fit replaces the first's for the channels it swept, with its own run folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from actuation import nominal_laws
from actuation.errors import TooFewFrames
from actuation.identify import MIN_FRAMES, ChannelSweep, fit_channel
from analysis.actuator_fit import LawFits
from softhand.commands.identify import _combine, _Round


def test_too_few_frames_is_its_own_error_with_the_counts() -> None:
    t = np.arange(0.0, 10.0, 0.01)
    p = 100.0 * np.sin(t)
    ft = np.linspace(0.5, 9.5, MIN_FRAMES - 5)
    sweep = ChannelSweep("F1", t, p, ft, np.zeros_like(ft))
    with pytest.raises(TooFewFrames, match="--rate-kpa-s") as err:
        fit_channel(sweep, nominal_laws()["F1"])
    assert (err.value.frames, err.value.needed) == (MIN_FRAMES - 5, MIN_FRAMES)


def _round(name: str, fits: dict, notes: dict, short: set[str]) -> _Round:
    law_fits = LawFits(fits, notes, nominal_laws(), frozenset(short))
    return _Round(Path(name), Path(name) / "identify" / "frames.csv", {}, law_fits, f"{name} conditions")


def test_a_second_sweep_replaces_the_first_for_its_channels_only() -> None:
    first = _round(
        "run-1", {"F1": "fit F1 (1)", "F2": "fit F2 (1)"}, {"F3": "too few", "F4": "too few"}, {"F3", "F4"}
    )
    # the slower sweep of F3 and F4: F3 fitted now, F4 still short
    again = _round("run-2", {"F3": "fit F3 (2)"}, {"F4": "too few again"}, {"F4"})
    fits, runs = _combine([first, again])
    assert fits.fits == {"F1": "fit F1 (1)", "F2": "fit F2 (1)", "F3": "fit F3 (2)"}
    assert fits.notes == {"F4": "too few again"} and fits.short == frozenset({"F4"})
    assert runs == {"F1": Path("run-1"), "F2": Path("run-1"), "F3": Path("run-2"), "F4": Path("run-2")}


def test_one_round_is_taken_as_it_is() -> None:
    first = _round("run-1", {"F1": "fit"}, {"P1": "moved 3 kPa"}, set())
    fits, runs = _combine([first])
    assert fits.fits == {"F1": "fit"} and fits.notes == {"P1": "moved 3 kPa"} and not fits.short
    assert runs == {"F1": Path("run-1"), "P1": Path("run-1")}
