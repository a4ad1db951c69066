"""The examples at the foot of every ``softhand COMMAND --help``, in one place, and the help layout that
keeps them as written (the description is still wrapped to the terminal)."""

from __future__ import annotations

import argparse

RUN = "runs/20261217-061500-bidirectional-grasp"

#: command (``workspace build`` for a nested one) → example command lines, each with what it does.
EXAMPLES: dict[str, list[tuple[str, str]]] = {
    "workspace build": [
        ("softhand workspace build", "the default hand, 4000 points per finger, into the cache"),
        ("softhand workspace build --points 8000 --force", "a finer grid, rebuilt even if one exists"),
    ],
    "workspace info": [
        ("softhand workspace info", "what the cached default database holds"),
        ("softhand workspace info --points 8000 --json", "the finer one, as JSON"),
    ],
    "run": [
        ("softhand run examples/trials/bidirectional_grasp.toml --sim", "on the simulated rig"),
        ("softhand run examples/trials/bidirectional_grasp.toml --sim --serve", "…watched live in a browser"),
        ("softhand run my_trial.toml --rig my_rig.toml --view", "on a real rig, in the rerun viewer"),
        ("softhand run my_trial.toml --rig my_rig.toml --dry-run", "the planned timeline, nothing moves"),
    ],
    "replay": [
        (f"softhand replay {RUN}", "the recording in the rerun viewer"),
        (f"softhand replay {RUN} --web", "the same in a browser (no display needed)"),
    ],
    "demo": [
        ("softhand demo", "the bidirectional grasp on the simulated rig, then the report"),
        ("softhand demo --json --no-analysis", "only the run's figures, as JSON"),
    ],
    "identify": [
        ("softhand identify --sim", "every channel of the simulated hand → ./actuators.toml"),
        ("softhand identify --sim --channels F1,F2 --out f12.toml", "two fingers only"),
        ("softhand identify --rig my_rig.toml --out my_actuators.toml", "a real rig, through its camera"),
    ],
    "sim": [
        ("softhand sim", "the simulated rig on 127.0.0.1:5020, its camera on :8081"),
        ("softhand sim --port 0 --camera-port 0 --rtu-pty", "free ports, and RTU on a pseudo-terminal"),
    ],
    "analyze": [
        (f"softhand analyze {RUN} --generate-human", "the report, against a generated human grasp"),
        (f"softhand analyze {RUN} --human examples/analysis/human_grasp.csv", "against a measured one"),
    ],
    "export": [
        (f"softhand export {RUN}", "samples/frames/events.parquet beside the CSV files"),
    ],
    "reconstruct": [
        (f"softhand reconstruct {RUN}", "a run folder again, from its stored stream and calib"),
        ("softhand reconstruct runs/* --calib new_calib.toml --out recon", "every run, a new calibration"),
        ("softhand reconstruct trial.avi --calib examples/calib/sim.toml --workers 0", "a video, here"),
        ("softhand reconstruct runs/* --scheduler tcp://10.0.0.5:8786", "on a running Dask cluster"),
    ],
    "calibrate": [
        ("softhand calibrate board --out board.png", "the printable ChArUco board and its description"),
        (
            "softhand calibrate board_frames/*.png --views-from examples/calib/sim.toml --hand-rest rest.png",
            "the pinhole calibration, the hand frame from a rest frame",
        ),
    ],
    "completion": [
        ("softhand completion bash > ~/.local/share/bash-completion/completions/softhand", "bash"),
        ("softhand completion zsh > ~/.zfunc/_softhand", "zsh, with ~/.zfunc on $fpath before compinit"),
        ("softhand completion fish > ~/.config/fish/completions/softhand.fish", "fish"),
    ],
    "compare": [
        (f"softhand compare {RUN} recon", "a run against its re-processing"),
        ("softhand compare recon_old recon_new --out diff --json", "two reconstructions, as JSON"),
    ],
    "eval-vision": [
        ("softhand eval-vision --frames 50", "accuracy on 50 random poses"),
        ("softhand eval-vision --detector learned --hard --json", "the learned detector, hard conditions"),
        ("softhand eval-vision --refraction --occlusion --noise", "through a tank wall, fitted through it"),
    ],
    "tui": [
        ("softhand tui --sim", "the console on the simulated rig (started and stopped with it)"),
        ("softhand tui --rig my_rig.toml --trials my_trials/", "on a real rig, your trials"),
        ("softhand tui --sim --serve", "…each trial also live in rerun's web viewer"),
    ],
    "schema": [
        ("softhand schema trial > trial.schema.json", "for an editor's completion and checks"),
    ],
    "warm-up": [
        ("softhand warm-up", "compile the reconstruction's loops and build the workspace now"),
    ],
}


class HelpFormatter(argparse.HelpFormatter):
    """argparse's layout, with an epilog that starts with ``examples:`` kept line for line."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith("examples:"):
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


def epilog(command: str) -> str | None:
    """The examples block of ``command``, aligned; None for a command without examples."""
    rows = EXAMPLES.get(command)
    if not rows:
        return None
    width = max(len(cmd) for cmd, _ in rows)
    return "examples:\n" + "\n".join(f"  {cmd:<{width}}  # {what}" for cmd, what in rows)


def add_examples(parser: argparse.ArgumentParser, command: str) -> None:
    """Put ``command``'s examples under its help (replacing an epilog written by hand), and the same for
    its own subcommands (``workspace build``)."""
    text = epilog(command)
    if text is not None:
        parser.epilog = text
        parser.formatter_class = HelpFormatter
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                add_examples(sub, f"{command} {name}")
