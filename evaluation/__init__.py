"""Accuracy of the reconstruction against known truth: ``softhand eval-vision``'s harness
(:mod:`evaluation.vision_eval`), the render truth it scores against (:mod:`evaluation.truth`,
:mod:`evaluation.scoring`), the hard test conditions (:mod:`evaluation.conditions`) and the simulated rig's
ground-truth channel for online runs (:mod:`evaluation.rig_truth`).

It sits above ``vision`` and ``sim``: nothing in the product imports it but the command line.
"""
