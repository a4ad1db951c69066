"""``manifest.json`` of a batch output: what it was made from, with what, and how far it got.

The *fingerprint* (inputs with their sizes and content hashes, the calibrations' hashes, the detector and its
model hashes, the chunk size, softhand's version) decides whether an output can be resumed: the same
fingerprint reuses the chunks already finished, another is refused unless ``--fresh``.
"""

from __future__ import annotations

import hashlib
import json
import platform
import time
from importlib import metadata
from pathlib import Path
from typing import Any

from batch.inputs import BatchInput

MANIFEST = "manifest.json"
#: the packages whose versions change a reconstruction
PACKAGES = (
    "softhand",
    "numpy",
    "scipy",
    "opencv-python-headless",
    "onnxruntime",
    "numba",
    "dask",
    "distributed",
)


def sha256(path: Path, limit: int | None = None) -> str:
    """The SHA-256 of a file (of its first ``limit`` bytes when given), hex."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        left = limit
        while chunk := fh.read(1 << 20 if left is None else min(1 << 20, left)):
            h.update(chunk)
            if left is not None:
                left -= len(chunk)
                if left <= 0:
                    break
    return h.hexdigest()


def _content(item: BatchInput) -> dict[str, Any]:
    """An input's identity: its stream/index hashes (runs), the video's hash, or the images' names and sizes."""
    if item.kind == "run":
        assert item.stream is not None
        return {
            "index_sha256": sha256(item.stream / "index.csv"),
            "stream_bytes": (item.stream / "stream.mjpeg").stat().st_size,
        }
    if item.kind == "video":
        return {"sha256": sha256(item.path), "bytes": item.path.stat().st_size}
    listing = "\n".join(f"{n} {(item.path / n).stat().st_size}" for n in item.files)
    return {"listing_sha256": hashlib.sha256(listing.encode()).hexdigest()}


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _models(detector: str | None) -> dict[str, str]:
    if detector != "learned":
        return {}
    models = Path(__file__).resolve().parent.parent / "vision" / "models"
    return {p.name: sha256(p) for p in sorted(models.glob("*.onnx"))}


def fingerprint(inputs: list[BatchInput], detector: str | None, chunk_frames: int) -> dict[str, Any]:
    """What makes two batches the same batch (see the module docstring)."""
    return {
        "inputs": [
            {
                "key": i.key,
                "path": str(i.path.resolve()),
                "kind": i.kind,
                "frames": i.frames,
                **_content(i),
                "calib": None if i.calib is None else str(i.calib.resolve()),
                "calib_sha256": None if i.calib is None or not i.calib.is_file() else sha256(i.calib),
            }
            for i in inputs
        ],
        "detector": detector or "from the calibration",
        "models": _models(detector),
        "chunk_frames": chunk_frames,
        "softhand": _versions()["softhand"],
    }


def write_manifest(out: Path, print_: dict[str, Any], status: str, extra: dict[str, Any]) -> None:
    """Write ``out/manifest.json`` (atomically)."""
    data = {"status": status, "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "versions": _versions()}
    data.update(fingerprint=print_, **extra)
    tmp = out / (MANIFEST + ".part")
    tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    tmp.replace(out / MANIFEST)


def read_manifest(out: Path) -> dict[str, Any] | None:
    path = out / MANIFEST
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None


__all__ = ["MANIFEST", "fingerprint", "read_manifest", "sha256", "write_manifest"]
