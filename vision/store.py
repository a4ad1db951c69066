"""Files of the application layer: hand geometry tables and the workspace database cache.

``kinematics`` does no I/O; this module reads a geometry TOML into a :class:`HandGeometry` and keeps the
workspace database as an ``.npz`` beside the geometry fingerprint and size it was built for, so a changed
geometry or size rebuilds it instead of silently using a stale one.
"""

from __future__ import annotations

import os
import tempfile
import tomllib
from pathlib import Path

import numpy as np

from kinematics import HandGeometry, HandModel, KinematicsError
from kinematics.workspace import DEFAULT_POINTS, WorkspaceDatabase


class StoreError(Exception):
    """A geometry or workspace file that cannot be read; the message names the file and the fix."""

    exit_code = 2


def cache_dir() -> Path:
    """Where workspace databases are kept: ``$SOFTHAND_CACHE``, else ``$XDG_CACHE_HOME/softhand``."""
    if env := os.environ.get("SOFTHAND_CACHE"):
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "softhand"


def load_geometry(path: str | os.PathLike[str] | None) -> HandGeometry:
    """The default hand, or the hand of a geometry TOML (``[palm.P1]``, ``[fingers.F1]``, ``[body]``)."""
    if path is None:
        return HandGeometry()
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise StoreError(f"{path}: no such geometry file") from exc
    except tomllib.TOMLDecodeError as exc:
        raise StoreError(f"{path}: not valid TOML: {exc}") from exc
    if "hand" in data and isinstance(data["hand"], dict):
        data = data["hand"]
    try:
        return HandGeometry.from_dict(data, where=str(path))
    except KinematicsError as exc:
        raise StoreError(str(exc)) from exc


def workspace_path(geometry: HandGeometry, points: int, directory: Path | None = None) -> Path:
    return (directory or cache_dir()) / f"workspace-{geometry.fingerprint()}-{points}.npz"


def save_workspace(database: WorkspaceDatabase, path: Path) -> None:
    """Write atomically (temp file, then rename), so a reader never sees half a database."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp.npz", dir=path.parent)
    os.close(fd)
    try:
        np.savez_compressed(tmp, **database.to_arrays())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read_workspace(path: Path, rebuild: str = "softhand workspace build --force") -> WorkspaceDatabase:
    """The database stored at ``path``; :class:`StoreError` if it is missing or unreadable, saying to run
    ``rebuild`` (the command line that rebuilds this very file)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return WorkspaceDatabase.from_arrays({k: data[k] for k in data.files}, where=str(path))
    except FileNotFoundError as exc:
        raise StoreError(
            f"{path}: no workspace database here; build one with `softhand workspace build`"
        ) from exc
    except KinematicsError as exc:
        raise StoreError(f"{path}: cannot use the workspace database ({exc}); rebuild it") from exc
    except (OSError, ValueError, EOFError) as exc:
        # numpy's own text (e.g. its allow_pickle advice) would send the user the wrong way
        raise StoreError(
            f"{path}: cannot read the workspace database (damaged, or another kind of file); "
            f"rebuild it with `{rebuild}`"
        ) from exc


def load_workspace(
    model: HandModel | None = None,
    points: int = DEFAULT_POINTS,
    path: Path | None = None,
    rebuild: bool = False,
) -> tuple[WorkspaceDatabase, Path, bool]:
    """The workspace database for ``model`` at ``points`` per finger: from the cache when it matches,
    otherwise built and stored. Returns (database, path, built)."""
    model = model or HandModel()
    path = path or workspace_path(model.geometry, points)
    if path.exists() and not rebuild:
        try:
            database = read_workspace(path)
        except StoreError:
            database = None  # damaged: rebuilt below
        if database is not None and database.matches(model, points):
            return database, path, False
    database = WorkspaceDatabase.build(model, points)
    save_workspace(database, path)
    return database, path, True
