"""The one exception base of :mod:`kinematics`."""

from __future__ import annotations


class KinematicsError(ValueError):
    """A hand geometry, configuration or workspace request that cannot be used.

    The message names the key or argument and what to change. ``exit_code`` lets the CLI
    report it as bad input (2) rather than as a crash.
    """

    exit_code = 2
