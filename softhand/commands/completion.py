"""``softhand completion bash|zsh|fish``: print the shell's completion script (README.md: installing it).

The script is made from this very parser (:mod:`softhand.completion`), so it offers what the installed
softhand accepts; print it again after an update.
"""

from __future__ import annotations

import argparse

from softhand.completion import SHELLS, script


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "completion",
        help="print the shell completion script for bash, zsh or fish",
        description=(
            "Print a completion script for SHELL: subcommands, options, their choices and file names on "
            "TAB. The script is static (TAB never starts Python); install it once, as README.md shows, and "
            "again after updating softhand."
        ),
    )
    p.add_argument("shell", choices=SHELLS, help="the shell to complete in")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from softhand.cli import build_parser  # the whole parser, as `softhand` builds it

    print(script(args.shell, build_parser()), end="")
    return 0
