"""``softhand completion SHELL`` in the real shells: the printed script sourced by bash, fish and zsh (zsh
interactively in tmux, since its completion runs only in a line editor), then what TAB offers.

Nothing here runs softhand at TAB time: the scripts are static, so the words typed need no softhand on
the shell's PATH.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.system.tmux import TmuxTerminal

ROOT = Path(__file__).resolve().parents[2]
SOFTHAND = [sys.executable, "-m", "softhand"]

#: (words typed, TAB's offers that must be there, offers that must not); the last word is being completed
CASES = [
    (["softhand", "wor"], {"workspace"}, {"run"}),
    (["softhand", "workspace", ""], {"build", "info"}, {"run"}),
    (["softhand", "workspace", "build", "--p"], {"--points", "--path"}, {"--force"}),
    (["softhand", "eval-vision", "--camera", ""], {"pinhole", "ortho"}, set()),
    (["softhand", "schema", ""], {"trial", "rig", "calib", "analysis"}, set()),
    (["softhand", "run", "--rig", "x.toml", "--s"], {"--sim", "--serve"}, {"--rig"}),
    (
        ["softhand", "run", "--rig", str(ROOT / "examples" / "rigs" / "si")],
        {str(ROOT / "examples/rigs/sim.toml")},
        set(),
    ),
    (["softhand", "completion", ""], {"bash", "zsh", "fish"}, set()),
]


@pytest.fixture(scope="module")
def scripts(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("completion")
    out = {}
    for shell in ("bash", "zsh", "fish"):
        text = subprocess.run(
            [*SOFTHAND, "completion", shell], capture_output=True, text=True, check=True, timeout=60
        ).stdout
        out[shell] = folder / ("_softhand" if shell == "zsh" else f"softhand.{shell}")
        out[shell].write_text(text)
    return out


def _shell(args: list[str]) -> str:
    done = subprocess.run(args, capture_output=True, text=True, timeout=30, check=False)
    assert done.returncode == 0 and not done.stderr, done.stderr
    return done.stdout


@pytest.mark.parametrize(("words", "wanted", "unwanted"), CASES)
def test_bash_completes(scripts, words, wanted, unwanted) -> None:
    quoted = " ".join(f"'{w}'" for w in words)
    program = (
        f"source '{scripts['bash']}'; COMP_WORDS=({quoted}); COMP_CWORD={len(words) - 1}; _softhand; "
        "printf '%s\\n' \"${COMPREPLY[@]}\""
    )
    offers = set(_shell(["bash", "--norc", "-c", program]).split("\n")) - {""}
    assert wanted <= offers and not (unwanted & offers), offers


@pytest.mark.skipif(shutil.which("fish") is None, reason="fish is not installed (.ci/run installs it)")
@pytest.mark.parametrize(("words", "wanted", "unwanted"), CASES)
def test_fish_completes(scripts, words, wanted, unwanted) -> None:
    line = " ".join(words)
    out = _shell(["fish", "--no-config", "-c", f"source '{scripts['fish']}'; complete -C '{line}'"])
    offers = {row.split("\t")[0] for row in out.split("\n")} - {""}
    assert wanted <= offers and not (unwanted & offers), offers


class Zsh(TmuxTerminal):
    """An interactive zsh in a tmux server of our own, with the script on its ``fpath`` (the install
    README.md gives) and compinit loaded."""

    def __init__(self, home: Path, script: Path) -> None:
        (home / ".zshrc").write_text(
            f"fpath=({script.parent} $fpath)\n"
            f"autoload -U compinit && compinit -u -d {home}/.zcompdump\n"
            "PS1='ready%% '\n"
        )
        super().__init__(f"env ZDOTDIR={home} zsh -i", "z", 200, 40)
        self.wait_for("ready%")

    def wait_for(self, text: str, timeout_s: float = 15.0) -> str:
        return super().wait_for(text, timeout_s)


@pytest.mark.skipif(
    shutil.which("zsh") is None or shutil.which("tmux") is None,
    reason="zsh or tmux is not installed (.ci/run installs both)",
)
@pytest.mark.timeout(90)
def test_zsh_completes_with_help_text(scripts, tmp_path) -> None:
    z = Zsh(tmp_path, scripts["zsh"])
    try:
        z.tmux("send-keys", "-t", "z", "softhand workspace ", "Tab")
        screen = z.wait_for("info")
        assert "build  -- sample every finger's workspace" in screen
        z.tmux("send-keys", "-t", "z", "C-u", "softhand schema ", "Tab")
        screen = z.wait_for("actuators")  # the schema choices, in zsh's columns
        assert all(name in screen for name in ("analysis", "calib", "rig", "trial")), screen
        z.tmux("send-keys", "-t", "z", "C-u", "softhand run --s", "Tab")
        screen = z.wait_for("--serve")
        assert "--sim    -- start the simulated rig" in screen
        z.tmux("send-keys", "-t", "z", "C-u", "softhand eval-vision --camera pin", "Tab")
        z.wait_for("--camera pinhole")
    finally:
        z.close()
