"""The ``softhand`` command line.

Each subcommand group lives in its own module under :mod:`softhand.commands` and exposes
``register(subparsers)``; the parser sets ``func`` on the namespace, which returns the exit code.
Errors meant for the user carry an ``exit_code`` attribute (every package's exception base does):
they are printed as one clear line instead of a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from softhand import __version__
from softhand.examples import add_examples

#: Each command and the module that registers it, in the order ``softhand --help`` lists them. A command
#: given on the line loads only its own module: ``softhand sim`` (started by every simulated-rig test and
#: by ``softhand run --sim``) then starts without importing numba, scipy or Dask for commands it is not.
COMMANDS: dict[str, str] = {
    "workspace": "softhand.commands.workspace",
    "run": "softhand.commands.run",
    "replay": "softhand.commands.run",
    "demo": "softhand.commands.demo",
    "identify": "softhand.commands.identify",
    "sim": "softhand.commands.sim",
    "analyze": "softhand.commands.analyze",
    "reconstruct": "softhand.commands.reconstruct",
    "compare": "softhand.commands.compare",
    "export": "softhand.commands.export",
    "eval-vision": "softhand.commands.vision",
    "calibrate": "softhand.commands.calibrate",
    "tui": "softhand.commands.tui",
    "schema": "softhand.commands.schema",
    "warm-up": "softhand.commands.warmup",
    "completion": "softhand.commands.completion",
}
#: Subcommand modules, in the order ``softhand --help`` lists them.
COMMAND_MODULES: tuple[str, ...] = tuple(dict.fromkeys(COMMANDS.values()))


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole parser, or with ``command`` (a key of :data:`COMMANDS`) only that command's module's."""
    parser = argparse.ArgumentParser(
        prog="softhand",
        description="Instrument software for water-hydraulic soft robotic hands.",
    )
    parser.add_argument("--version", action="version", version=f"softhand {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = (COMMANDS[command],) if command in COMMANDS else COMMAND_MODULES
    for name in modules:
        importlib.import_module(name).register(subparsers)
    for name, sub in subparsers.choices.items():
        add_examples(sub, name)
    return parser


def quiet_opencv() -> None:
    """OpenCV's and FFmpeg's own WARN lines off (errors stay): softhand says what went wrong in one line
    of its own, and a WARN before it only hides it. Set before OpenCV loads (it reads them once); a user's
    own setting wins."""
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "16")  # AV_LOG_ERROR


def main(argv: Sequence[str] | None = None) -> int:
    quiet_opencv()
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("softhand: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        code = getattr(exc, "exit_code", None)
        if code is None:
            raise
        print(f"softhand: error: {exc}", file=sys.stderr)
        return int(code)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
