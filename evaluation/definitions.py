"""What the accuracy figures count, in words: shared by ``softhand eval-vision``, ``softhand reconstruct``
and their reports. A module of its own so that a command's help does not import the evaluation (the
renderer and the whole reconstruction) to print a sentence."""

from __future__ import annotations

RECONSTRUCTED = (
    "A frame counts as reconstructed when all six fingers are: the fingertip found in at least two views "
    "that agree within 2.5 mm, and the workspace mapping explaining it within its residual limit "
    "(4 mm); the palm angles then follow from the fingers they carry. Angle errors are taken over the "
    "fingers that were reconstructed."
)
