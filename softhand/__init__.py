"""softhand: instrument software for water-hydraulic soft robotic hands.

The application layer: the ``softhand`` command line and the file stores that sit above the
libraries ``kinematics``, ``hal``, ``vision``, ``controller``, ``analysis`` and ``tui``.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("softhand")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+source"
