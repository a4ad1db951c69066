"""The report's PNG plots (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from analysis.human import HUMAN_FINGERS, ROBOT_TO_HUMAN
from analysis.result import AnalysisResult
from kinematics.names import CHANNELS, FINGER_LABELS, FINGERS, PALM

COLOURS = dict(zip(CHANNELS, plt.get_cmap("tab10").colors, strict=False))


def _pressure_axes(ax, channel: str) -> None:
    """One channel's panel of a pressure–angle figure: its axis labels, grid and tick size."""
    ax.set_xlabel("pressure (kPa)", fontsize=8)
    ax.set_ylabel("θ (deg)" if channel in FINGERS else "φ_P (deg)", fontsize=8)
    ax.grid(alpha=0.3)
    ax.tick_params(labelsize=7)


def _stage_marks(ax, result: AnalysisResult, tau: bool = False) -> None:
    """Dashed lines at each stage start, the stage name above; bidirectional stages shaded."""
    t0, t1 = result.run.time_s[0], result.run.time_s[-1]
    for st in result.stages:
        a, b = st.start_s, st.end_s
        if tau:
            a, b = (a - t0) / (t1 - t0), (b - t0) / (t1 - t0)
        if st.name in result.config.stages.bidirectional:
            ax.axvspan(a, b, color="0.9", zorder=0)
        ax.axvline(a, color="0.4", ls="--", lw=0.8)
        ax.text(a, 1.0, f" {st.name}", transform=ax.get_xaxis_transform(), fontsize=7, va="bottom", ha="left")


def _legend_outside(ax, **kw) -> None:
    """The legend right of the axes, never over the data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=7, **kw)


#: The figures' resolution, dots per inch. They are laid out at the resolution they are saved at: laid out
#: at matplotlib's default (100) and saved at another, every label's text was measured twice (a tenth to a
#: quarter of the report's drawing time).
DPI = 110


def _subplots(*args, **kwargs):
    """``plt.subplots`` at :data:`DPI`."""
    return plt.subplots(*args, dpi=DPI, **kwargs)


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_angles(result: AnalysisResult, path: Path) -> Path:
    t = result.run.time_s
    phi_min = result.config.deflection.min_theta_deg
    fig, axes = _subplots(3, 1, figsize=(10, 9), sharex=True)
    series = [
        (axes[0], FINGERS, result.run.theta_deg, result.smoothed, "finger bending θ (deg)"),
        (
            axes[1],
            FINGERS,
            result.phi_defined,
            result.smoothed_phi,
            f"finger deflection φ (deg)\nwhere |θ| ≥ {phi_min:g}°",
        ),
        (axes[2], PALM, {p: result.run.phi_deg[p] for p in PALM}, result.smoothed, "palm bending φ_P (deg)"),
    ]
    for ax, names, raw, smooth, label in series:
        for n in names:
            ax.plot(t, raw[n], ".", ms=2, color=COLOURS[n], alpha=0.35)
            ax.plot(t, smooth[n].values, "-", lw=1.4, color=COLOURS[n], label=f"{n} {FINGER_LABELS[n]}")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        _legend_outside(ax)
        _stage_marks(ax, result)
    w = result.config.smoothing
    axes[-1].set_xlabel("time since trial start (s)")
    fig.suptitle(
        f"Angles over time: dots measured, lines Savitzky–Golay (order {w.polyorder}, window "
        f"{w.window_frames} frames); shaded: bidirectional status (s = 1)\n"
        f"φ is left out where the finger bends less than {phi_min:g}° (its direction is undefined "
        "near θ = 0)",
        fontsize=11,
    )
    fig.tight_layout()
    return _save(fig, path)


def plot_loops(result: AnalysisResult, path: Path) -> Path:
    fig, axes = _subplots(3, 3, figsize=(11, 10))
    for ax, c in zip(axes.ravel(), CHANNELS, strict=True):
        loop = result.loops[c]
        p = result.run.pressure_kpa[c]
        a = result.smoothed[c].values
        hold = ~(loop.loading_mask | loop.unloading_mask)
        ax.plot(p[hold], a[hold], ".", ms=2, color="0.7", label="hold")
        ax.plot(p[loop.loading_mask], a[loop.loading_mask], ".", ms=3, color="tab:red", label="loading")
        ax.plot(
            p[loop.unloading_mask], a[loop.unloading_mask], ".", ms=3, color="tab:blue", label="unloading"
        )
        for fit, colour in ((loop.loading, "darkred"), (loop.unloading, "navy")):
            if fit is not None:
                g = np.linspace(*fit.pressure_range_kpa, 50)
                ax.plot(g, fit(g), "-", color=colour, lw=1.2)
        r2 = [
            f"{fit.r2:.3f}" if fit is not None and np.isfinite(fit.r2) else "n/a"
            for fit in (loop.loading, loop.unloading)
        ]
        h = f"{loop.hysteresis_max_deg:.1f}°" if np.isfinite(loop.hysteresis_max_deg) else "n/a"
        ax.set_title(f"{c} {FINGER_LABELS[c]}: R² {r2[0]}/{r2[1]}, hyst. {h}", fontsize=8)
        _pressure_axes(ax, c)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(
        "Pressure–angle loops per channel (red loading, blue unloading; lines: fitted model per branch)"
    )
    fig.tight_layout()
    return _save(fig, path)


def _law_panel(ax, result: AnalysisResult, c: str) -> None:
    """One channel: the measured frames by branch, the identified law's two static branches and its angle
    along the run (curve, play and lag), or the reason it has none. The frames' angles are those the law
    was fitted to (analysis.actuator_fit.fitted_angle: no frame with too few views), less the error the
    reconstruction shares with the channel's resting partners (actuation.identify), so that their scatter
    about the law is the residual; the frames the fit left out (outliers) are crosses."""
    from actuation import Branch  # the law's branches
    from analysis.actuator_fit import fitted_angle

    loop = result.loops[c]
    laws = result.law_fits
    fit = laws.fits.get(c) if laws is not None else None
    p, a = result.run.pressure_kpa[c], fitted_angle(result.run, c)
    kept = np.ones(a.shape, bool)
    if fit is not None and fit.shared_deg.shape == a.shape:
        a = a - fit.shared_deg
        kept = fit.used
    for mask, colour, label in (
        (loop.loading_mask, "tab:red", "loading"),
        (loop.unloading_mask, "tab:blue", "unloading"),
    ):
        ax.plot(p[mask & kept], a[mask & kept], ".", ms=3, color=colour, alpha=0.6, label=label)
    hold = ~(loop.loading_mask | loop.unloading_mask) & kept
    ax.plot(p[hold], a[hold], ".", ms=2, color="0.7", label="hold")
    out = ~kept & np.isfinite(a) & np.isfinite(p)
    if out.any():
        ax.plot(p[out], a[out], "x", ms=3, color="0.4", label="left out of the fit")
    if fit is None:
        note = laws.notes.get(c, "not fitted") if laws is not None else "not fitted"
        ax.set_title(f"{c} {FINGER_LABELS[c]}: no law", fontsize=8)
        # wrapped to the panel by hand and left out of the layout: matplotlib's wrap follows the figure's
        # width, and a note of a few hundred characters then left tight_layout no room for the axes
        text = textwrap.fill(textwrap.shorten(note, 400, placeholder=" …"), 48)
        ax.text(0.5, 0.5, text, transform=ax.transAxes, fontsize=6, ha="center", va="center").set_in_layout(
            False
        )
        return
    law = fit.law
    g = np.linspace(*law.range_kpa, 120)
    ax.plot(
        g, [law.theta_deg(x, Branch.LOADING) for x in g], "-", color="darkred", lw=1.3, label="law, loading"
    )
    ax.plot(
        g, [law.theta_deg(x, Branch.UNLOADING) for x in g], "-", color="navy", lw=1.3, label="law, unloading"
    )
    ax.set_title(
        f"{c} {FINGER_LABELS[c]}: RMS {fit.stats.residual_rms_deg:.2f}°, hyst. {law.hysteresis_deg:.2f}°, "
        f"{laws.sensitivity(c):.2f}× nominal",
        fontsize=8,
    )


def plot_laws(result: AnalysisResult, path: Path) -> Path:
    """Per channel the identified pressure → angle law over the measured loop."""
    fig, axes = _subplots(3, 3, figsize=(11, 10))
    for ax, c in zip(axes.ravel(), CHANNELS, strict=True):
        _law_panel(ax, result, c)
        _pressure_axes(ax, c)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(
        "Identified pressure → angle laws (lines: the law's loading and unloading branches) over the measured "
        "frames\n(dots: reconstructed angle, less the error shared with the resting partners, against the "
        "measured pressure; red loading, blue unloading; crosses: frames the fit left out)"
    )
    fig.tight_layout()
    return _save(fig, path)


def plot_contributions(result: AnalysisResult, path: Path) -> Path:
    groups = ["trial"] + [st.name for st in result.stages]
    human = result.human
    fig, axes = _subplots(1, len(groups), figsize=(max(9.0, 2.6 * len(groups) + 1), 4.4), sharey=True)
    axes = np.atleast_1d(axes)
    names = list(ROBOT_TO_HUMAN)[:5]
    x = np.arange(len(names))
    for ax, g in zip(axes, groups, strict=True):
        robot = result.shares_matched if g == "trial" else result.shares_matched_by_stage[g]
        ax.bar(x - 0.2, [robot[f] for f in names], 0.4, color="tab:orange", label="soft hand")
        if human is not None:
            hs = human.shares if g == "trial" else human.shares_by_stage[g]
            ax.bar(x + 0.2, [hs[ROBOT_TO_HUMAN[f]] for f in names], 0.4, color="tab:gray", label="human hand")
        ax.set_xticks(x, [f"{f}\n{ROBOT_TO_HUMAN[f]}" for f in names], fontsize=7)
        ax.set_title(g, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("share of total bending")
    axes[0].legend(fontsize=7)
    title = "Finger contributions to the total bending, soft vs human hand, per stage"
    fig.suptitle(
        title
        + ("" if human is not None else " (no human data)")
        + "\nF1–F5 compared; F6 (vice thumb) has no "
        "human counterpart",
        fontsize=11,
    )
    fig.tight_layout()
    return _save(fig, path)


def plot_correlation(result: AnalysisResult, path: Path) -> Path:
    human = result.human
    assert human is not None
    fig, (ax0, ax1) = _subplots(1, 2, figsize=(12, 4.8), gridspec_kw={"width_ratios": [1, 1.6]})
    m = np.array([[human.matrix[f][h].r for h in HUMAN_FINGERS] for f in FINGERS])
    im = ax0.imshow(m, vmin=-1, vmax=1, cmap="RdBu_r")
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            ax0.text(
                j,
                i,
                "n/a" if not np.isfinite(m[i, j]) else f"{m[i, j]:.2f}",
                ha="center",
                va="center",
                fontsize=7,
            )
    ax0.set_xticks(range(5), [f"HF {h}" for h in HUMAN_FINGERS], rotation=30, fontsize=7)
    ax0.set_yticks(range(6), [f"SF {f} {FINGER_LABELS[f]}" for f in FINGERS], fontsize=7)
    ax0.set_title("Pearson r, whole trial (soft finger × human finger)", fontsize=9)
    fig.colorbar(im, ax=ax0, fraction=0.046)
    for f, r in human.sliding.items():
        ax1.plot(human.sliding_tau, r, color=COLOURS[f], label=f"SF {f} – HF {ROBOT_TO_HUMAN[f]}")
    _stage_marks(ax1, result, tau=True)
    ax1.set_ylim(-1.05, 1.05)
    ax1.set_xlim(0, 1)
    ax1.set_xlabel("normalised time τ (window centre)")
    ax1.set_ylabel("sliding-window Pearson r")
    frac = result.config.correlation.window_fraction
    ax1.set_title(
        f"Dynamic correlation of matched fingers (window {frac:.0%} of the trial)", fontsize=9, pad=14
    )
    ax1.grid(alpha=0.3)
    _legend_outside(ax1)
    fig.tight_layout()
    return _save(fig, path)


def _efficacy_lines(ax, x, eff, prefix: str = "") -> None:
    ax.plot(x, eff.Q_S, color="tab:blue", lw=3, alpha=0.6, label=f"{prefix}Q_S single-direction")
    ax.plot(x, eff.Q_B, color="tab:green", lw=3, alpha=0.6, label=f"{prefix}Q_B bidirectional (extra)")
    ax.plot(x, eff.Q, color="tab:red", lw=1.2, label=f"{prefix}Q = Q_S + Q_B")


def plot_efficacy(result: AnalysisResult, path: Path) -> Path:
    t = result.run.time_s
    human = result.human
    kinds = [k for k in ("bending", "distance") if k in result.efficacy_by_kind]
    rows = 1 + len(kinds)
    fig, axes = _subplots(rows, 1, figsize=(10, 3.4 * rows), squeeze=False)
    ax = axes[0, 0]
    _efficacy_lines(ax, t, result.efficacy)
    _stage_marks(ax, result)
    ax.set_xlabel("time since trial start (s)")
    ax.set_ylabel("efficacy coefficient")
    ax.set_title(
        "Soft hand, all indexes: Q_S, Q_B and Q over the trial (shaded: bidirectional status, s = 1)",
        fontsize=9,
        pad=14,
    )
    ax.grid(alpha=0.3)
    _legend_outside(ax)
    names = {"bending": "bending-angle indexes", "distance": "thumb-to-fingertip distance indexes"}
    for row, kind in enumerate(kinds, start=1):
        ax = axes[row, 0]
        t0, t1 = t[0], t[-1]
        tau = human.alignment.robot_tau(t) if human is not None else (t - t0) / (t1 - t0)
        _efficacy_lines(ax, tau, result.efficacy_by_kind[kind], "soft ")
        if human is not None and kind in human.efficacy_by_kind:
            ax.plot(
                human.alignment.human_tau(human.seq.time_s),
                human.efficacy_by_kind[kind].Q,
                color="black",
                lw=1.4,
                label="human Q (single-direction status)",
            )
        _stage_marks(ax, result, tau=True)
        ax.set_xlim(0, 1)
        ax.set_xlabel("normalised time τ")
        ax.set_ylabel("efficacy coefficient")
        ax.set_title(f"{names[kind].capitalize()}: soft vs human hand on normalised time", fontsize=9, pad=14)
        ax.grid(alpha=0.3)
        _legend_outside(ax)
    fig.tight_layout()
    return _save(fig, path)


def write_plots(result: AnalysisResult) -> dict[str, Path]:
    out = result.out_dir
    files = {
        "angles": plot_angles(result, out / "angles.png"),
        "pressure_angle": plot_loops(result, out / "pressure_angle.png"),
        "actuator_laws": plot_laws(result, out / "actuator_laws.png"),
        "contributions": plot_contributions(result, out / "contributions.png"),
        "efficacy": plot_efficacy(result, out / "efficacy.png"),
    }
    if result.human is not None:
        files["correlation"] = plot_correlation(result, out / "correlation.png")
    return files
