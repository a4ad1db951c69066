"""The hard conditions of ``softhand eval-vision --hard``: what breaks colour thresholds in a real tank.

A bottle in the grasp occludes the hand in every frame (``sim.render.Bottle.random``), and the tank
is murkier and worse lit than :meth:`sim.render.Realism.noisy`: stronger turbidity, lighting that
drifts ±30 % per mirror path with colour casts of ±25 grey levels per channel (enough to move the
orange markers' hue and the fingers' saturation across fixed thresholds), twice the bubbles, more blur
and sensor noise.
"""

from __future__ import annotations

from sim.render import Realism

HARD_REALISM = Realism(
    noise_sigma=8.0,
    blur_sigma=1.2,
    lighting=0.30,
    colour_shift=25.0,
    turbidity=0.40,
    bubbles=40,
)
