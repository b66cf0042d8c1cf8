"""The reference tables of ``docs/cli.md``, generated from the command's argparse parser, so they cannot drift.

``python docs/cli_reference.py`` rewrites the parts of the page between ``<!-- cli-reference: NAME -->`` and
``<!-- /cli-reference -->`` (``NAME``: ``safetyfilter`` for the top level, else a subcommand);
``python docs/cli_reference.py --check`` exits with status 1 if the committed page differs from what it would
write (``tests/test_cli_reference.py`` checks the same).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

PAGE = Path(__file__).resolve().parent / "cli.md"
BLOCK = re.compile(r"(<!-- cli-reference: (?P<name>[a-z]+) -->\n)(?P<body>.*?)(<!-- /cli-reference -->)", re.S)


def _parsers() -> dict[str, argparse.ArgumentParser]:
    from safetyfilter.harness.cli import _parser

    top = _parser()
    out = {"safetyfilter": top}
    for action in top._actions:
        if isinstance(action, argparse._SubParsersAction):
            out.update(action.choices)
    return out


def _cell(text: str) -> str:
    """One line of markdown table text: ``|`` and the characters Markdown reads as markup (``<name>`` as HTML,
    ``*`` as emphasis) escaped."""
    text = " ".join(text.split())
    for char in ("\\", "|", "<", ">", "*"):
        text = text.replace(char, "\\" + char)
    return text


def table(parser: argparse.ArgumentParser, top: bool = False) -> str:
    """The markdown table of one parser's arguments: each with its flags (and metavar) and its ``--help``
    text; ``-h``/``--help`` only in the top level's."""
    formatter = parser._get_formatter()
    lines = ["| argument | meaning (from `--help`) |", "| --- | --- |"]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            continue
        if isinstance(action, argparse._HelpAction) and not top:
            continue
        if action.option_strings:
            metavar = "" if action.nargs == 0 else " " + (action.metavar or action.dest.upper())
            names = ", ".join(f"`{opt}{metavar if opt.startswith('--') else ''}`" for opt in action.option_strings)
        else:
            names = f"`{action.dest}`"
        lines.append(f"| {names} | {_cell(formatter._expand_help(action) if action.help else '')} |")
    return "\n".join(lines) + "\n"


def render(page: str) -> str:
    """``page`` with every reference block replaced by the parser's table.

    Raises
    ------
    KeyError
        A block names a command the parser does not have.
    """
    parsers = _parsers()

    def replace(match: re.Match) -> str:
        name = match["name"]
        if name not in parsers:
            raise KeyError(f"docs/cli.md: no command {name!r}; the parser has {', '.join(parsers)}")
        return match.group(1) + table(parsers[name], top=name == "safetyfilter") + match.group(4)

    return BLOCK.sub(replace, page)


def main(argv: list[str] | None = None) -> int:
    args = argv if argv is not None else sys.argv[1:]
    page = PAGE.read_text()
    new = render(page)
    if "--check" in args:
        if new != page:
            print("docs/cli.md differs from the parser: run python docs/cli_reference.py", file=sys.stderr)
            return 1
        return 0
    PAGE.write_text(new)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    sys.exit(main())
