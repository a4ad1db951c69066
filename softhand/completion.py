"""Shell completion scripts for bash, zsh and fish, generated from ``softhand``'s own argparse parser.

The scripts are static: pressing TAB never starts Python (building the parser imports the whole package,
seconds on a slow machine). They complete subcommands (nested ones too: ``workspace build``), each
command's options, an option's choices (``--camera pinhole|ortho``), a positional's choices
(``schema trial|rig|…``), and file names for every other value. ``softhand completion SHELL`` prints one;
README.md says where to put it.

:func:`describe` walks the parser into :class:`Command` trees; ``bash``, ``zsh`` and ``fish`` render them.
The walk reads argparse's action list (``parser._actions``), which is how argparse itself formats help.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

PROG = "softhand"
SHELLS = ("bash", "zsh", "fish")


@dataclass(frozen=True)
class Option:
    """One option: its flags (``-h``, ``--help``), help text, whether it takes a value and its choices."""

    flags: tuple[str, ...]
    help: str
    takes_value: bool
    choices: tuple[str, ...] = ()


@dataclass
class Command:
    """A command: ``path`` the words after ``softhand`` (``()`` the top level), its options, its
    subcommands, and its positionals' choices (empty: they are file names, if it has any)."""

    path: tuple[str, ...]
    help: str = ""
    options: list[Option] = field(default_factory=list)
    subcommands: dict[str, Command] = field(default_factory=dict)
    positional_choices: tuple[str, ...] = ()
    has_positionals: bool = False

    def walk(self):
        """This command and every command under it, depth first."""
        yield self
        for sub in self.subcommands.values():
            yield from sub.walk()

    @property
    def key(self) -> str:
        """The command's words with the program's name first (``softhand workspace build``): the key of
        the scripts' tables, never empty (bash refuses an empty key)."""
        return " ".join((PROG, *self.path))


def _one_line(text: str | None, default: object = None) -> str:
    text = " ".join((text or "").split())
    return text.replace("%(default)s", str(default)).replace("%%", "%")


def describe(parser: argparse.ArgumentParser, path: tuple[str, ...] = (), help: str = "") -> Command:
    """The completion tree of ``parser`` (its subparsers included)."""
    cmd = Command(path, _one_line(help))
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                cmd.subcommands[name] = describe(sub, (*path, name), helps.get(name, ""))
        elif action.option_strings:
            if action.help == argparse.SUPPRESS:
                continue
            choices = tuple(str(c) for c in action.choices) if action.choices else ()
            text = _one_line(action.help, action.default)
            cmd.options.append(Option(tuple(action.option_strings), text, action.nargs != 0, choices))
        else:
            cmd.has_positionals = True
            if action.choices and not cmd.positional_choices:
                cmd.positional_choices = tuple(str(c) for c in action.choices)
    return cmd


def script(shell: str, parser: argparse.ArgumentParser) -> str:
    """The completion script for ``shell`` (one of :data:`SHELLS`)."""
    renderers = {"bash": bash, "zsh": zsh, "fish": fish}
    if shell not in renderers:
        raise ValueError(f"no completion for shell {shell!r}; choose one of {', '.join(SHELLS)}")
    return renderers[shell](describe(parser))


# -- bash ---------------------------------------------------------------------------------------------
def _sq(text: str) -> str:
    """``text`` as one single-quoted word for bash and zsh (a backslash is literal there)."""
    return "'" + text.replace("'", "'\\''") + "'"


def _fq(text: str) -> str:
    """``text`` as one single-quoted word for fish (which escapes a backslash and a quote in them)."""
    return "'" + text.replace("\\", "\\\\").replace("'", "\\'") + "'"


def _tables(root: Command, assign: str) -> list[str]:
    """The lookup tables both bash and zsh use, one ``assign.format(table, key, value)`` line per entry
    (bash: ``_softhand_subs['key']='value'``; zsh keeps quotes in a subscript, so it appends pairs)."""
    lines = []
    for cmd in root.walk():
        k = _sq(cmd.key)
        lines.append(assign.format("subs", k, _sq(" ".join(cmd.subcommands))))
        lines.append(assign.format("opts", k, _sq(" ".join(f for o in cmd.options for f in o.flags))))
        valued = " ".join(f for o in cmd.options if o.takes_value for f in o.flags)
        lines.append(assign.format("valued", k, _sq(f" {valued} ")))
        lines.append(assign.format("pos", k, _sq(" ".join(cmd.positional_choices))))
        for o in cmd.options:
            if o.choices:
                for f in o.flags:
                    lines.append(assign.format("choices", _sq(f"{cmd.key}|{f}"), _sq(" ".join(o.choices))))
    return lines


#: The word walk both bash and zsh share: which (sub)command the cursor is in. ``$1`` the first word
#: after ``softhand``'s index, ``$2`` the cursor's index; words come from ``_softhand_word N``.
_WALK = """\
_softhand_path() {
    local cmdpath=softhand i w skip=0
    for ((i = $1; i < $2; i++)); do
        w="$(_softhand_word $i)"
        if [[ $skip == 1 ]]; then skip=0; continue; fi
        if [[ " ${_softhand_subs[$cmdpath]} " == *" $w "* ]]; then
            cmdpath="$cmdpath $w"
        elif [[ "${_softhand_valued[$cmdpath]}" == *" $w "* ]]; then
            skip=1
        fi
    done
    printf '%s' "$cmdpath"
}
"""


def bash(root: Command) -> str:
    """The bash script (bash ≥ 4: associative arrays)."""
    lines = [
        f"# {PROG} completion for bash (generated by `{PROG} completion bash`; see README.md)",
        "declare -gA _softhand_subs _softhand_opts _softhand_valued _softhand_pos _softhand_choices",
        *_tables(root, "_softhand_{}[{}]={}"),
        "_softhand_word() { printf '%s' \"${COMP_WORDS[$1]}\"; }",
        _WALK,
        """\
_softhand() {
    local cur="${COMP_WORDS[COMP_CWORD]}" prev="${COMP_WORDS[COMP_CWORD-1]}"
    local cmdpath; cmdpath="$(_softhand_path 1 "$COMP_CWORD")"
    COMPREPLY=()
    if [[ $COMP_CWORD -gt 1 && "${_softhand_valued[$cmdpath]}" == *" $prev "* ]]; then
        local key="$cmdpath|$prev"
        if [[ -n "${_softhand_choices[$key]+set}" ]]; then
            mapfile -t COMPREPLY < <(compgen -W "${_softhand_choices[$key]}" -- "$cur")
        else
            compopt -o filenames 2>/dev/null
            mapfile -t COMPREPLY < <(compgen -f -- "$cur")
        fi
    elif [[ "$cur" == -* ]]; then
        mapfile -t COMPREPLY < <(compgen -W "${_softhand_opts[$cmdpath]}" -- "$cur")
    elif [[ -n "${_softhand_subs[$cmdpath]}" ]]; then
        mapfile -t COMPREPLY < <(compgen -W "${_softhand_subs[$cmdpath]}" -- "$cur")
    elif [[ -n "${_softhand_pos[$cmdpath]}" ]]; then
        mapfile -t COMPREPLY < <(compgen -W "${_softhand_pos[$cmdpath]}" -- "$cur")
    else
        compopt -o filenames 2>/dev/null
        mapfile -t COMPREPLY < <(compgen -f -- "$cur")
    fi
}
complete -F _softhand softhand""",
    ]
    return "\n".join(lines) + "\n"


# -- zsh ----------------------------------------------------------------------------------------------
def _zsh_described(items: list[tuple[str, str]]) -> str:
    """``name:help`` lines for ``_describe`` (a colon in a name is escaped)."""
    return "\n".join(f"{n.replace(':', chr(92) + ':')}:{h}" for n, h in items)


def zsh(root: Command) -> str:
    """The zsh script: the same tables and walk, with help text beside each command and option."""
    lines = [
        f"#compdef {PROG}",
        f"# {PROG} completion for zsh (generated by `{PROG} completion zsh`; see README.md)",
        "typeset -gA _softhand_subs _softhand_opts _softhand_valued _softhand_pos _softhand_choices",
        "typeset -gA _softhand_subs_help _softhand_opts_help",
        *_tables(root, "_softhand_{}+=({} {})"),
    ]
    for cmd in root.walk():
        subs = [(n, s.help) for n, s in cmd.subcommands.items()]
        opts = [(f, o.help) for o in cmd.options for f in o.flags]
        lines.append(f"_softhand_subs_help+=({_sq(cmd.key)} {_sq(_zsh_described(subs))})")
        lines.append(f"_softhand_opts_help+=({_sq(cmd.key)} {_sq(_zsh_described(opts))})")
    lines += [
        "_softhand_word() { printf '%s' \"${words[$1]}\"; }",
        _WALK,
        """\
_softhand() {
    local cur="${words[CURRENT]}" prev="${words[CURRENT-1]}"
    local cmdpath; cmdpath="$(_softhand_path 2 "$CURRENT")"
    local -a items
    if (( CURRENT > 2 )) && [[ "${_softhand_valued[$cmdpath]}" == *" $prev "* ]]; then
        local key="$cmdpath|$prev"
        if (( ${+_softhand_choices[$key]} )); then
            compadd -- ${=_softhand_choices[$key]}
        else
            _files
        fi
    elif [[ "$cur" == -* ]]; then
        items=("${(@f)_softhand_opts_help[$cmdpath]}")
        _describe -t options option items
    elif [[ -n "${_softhand_subs[$cmdpath]}" ]]; then
        items=("${(@f)_softhand_subs_help[$cmdpath]}")
        _describe -t commands command items
    elif [[ -n "${_softhand_pos[$cmdpath]}" ]]; then
        compadd -- ${=_softhand_pos[$cmdpath]}
    else
        _files
    fi
}
if [[ "${funcstack[1]}" == _softhand ]]; then
    _softhand "$@"
else
    compdef _softhand softhand
fi""",
    ]
    return "\n".join(lines) + "\n"


# -- fish ---------------------------------------------------------------------------------------------
def _fish_switch(name: str, root: Command, value) -> list[str]:
    """A fish function printing ``value(cmd)`` (one word a line) for the command path given as ``$argv``."""
    lines = [f"function {name}", '    switch "$argv"']
    for cmd in root.walk():
        words = value(cmd)
        if words:
            lines += [
                f"        case {_fq(cmd.key)}",
                f"            printf '%s\\n' {' '.join(map(_fq, words))}",
            ]
    return [*lines, "    end", "end"]


_FISH_PATH = """\
function __softhand_path
    set -l tokens (commandline -opc)
    set -e tokens[1]
    set -l cmdpath softhand
    set -l skip 0
    for w in $tokens
        if test $skip = 1
            set skip 0
            continue
        end
        if contains -- $w (__softhand_subs $cmdpath)
            set cmdpath "$cmdpath $w"
        else if contains -- $w (__softhand_valued $cmdpath)
            set skip 1
        end
    end
    echo $cmdpath
end

function __softhand_at --description 'the cursor is in this softhand (sub)command'
    test "$(__softhand_path)" = "$argv"
end
"""


def _fish_option(cmd: Command, o: Option, cond: str) -> str:
    parts = [f"complete -c {PROG} -n {cond}"]
    for f in o.flags:
        parts.append(f"-l {f[2:]}" if f.startswith("--") else f"-o {f[1:]}" if len(f) > 2 else f"-s {f[1:]}")
    if o.choices:
        parts.append(f"-x -a {_fq(' '.join(o.choices))}")
    elif o.takes_value:
        parts.append("-r -F")
    parts.append(f"-d {_fq(o.help)}")
    return " ".join(parts)


def fish(root: Command) -> str:
    """The fish script: a path function from the same walk, then one ``complete`` line per item."""
    lines = [
        f"# {PROG} completion for fish (generated by `{PROG} completion fish`; see README.md)",
        *_fish_switch("__softhand_subs", root, lambda c: list(c.subcommands)),
        *_fish_switch(
            "__softhand_valued", root, lambda c: [f for o in c.options if o.takes_value for f in o.flags]
        ),
        _FISH_PATH,
        f"complete -c {PROG} -f",
    ]
    for cmd in root.walk():
        cond = _fq(f"__softhand_at {cmd.key}")
        for name, sub in cmd.subcommands.items():
            lines.append(f"complete -c {PROG} -n {cond} -a {_fq(name)} -d {_fq(sub.help)}")
        if cmd.positional_choices:
            lines.append(f"complete -c {PROG} -n {cond} -a {_fq(' '.join(cmd.positional_choices))}")
        elif cmd.has_positionals and not cmd.subcommands:
            lines.append(f"complete -c {PROG} -n {cond} -F")
        lines += [_fish_option(cmd, o, cond) for o in cmd.options]
    return "\n".join(lines) + "\n"
