"""The identification sweep through the simulated plant and camera in one process, frame by frame, off
the clock: the plant follows the sweep's setpoints at 100 Hz, each camera frame is rendered from the
plant's true pose, JPEG-coded as the simulated camera streams it and reconstructed by the same pipeline
as online; the fit sees the measured pressures and the reconstructed angles only. Nothing waits for a
core, so a loaded machine changes how long it takes, not its figures (``bench_identify``)."""

from __future__ import annotations

import cv2
import numpy as np

from actuation import nominal_laws
from actuation.identify import (
    ChannelFit,
    ChannelSweep,
    fit_channel,
    partner_channels,
    seen_enough,
    sensitivity,
)
from actuation.sweep import ChannelLimits, Sweep, plan_sweep
from kinematics.model import HandModel
from kinematics.names import CHANNELS, FINGERS
from sim.plant import Plant, PlantParams
from sim.render import Renderer
from vision.calib import load_calib, ortho_calib_path
from vision.reconstruct import Reconstructor
from vision.store import load_workspace

DT_NS = 10_000_000  # the control loop's 100 Hz


def setpoints(plan: Sweep) -> tuple[np.ndarray, np.ndarray]:
    """The sweep's setpoints (M, 9) kPa at the cycles' times (M,) s, as the runner commands them."""
    times, rows, level, now = [0.0], [np.zeros(len(CHANNELS))], np.zeros(len(CHANNELS)), 0.0
    for s in plan.steps:
        if s.kind == "mark":
            continue
        goal = level.copy()
        for c, v in (s.pressures_kpa or {}).items():
            goal[CHANNELS.index(c)] = v
        n = max(1, round(s.duration_s * 100))
        for k in range(1, n + 1):
            times.append(now + k * 0.01)
            rows.append(level + (goal - level) * k / n)
        now, level = now + n * 0.01, goal
    return np.asarray(times), np.asarray(rows)


def identify_offline(
    params: PlantParams,
    fps: float = 15.0,
    limits: ChannelLimits | None = None,
    truth: bool = False,
    vision_rms: dict[str, float] | None = None,
    law_rms: dict[str, float] | None = None,
) -> dict[str, ChannelFit]:
    """Every channel's fit from one sweep of a plant with ``params``, through the camera at ``fps``; with
    ``truth`` fitted to the plant's true angles at the same frames instead (the fit's own error, apart
    from the reconstruction's). ``vision_rms``, when given, is filled with each channel's RMS (degrees)
    of the reconstructed angle less the plant's true one over the frames its fit used: the share of the
    residual that is the reconstruction's (before the fit takes out the error it shares with the channel's
    partners). ``law_rms`` likewise with the identified law's angle less the plant's true one: how far the
    law is from the plant over the sweep, whatever the camera got wrong."""
    lim = limits or ChannelLimits(-60.0, 150.0, 600.0)
    plan = plan_sweep(dict.fromkeys(CHANNELS, lim))
    t, sp = setpoints(plan)
    model = HandModel()
    calib = load_calib(ortho_calib_path())
    renderer = Renderer(calib, model, seed=3)
    recon = Reconstructor(calib, model, load_workspace(model)[0])
    plant = Plant(params, seed=1)
    measured = np.empty_like(sp)
    frame_t, angles, true, views = [], [], [], []
    every = max(1, round(100 / fps))
    for k, row in enumerate(sp):
        plant.setpoint[:] = row
        plant.advance_to(k * DT_NS)
        measured[k] = plant.measured
        if k % every == 0:
            image = renderer.render(plant.hand_config()[1], frame_index=k // every).image
            _, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
            frame_t.append(t[k])
            true.append(plant.angle.copy())
            if truth:
                angles.append(plant.angle.copy())
                views.append(np.full(len(FINGERS), np.inf))
                continue
            rec = recon.reconstruct(cv2.imdecode(jpeg, cv2.IMREAD_COLOR))
            angles.append(np.concatenate([rec.theta_deg, rec.palm_deg]))
            views.append([len(rec.fingers[f].views) for f in FINGERS])
    ft, ang, seen = np.asarray(frame_t), np.asarray(angles), np.asarray(views, float)
    # as the run folder's fit reads them (analysis.actuator_fit): a finger's θ where enough views saw it,
    # every channel's pressure at the frames for its partners' rest
    ang[:, : len(FINGERS)] = seen_enough(ang[:, : len(FINGERS)], seen)
    at_frames = np.column_stack([np.interp(ft, t, measured[:, i]) for i in range(len(CHANNELS))])
    nominal = nominal_laws()
    out = {}
    for i, c in enumerate(CHANNELS):
        partners = tuple(
            (ang[:, CHANNELS.index(q)], at_frames[:, CHANNELS.index(q)]) for q in partner_channels(c)
        )
        data = ChannelSweep(c, t, measured[:, i], ft, ang[:, i], partners)
        out[c] = fit_channel(data, nominal[c], range_kpa=plan.span_kpa[c])
        if vision_rms is not None:
            err = ang[out[c].used, i] - np.asarray(true)[out[c].used, i]
            vision_rms[c] = float(np.sqrt(np.mean(err**2)))
        if law_rms is not None:
            err = out[c].predicted_deg[out[c].used] - np.asarray(true)[out[c].used, i]
            law_rms[c] = float(np.sqrt(np.mean(err**2)))
    return out


def gains(fits: dict[str, ChannelFit]) -> dict[str, float]:
    nominal = nominal_laws()
    return {c: sensitivity(f.law, nominal[c]) for c, f in fits.items()}


__all__ = ["gains", "identify_offline"]
