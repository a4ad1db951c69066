"""The guarded read of a text file a user gives: bounded size, no binary data, UTF-8."""

from __future__ import annotations

from pathlib import Path

from checked.errors import FileProblems, Problem

#: Larger than any config, trial or keypoint file we know of; a bigger file is a wrong file.
MAX_BYTES = 16 * 1024 * 1024


def read_text(path: str | Path, what: str = "file", max_bytes: int = MAX_BYTES) -> str:
    """The text of ``path``. Raises :class:`FileProblems` for a file over ``max_bytes``, one with NUL bytes
    (binary) or one that is not UTF-8. :class:`OSError` (missing, unreadable) passes through, so callers
    keep their own wording for it."""
    path = Path(path)
    with path.open("rb") as fh:
        data = fh.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise FileProblems(
            [Problem(str(path), None, "", f"larger than {max_bytes // 1024} kB; is this the {what}?")]
        )
    nul = data.find(b"\0")
    if nul >= 0:
        raise FileProblems(
            [Problem(str(path), None, "", f"binary data (a NUL byte at byte {nul}); give the {what} as text")]
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise FileProblems(
            [
                Problem(
                    str(path),
                    line,
                    "",
                    f"not UTF-8 text ({exc.reason} at byte {exc.start}); save it as UTF-8",
                )
            ]
        ) from None
    return text.removeprefix("\ufeff")
