"""Batch re-processing: reconstruct run folders, videos and image folders again, in chunks, on Dask.

:mod:`batch.inputs` finds what each input is and how many frames it has; :mod:`batch.chunks` cuts the inputs
into chunks of frame positions and keeps each chunk's finished rows on disk (which makes a batch resumable);
:mod:`batch.work` is what a worker runs for a chunk (it loads the calibration, the workspace database and the
detector's models once per worker process); :mod:`batch.engine` runs the chunks serially or on a
``dask.distributed`` cluster and merges them in frame order; :mod:`batch.manifest` records what a batch was made
from; :mod:`batch.dropped` reconstructs after a trial the frames its online reconstruction dropped;
:mod:`batch.compare` compares two reconstructions of the same frames. docs/reconstruct.md is the user's
description.
"""
