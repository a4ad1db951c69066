"""Every ``softhand COMMAND --help`` ends with examples, and the examples name real commands and options."""

from __future__ import annotations

import argparse
import re
import shlex

import pytest

from softhand.cli import build_parser


def _commands(parser: argparse.ArgumentParser, prefix: str = "") -> dict[str, argparse.ArgumentParser]:
    found: dict[str, argparse.ArgumentParser] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                full = f"{prefix} {name}".strip()
                inner = _commands(sub, full)
                found.update(inner or {full: sub})
    return found


COMMANDS = _commands(build_parser())


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_ends_with_examples_that_parse(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    text = COMMANDS[command].format_help()
    assert "\nexamples:\n" in text, f"softhand {command} --help has no examples"
    lines = [line.split("  #")[0].strip() for line in text.split("\nexamples:\n")[1].splitlines()]
    assert lines and all(line.startswith(f"softhand {command}") for line in lines), lines
    for line in lines:
        argv = shlex.split(line.split(">")[0])[1:]  # without the program and a shell redirection
        args = build_parser().parse_args(argv)  # a typo in an example's option exits here
        assert callable(args.func)


def test_defaults_are_stated_and_workspace_names_its_file_the_same_way() -> None:
    assert "default examples/trials" in COMMANDS["tui"].format_help()
    assert "default 8081" in COMMANDS["sim"].format_help()
    for command in ("workspace build", "workspace info"):
        assert "--path" in COMMANDS[command].format_help(), command


def test_tui_on_the_default_rig_says_to_use_sim_when_it_cannot_connect() -> None:
    from softhand.commands.tui import _hinting
    from tui.errors import TuiError

    def factory():
        raise ConnectionRefusedError("cannot connect to 127.0.0.1:5020")

    with pytest.raises(TuiError, match=r"127\.0\.0\.1:5020; no simulated rig running\? `softhand tui --sim`"):
        _hinting(factory, "no simulated rig running? `softhand tui --sim` starts one")()


def test_the_command_table_names_every_command_in_help_order_and_each_loads_alone() -> None:
    from softhand.cli import COMMANDS as TABLE

    whole = build_parser()
    top = next(a for a in whole._actions if isinstance(a, argparse._SubParsersAction))
    assert list(top.choices) == list(TABLE), "softhand.cli.COMMANDS is out of step with the modules"
    for name in TABLE:
        alone = build_parser(name)
        sub = next(a for a in alone._actions if isinstance(a, argparse._SubParsersAction))
        assert name in sub.choices
        assert sub.choices[name].format_help() == top.choices[name].format_help()


#: a dotted name of one of softhand's packages: a reader of --help cannot look it up
INTERNAL = re.compile(
    r"\b(?:actuation|analysis|batch|checked|controller|evaluation|hal|kinematics|sim|softhand|training|tui|vision)"
    r"\.[a-z_]+\b"
)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_help_names_no_internal_module(command: str) -> None:
    text = " ".join(COMMANDS[command].format_help().split())
    text = re.sub(r"\S+\.(?:toml|py|csv|json|md|rrd|png|html|npz|fish)\b", "", text)  # file names are fine
    assert not INTERNAL.search(text), f"softhand {command} --help names {INTERNAL.search(text).group(0)}"


def test_run_and_tui_take_the_rig_the_same_way() -> None:
    for command in ("run", "tui"):
        usage = COMMANDS[command].format_usage()
        assert "[--rig RIG] [--sim]" in usage, (command, usage)
    args = build_parser().parse_args(["tui", "--sim", "--rig", "my_rig.toml"])
    assert args.sim and str(args.rig) == "my_rig.toml"
