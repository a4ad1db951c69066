"""A ball's outline points moved to where the image's colour crosses half-way between the ball and what
lies beyond it, each point with its own two colours.

The ball mask is a colour threshold (:class:`vision.detect.ColourThresholds`): it meets a blurred edge
where the mix of ball and background first passes the threshold, and that place depends on the
background. Against the dark water the saturation threshold is passed near a half-and-half mix; against
a bright, grey finger it is passed at about a third of ball colour, so the mask reaches further out there.
Blur widens the gap, and a JPEG's chroma, stored at half resolution (4:2:0), blurs the colour by about a
pixel more: on JPEG frames the mask grew about a pixel into the fingers beside and in front of a ball, and
a cap's centre (its outline is part arc against the water, part cut against its finger) moved by as much.

Here each outline point looks along the ray from the ball's predicted centre: the colour a little inside
(``B``) and a little outside (``O``) the edge, and the place between them where the colour, projected on
``O − B``, is half-way. Any blur symmetric about the edge (the optics, anti-aliasing, JPEG's chroma and
luma alike) leaves that place on the edge, whatever the two colours, their shading or the noise. A point
whose two colours are too alike to tell apart (where two balls touch) or whose profile has no such place
near the mask's edge keeps its place.
"""

from __future__ import annotations

import numpy as np

from vision.kernels import edge_kernel

#: where along the ray (px from the mask's outline point, outward) the profile is sampled: the point runs
#: through the centre of the mask's last pixel, half a pixel inside the edge the mask found. The ends are
#: 2.5–3 px either side of that edge: a JPEG's chroma (4:2:0, each 2 × 2 pixels' colour averaged, then
#: smoothed back) spreads a colour edge over some 2 px either side, and ends 2–2.5 px from the edge took in
#: the other side's colour, unevenly around a ball (60 random poses: θ median 0.057° raw, 0.131° on the same
#: frames JPEG-coded at 90; with these ends 0.057° and 0.088°)
PROFILE_PX = np.arange(-2.5, 3.5001, 0.5)
#: how many samples at each end of :data:`PROFILE_PX` are averaged into the inside colour (2.5–3 px
#: inside the mask's edge) and the outside colour (2.5–3 px beyond it)
N_AVERAGED = 2
#: the least difference (grey levels, Euclidean over BGR) between the two colours for a point to move
MIN_CONTRAST = 40.0
#: the farthest (px) a point moves (a JPEG's mask runs up to a pixel and a half into a bright finger)
MAX_SHIFT_PX = 2.0
# the profile's start and step (px) and its sample count as the kernel takes them, read once
_T0, _STEP, _N_SAMPLES = float(PROFILE_PX[0]), float(PROFILE_PX[1] - PROFILE_PX[0]), len(PROFILE_PX)


def edge_points(image: np.ndarray, points: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The outline ``points`` (N, 2) px of one ball's mask (each through its last pixel's centre) moved
    along the ray from ``centre`` (2,) px to where ``image``'s colour ((h, w, 3) uint8, the same pixel
    frame) is half-way between the ball's and the background's there, less half a pixel (so the points
    keep the mask outline's convention); the points that cannot be placed so are returned as they were.
    Returns a new (N, 2) float array. Compiled: :func:`vision.kernels.edge_kernel`."""
    return edge_kernel(
        image,
        np.ascontiguousarray(points, dtype=float),
        float(centre[0]),
        float(centre[1]),
        _T0,
        _STEP,
        _N_SAMPLES,
        N_AVERAGED,
        MIN_CONTRAST,
        MAX_SHIFT_PX,
    )


__all__ = ["edge_points"]
