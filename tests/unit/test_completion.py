"""The completion tree made from softhand's parser: every subcommand, option and choice is in it, and in
each shell's script (the shells themselves run in tests/system/test_completion.py)."""

from __future__ import annotations

import pytest

from softhand.cli import build_parser
from softhand.completion import SHELLS, describe, script


@pytest.fixture(scope="module")
def parser():
    return build_parser()


def test_the_tree_follows_the_parser(parser) -> None:
    root = describe(parser)
    commands = {c.key for c in root.walk()}
    assert {
        "softhand run",
        "softhand workspace build",
        "softhand workspace info",
        "softhand completion",
    } <= commands
    top = parser._subparsers._group_actions[0].choices
    assert set(root.subcommands) == set(top), "every subcommand, and nothing else"
    vision = root.subcommands["eval-vision"]
    camera = next(o for o in vision.options if "--camera" in o.flags)
    assert camera.takes_value and set(camera.choices) == {"pinhole", "ortho"}
    json_flag = next(o for o in root.subcommands["run"].options if "--json" in o.flags)
    assert not json_flag.takes_value and json_flag.help
    assert set(root.subcommands["schema"].positional_choices) == {
        "trial",
        "rig",
        "calib",
        "analysis",
        "actuators",
    }
    assert root.subcommands["run"].has_positionals and not root.subcommands["run"].positional_choices


@pytest.mark.parametrize("shell", SHELLS)
def test_every_command_and_option_is_in_each_script(parser, shell) -> None:
    text = script(shell, parser)
    for cmd in describe(parser).walk():
        for name in cmd.subcommands:
            assert name in text, (shell, name)
        for option in cmd.options:
            long = [f for f in option.flags if f.startswith("--")]
            spelled = long[0][2:] if shell == "fish" and long else (long or list(option.flags))[0]
            assert spelled in text, (shell, cmd.key, option.flags)


def test_an_unknown_shell_is_refused(parser) -> None:
    with pytest.raises(ValueError, match="bash, zsh, fish"):
        script("tcsh", parser)
