"""Ground truth for the learned models as a camera sees it: fingers show through the bottle's wall.

The renderer labels every pixel with the nearest thing drawn there, so a finger behind the translucent
bottle wall (alpha 0.35) is labelled "bottle" although it is plainly visible, and its ball counts as
hidden. The models are trained, and their masks scored, on what is visible: the labels of the same pose
rendered without the bottle, except where the bottle's opaque label band covers them.
"""

from __future__ import annotations

import numpy as np

from kinematics.names import FINGERS
from sim.render import LABEL_BOTTLE_LABEL, LABEL_MARKER, Realism, Renderer, RenderResult


def seen_labels(
    renderer: Renderer, result: RenderResult
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per view: label images (h, w) uint8 seen through the bottle wall, and tip visibility (6,) bool.

    ``result`` must have been rendered with ``labels=True``; without a bottle its own labels are returned.
    """
    if result.bottle is None:
        return result.labels, result.tips_visible
    bare = renderer.render(result.config, bottle=None, labels=True, realism=Realism.none())
    labels: dict[str, np.ndarray] = {}
    visible: dict[str, np.ndarray] = {}
    for name, lab in result.labels.items():
        opaque = lab == LABEL_BOTTLE_LABEL
        seen = bare.labels[name].copy()
        # the opaque band hides what is behind it; what is in front of it was drawn over it
        seen[opaque] = lab[opaque]
        labels[name] = seen
        vis = bare.tips_visible[name].copy()
        for i in range(len(FINGERS)):
            if vis[i]:
                ball = bare.labels[name] == LABEL_MARKER + i
                still = np.count_nonzero(ball & (seen == LABEL_MARKER + i))
                vis[i] = still >= 0.5 * max(1, np.count_nonzero(ball))
        visible[name] = vis
    return labels, visible
