"""The commands table of the README and the option reference, rendered from the parsers.

The README's table of sub-commands and ``docs/cli.md`` (every option, its
meaning and default) are not written by hand: they are rendered from the
argparse parsers of :func:`gaavoid_cosim.cli.main.build_parser`, so they name
exactly the commands and options the ``gaavoid`` command takes::

    python -m gaavoid_cosim.cli.doc          # rewrite both from the parsers
    python -m gaavoid_cosim.cli.doc --check  # exit 1 (saying which) when either differs

In the README the table sits between the markers :data:`BEGIN` and
:data:`END`; the rest of the README is left alone.  Options hidden from
``--help`` (the old spellings kept for one release) are left out.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

__all__ = [
    "BEGIN",
    "END",
    "Command",
    "commands",
    "main",
    "render_reference",
    "render_table",
    "with_table",
]

#: The line before the generated table in the README.
BEGIN = (
    "<!-- commands: generated from the parsers by `python -m gaavoid_cosim.cli.doc`; "
    "do not edit by hand -->"
)
#: The line after it.
END = "<!-- end of the generated commands -->"

#: The option reference, relative to the repository root.
REFERENCE = Path("docs") / "cli.md"


class Command:
    """One leaf sub-command: its name (``gaavoid report paper``), summary and parser."""

    def __init__(self, prog: str, summary: str, parser: argparse.ArgumentParser) -> None:
        self.prog = prog
        self.summary = summary
        self.parser = parser

    def positionals(self) -> list[argparse.Action]:
        """Its positional arguments, in order."""
        return [a for a in self.parser._actions if not a.option_strings and _shown(a)]

    def options(self) -> list[argparse.Action]:
        """Its options as ``--help`` lists them (no ``--help``, nothing hidden)."""
        return [
            a
            for a in self.parser._actions
            if a.option_strings and _shown(a) and not isinstance(a, argparse._HelpAction)
        ]


def _shown(action: argparse.Action) -> bool:
    return action.help is not argparse.SUPPRESS and not isinstance(
        action, argparse._SubParsersAction
    )


def _percent(text: str | None) -> str:
    return (text or "").replace("%%", "%")


def commands(parser: argparse.ArgumentParser) -> Iterator[Command]:
    """Every leaf sub-command of ``parser``, depth first, in the order they were added."""
    for action in parser._actions:
        if not isinstance(action, argparse._SubParsersAction):
            continue
        summaries = {a.dest: _percent(a.help) for a in action._choices_actions}
        for name, sub in action.choices.items():
            nested = [a for a in sub._actions if isinstance(a, argparse._SubParsersAction)]
            if nested:
                yield from commands(sub)
            else:
                yield Command(sub.prog, summaries.get(name, ""), sub)


def _cell(text: str) -> str:
    """Plain text for a Markdown table cell (no HTML, no emphasis, no column break)."""
    for raw, escaped in (("&", "&amp;"), ("<", "&lt;"), (">", "&gt;"), ("*", "\\*")):
        text = text.replace(raw, escaped)
    return " ".join(text.replace("|", "\\|").split())


def _code(text: str) -> str:
    return "`" + text.replace("|", "\\|") + "`"


def _usage(command: Command, action: argparse.Action) -> str:
    formatter = command.parser._get_formatter()
    names = ", ".join(action.option_strings)
    if action.nargs == 0:
        return names
    return f"{names} {formatter._format_args(action, action.dest.upper())}"


def _positional_usage(command: Command, action: argparse.Action) -> str:
    formatter = command.parser._get_formatter()
    return formatter._format_args(action, action.dest.upper())


def _meaning(command: Command, action: argparse.Action) -> str:
    """The option's help as ``--help`` shows it, its default included."""
    return _percent(command.parser._get_formatter()._expand_help(action))


def render_table(parser: argparse.ArgumentParser) -> str:
    """The README's table: one row per sub-command, its summary and its options' names.

    The options' values, meanings and defaults are in :func:`render_reference`.
    """
    lines = ["| command | what it does | options |", "|---|---|---|"]
    for command in commands(parser):
        positionals = [_positional_usage(command, a) for a in command.positionals()]
        head = " ".join([command.prog, *positionals])
        what = command.summary
        for action in command.positionals():
            what += f"; {_positional_usage(command, action)}: {_meaning(command, action)}"
        options = " ".join(_code(", ".join(a.option_strings)) for a in command.options())
        lines.append(f"| {_code(head)} | {_cell(what)} | {options} |")
    return "\n".join(lines) + "\n"


def render_reference(parser: argparse.ArgumentParser) -> str:
    """``docs/cli.md``: every sub-command with each option's meaning and default."""
    out = [
        "# The `gaavoid` command: every option",
        "",
        "Generated from the argparse parsers by `python -m gaavoid_cosim.cli.doc` (do not edit by",
        "hand; `tests/test_docs.py` fails when this file and the parsers differ). The same text is",
        "`gaavoid COMMAND --help`. The conventions shared by every command are in the README's",
        "[Commands](../README.md#commands) section.",
        "",
    ]
    for command in commands(parser):
        out += [f"## `{command.prog}`", "", _cell(command.parser.description or command.summary)]
        out.append("")
        args = command.positionals()
        rows = [(_positional_usage(command, a), _meaning(command, a)) for a in args]
        rows += [(_usage(command, a), _meaning(command, a)) for a in command.options()]
        if rows:
            out += ["| argument | meaning |", "|---|---|"]
            out += [f"| {_code(usage)} | {_cell(meaning)} |" for usage, meaning in rows]
            out.append("")
    return "\n".join(out)


def with_table(readme: str, table: str) -> str:
    """``readme`` with the text between :data:`BEGIN` and :data:`END` replaced by ``table``.

    Raises
    ------
    ValueError
        The README lacks one of the markers, or has them out of order.
    """
    start, stop = readme.find(BEGIN), readme.find(END)
    if start < 0 or stop < start:
        raise ValueError(
            f"the README has no generated commands block: put the lines {BEGIN!r} and "
            f"{END!r} where the table goes"
        )
    return readme[: start + len(BEGIN)] + "\n" + table + readme[stop:]


def _root() -> Path:
    return Path(__file__).resolve().parents[2]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gaavoid_cosim.cli.doc [--check] [--root DIR]``; returns the exit code."""
    from gaavoid_cosim.cli.main import build_parser

    options = argparse.ArgumentParser(
        prog="python -m gaavoid_cosim.cli.doc",
        description="Render the README's commands table and docs/cli.md from the parsers.",
    )
    options.add_argument(
        "--check", action="store_true", help="write nothing; exit 1 if either file differs"
    )
    options.add_argument(
        "--root", type=Path, default=_root(), help="repository root (default: this checkout)"
    )
    args = options.parse_args(argv)
    parser = build_parser(full=True)
    readme, reference = args.root / "README.md", args.root / REFERENCE
    try:
        wanted = {
            readme: with_table(readme.read_text(), render_table(parser)),
            reference: render_reference(parser),
        }
    except (OSError, ValueError) as exc:
        print(f"gaavoid_cosim.cli.doc: error: {exc}", file=sys.stderr)
        return 1
    stale = [p for p, text in wanted.items() if not p.is_file() or p.read_text() != text]
    if args.check:
        for path in stale:
            print(
                f"{path} differs from the parsers: run python -m gaavoid_cosim.cli.doc",
                file=sys.stderr,
            )
        return 1 if stale else 0
    for path in stale:
        path.write_text(wanted[path])
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
