"""Identification on the simulated rig, through the camera: ``softhand identify --sim`` as a user runs it.

Printed per channel, each as a ratio to its target (≤ 1 meets it):

- the fit's residual RMS (measured θ − the identified law), target ≤ 1.0°;
- the identified hysteresis width against the simulator's true width 2·``hysteresis_deg``, target within
  0.5°;
- the identified gain (bending per kPa at low pressure, relative to the nominal law) against the
  simulator's true gain (its ``[sim.gain]`` table, :data:`sim.plant.DEFAULT_GAIN`), as an error in %;
- off the clock only: the RMS of the reconstructed angle less the simulator's true one over the frames
  each fit used (the reconstruction's error, before the fit takes out what it shares with the channel's
  partners: actuation.identify), and of the identified law's angle less the simulator's true one (how
  far the law is from the plant, whatever the camera got wrong);
- the frames each fit left out as outliers.

Then the same hand worn by 20 % (``[sim] wear = 0.2``): the identified gain should drop by 20 %, printed
as the ratio of the worn to the new gain per channel (target 0.80).

Twice: first off the clock (:mod:`benchmarks.identify_offline`: the plant, the renderer, the JPEG coding
and the reconstruction in one process, frame by frame: the fit's figures whatever the machine's load),
then through ``softhand identify --sim`` with its processes, sockets and HTTP camera at 30 fps (on a
loaded machine the sweep may fault; then that half says so).

The angles fitted are the reconstruction's (identify/frames.csv: the online one's, and the frames it dropped
reconstructed after the sweep from the stored stream), never the simulator's truth. The rig
file's link timeouts are raised (0.25 s a request, 0.45 s without a reading or a control cycle) so that a loaded machine
does not cut the sweep short: the figures here are the fit's, not the link's.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from actuation import nominal_laws
from actuation.identify import sensitivity
from kinematics.names import CHANNELS
from sim.plant import PlantParams
from sim.process import ROOT

RMS_TARGET_DEG = 1.0
WIDTH_TARGET_DEG = 0.5
WEAR = 0.2
OFFLINE_FPS = 15.0


def _rig(folder: Path, wear: float) -> Path:
    text = (ROOT / "examples" / "rigs" / "sim.toml").read_text(encoding="utf-8")
    text = text.replace("timeout_s = 0.05 ", "timeout_s = 0.25 ").replace(
        "sensor_timeout_s = 0.2 ", "sensor_timeout_s = 0.45 "
    )
    text = text.replace("[rig]\n", "[rig]\nloop_watchdog_s = 0.45\n", 1)
    text = re.sub(r"(?m)^\[sim\].*$", lambda m: f"{m.group(0)}\nwear = {wear}", text, count=1)
    path = folder / f"rig_wear{wear}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _identify(folder: Path, wear: float) -> dict:
    out = folder / f"actuators_wear{wear}.toml"
    cmd = [sys.executable, "-m", "softhand", "identify", "--sim", "--rig", str(_rig(folder, wear))]
    cmd += ["--out", str(out), "--runs", str(folder / "runs"), "--json"]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"softhand identify (wear {wear}) exited {proc.returncode}: {proc.stderr[-800:]}")
    return json.loads(proc.stdout)


def _table(new: dict, worn: dict, title: str) -> list[str]:
    """The per-channel lines of one pair of identifications (``{channel: {residual_rms_deg,
    hysteresis_deg, sensitivity, lag_s, camera_delay_s}}``, new and worn)."""
    params = PlantParams()
    true_width = 2.0 * params.hysteresis_deg
    lines = [
        f"{title}; true hysteresis width {true_width:.2f}° on every channel",
        "channel  RMS° (/1.0)   width° (Δ/0.5)   gain: identified / true (error)   worn/new (target 0.80)",
    ]
    worst = {"rms": 0.0, "width": 0.0, "gain": 0.0, "wear": 0.0}
    for i, c in enumerate(CHANNELS):
        m, w = new[c], worn[c]
        g_true = params.gain[i]
        err = m["sensitivity"] / g_true - 1.0
        ratio = w["sensitivity"] / m["sensitivity"]
        d_width = abs(m["hysteresis_deg"] - true_width)
        worst["rms"] = max(worst["rms"], m["residual_rms_deg"] / RMS_TARGET_DEG)
        worst["width"] = max(worst["width"], d_width / WIDTH_TARGET_DEG)
        worst["gain"] = max(worst["gain"], abs(err))
        worst["wear"] = max(worst["wear"], abs(ratio - (1.0 - WEAR)))
        lines.append(
            f"{c:7}  {m['residual_rms_deg']:.2f} ({m['residual_rms_deg'] / RMS_TARGET_DEG:.2f})   "
            f"{m['hysteresis_deg']:.2f} ({d_width / WIDTH_TARGET_DEG:.2f})      "
            f"{m['sensitivity']:.3f} / {g_true:.2f} ({err:+.1%})             {ratio:.3f}"
        )
    lines.append(
        f"worst: RMS {worst['rms']:.2f}× target, width error {worst['width']:.2f}× target, gain error "
        f"{worst['gain']:.1%}, worn/new off 0.80 by {worst['wear']:.3f}"
    )
    if all("vision_rms_deg" in new[c] for c in CHANNELS):
        lines.append(
            "reconstructed θ − the simulator's over the frames fitted (RMS°, the reconstruction's error "
            "before the partners' share is taken out): "
            + ", ".join(f"{c} {new[c]['vision_rms_deg']:.2f}" for c in CHANNELS)
        )
        lines.append(
            "identified law − the simulator's θ over the same frames (RMS°): "
            + ", ".join(f"{c} {new[c]['law_rms_deg']:.2f}" for c in CHANNELS)
        )
    if all("outliers" in new[c] for c in CHANNELS):
        lines.append(
            "frames left out as outliers / fitted: "
            + ", ".join(f"{c} {new[c]['outliers']}/{new[c]['frames']}" for c in CHANNELS)
        )
    lags = ", ".join(f"{c} {new[c]['lag_s']:.3f}/{new[c]['camera_delay_s']:.3f}" for c in CHANNELS)
    lines.append(f"lag / camera delay identified (true lag {params.bend_tau_s:.3f}), s: {lags}")
    return lines


def _offline(wear: float) -> dict:
    from benchmarks.identify_offline import identify_offline

    vision: dict[str, float] = {}
    law: dict[str, float] = {}
    fits = identify_offline(
        replace(PlantParams(), wear=wear), fps=OFFLINE_FPS, vision_rms=vision, law_rms=law
    )
    nominal = nominal_laws()
    return {
        c: {
            "vision_rms_deg": vision[c],
            "law_rms_deg": law[c],
            "outliers": f.stats.outliers,
            "frames": f.stats.samples,
            "residual_rms_deg": f.stats.residual_rms_deg,
            "hysteresis_deg": f.law.hysteresis_deg,
            "sensitivity": sensitivity(f.law, nominal[c]),
            "lag_s": f.law.lag_s,
            "camera_delay_s": f.stats.camera_delay_s,
        }
        for c, f in fits.items()
    }


def run() -> list[str]:
    t0 = time.process_time()
    lines = _table(
        _offline(0.0),
        _offline(WEAR),
        f"off the clock (plant, renderer, JPEG and reconstruction in one process, {OFFLINE_FPS:g} fps)",
    )
    lines.append(f"  (CPU {time.process_time() - t0:.0f} s)")
    with tempfile.TemporaryDirectory(prefix="bench-identify-") as tmp:
        try:
            new = _identify(Path(tmp), 0.0)
            worn = _identify(Path(tmp), WEAR)
        except RuntimeError as exc:
            return [*lines, f"softhand identify --sim: not measured: {exc}"]
    title = f"softhand identify --sim (sweep {new['run_dir'].rsplit('/', 1)[-1]}, 30 fps)"
    return [*lines, *_table(new["channels"], worn["channels"], title)]
