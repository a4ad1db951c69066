"""A run folder cut off by a crash: said in one line each, and its recording repaired with rerun's own tool.

A controller that dies without closing its run folder (SIGKILL, power loss) leaves ``summary.json`` saying
``"complete": false`` and ``trial.rrd`` without the footer rerun writes on closing: rerun's reader then
reads it by a whole-file scan with a warning, ``rerun rrd verify`` refuses it, and a message the crash cut
in half makes the Python reader fail outright. :func:`repair_recording` rewrites such a file with
``rerun rrd filter --continue-on-error`` (no filter given: every chunk as it was, the cut message
dropped, a footer written), checks the result with ``rerun rrd verify`` and only then puts it in place,
keeping the cut file beside it as ``trial.rrd.partial`` (outside ``*.rrd``, so a viewer given ``RUN/*.rrd``
does not load the same recording twice). :func:`check_run_folder` gives what a reader of the folder
should know first, one line each (docs/run-folder.md, "A run cut off").

A folder still being written looks the same (``complete: false``, no footer yet): its recorder holds an
exclusive ``flock`` on ``samples.csv`` (:func:`lock_as_writer`) until it closes, and the kernel lets go of
it when the process dies however it dies, so :func:`being_recorded` tells a live run from a crashed one
and a live recording is never touched.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

from analysis.errors import AnalysisError

#: The files ``softhand run`` writes into every run folder (frames.csv is the one analysis needs).
RUN_FILES = ("trial.toml", "samples.csv", "frames.csv", "events.csv", "summary.json", "trial.rrd")
PARTIAL_SUFFIX = ".partial"
#: The file whose lock says a recorder is writing the folder.
LOCKED_FILE = "samples.csv"

try:  # POSIX; elsewhere a folder is never taken for a live one
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]


def lock_as_writer(fh) -> None:
    """Hold an exclusive advisory lock on the open file ``fh`` (the recorder's samples.csv) until it is
    closed or the process ends. Run folders are new, so it never waits; a lock already held is refused."""
    if fcntl is not None:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise AnalysisError(f"{fh.name}: another recorder is writing this run folder") from None


def being_recorded(run_dir: str | Path) -> bool:
    """Whether a live recorder holds the run folder's lock (False for a closed or crashed one)."""
    if fcntl is None:
        return False
    try:
        with (Path(run_dir) / LOCKED_FILE).open("rb") as fh:
            try:
                fcntl.flock(fh.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            with contextlib.suppress(OSError):
                fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
    except OSError:
        return False
    return False


def rerun_cli() -> str:
    """The ``rerun`` command installed with rerun-sdk (beside this Python), else the one on PATH."""
    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if not found:
        raise AnalysisError(
            "the rerun command is not installed (pip install rerun-sdk); it repairs recordings"
        )
    return found


def footer_problem(path: Path) -> str:
    """Why rerun cannot open ``path`` by its footer ("" when it can): no footer (cut off by a crash, or
    written by a rerun older than 0.24), a cut message, or no recording in it."""
    from rerun.chunk import RrdReader  # lazy: rerun's bindings load in ~1 s, only readers of a .rrd pay it
    from rerun.error_utils import RerunWarning

    with warnings.catch_warnings():
        # the warning says what the exception below says: the file has no footer
        warnings.simplefilter("ignore", RerunWarning)
        try:
            RrdReader(path).store()
        except RuntimeError as exc:
            text = str(exc)
            if "without footer" in text:
                return "no footer"
            if "exceeds file size" in text:
                return "no footer and its last message cut short"
            return f"unreadable ({text.rsplit(': ', 1)[-1]})"
        except ValueError:
            return "no recording in it"
    return ""


def _run(args: list[str], what: str) -> None:
    done = subprocess.run(args, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["no output"]
        raise AnalysisError(f"{what} failed (exit {done.returncode}: {tail[0]})")


def repair_recording(path: str | Path) -> str:
    """Repair the recording at ``path`` if it lacks its footer; "" when it needed none, else one line that
    says what was done (or why it could not be, and that rerun still reads the file as it is)."""
    path = Path(path)
    partial = path.with_name(path.name + PARTIAL_SUFFIX)
    if not path.exists() and partial.exists():
        os.replace(partial, path)  # an earlier repair stopped between its two renames: start again
    if not path.exists():
        return ""
    problem = footer_problem(path)
    if not problem:
        return ""
    rerun = rerun_cli()
    work = path.with_name(path.name + ".repairing")
    try:
        _run([rerun, "rrd", "filter", "--continue-on-error", "-o", str(work), str(path)], "rerun rrd filter")
        _run([rerun, "rrd", "verify", str(work)], "rerun rrd verify of the repaired copy")
        os.replace(path, partial)
        os.replace(work, path)
    except (AnalysisError, OSError) as exc:
        work.unlink(missing_ok=True)
        return f"{path}: {problem} (cut off by a crash?) and not repaired: {exc}; rerun reads it as it is"
    kept = f"{path.stat().st_size / 1e6:.1f} of {partial.stat().st_size / 1e6:.1f} MB"
    return (
        f"{path}: {problem} (cut off by a crash): rewritten by `rerun rrd filter --continue-on-error` "
        f"and verified ({kept}); the cut file is kept as {partial.name}"
    )


def check_run_folder(path: str | Path, *, repair: bool = True) -> list[str]:
    """What a reader of the run folder at ``path`` should know first, one line each: that it was cut off
    (``summary.json`` says ``complete: false``), the files ``softhand run`` writes that are missing, and
    the repair of a recording without its footer (``repair=False``: only said, the folder left as it is).
    Raises :class:`AnalysisError` when ``path`` is not a folder."""
    path = Path(path)
    if not path.is_dir():
        raise AnalysisError(f"run folder {path} does not exist or is not a folder")
    rrd = path / "trial.rrd"
    if being_recorded(path):
        return [f"{path}: still being recorded (its recorder holds {LOCKED_FILE}): read as far as it is"]
    if repair:
        recording = repair_recording(rrd)
    else:
        problem = footer_problem(rrd) if rrd.exists() else ""
        recording = f"{rrd}: {problem}; left as it is (rerun reads it as it is)" if problem else ""
    notes = []
    missing = [name for name in RUN_FILES if not (path / name).exists()]
    if missing:
        notes.append(f"{path}: missing {', '.join(missing)} (softhand run writes {', '.join(RUN_FILES)})")
    if _summary(path / "summary.json").get("complete") is False:
        notes.append(
            f"{path}: cut off: summary.json still says complete: false (the controller ended without "
            "closing the folder, e.g. killed); the tables hold what was flushed before the end"
        )
    if recording:
        notes.append(recording)
    return notes


def _summary(path: Path) -> dict:
    """summary.json as a dict, or {} when absent or unreadable (the analysis names a broken one)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}
