"""Write docs/cli.md, the command reference, from the command line's own parser.

    python docs/make_cli_reference.py

(any Python that has the project's dependencies; the package is imported from src/).
tests/test_docs.py fails when docs/cli.md differs from what this writes.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT / "docs" / "cli.md"
WIDTH = 100  # of the usage lines: fixed, so that the file does not depend on the terminal

# argparse has no public way to list a parser's arguments or its subcommands: the reference
# reads its attributes _actions and _choices_actions, unchanged since Python 3.2.


def cell(text: str) -> str:
    """Text fit for a Markdown table cell (a <placeholder> would read as an HTML tag)."""
    return " ".join(text.split()).replace("|", "\\|").replace("<", "&lt;").replace(">", "&gt;")


def help_of(action: argparse.Action, prog: str) -> str:
    """An argument's help with its %(...)s expanded, as argparse prints it."""
    params = {k: v for k, v in {**vars(action), "prog": prog}.items() if v is not argparse.SUPPRESS}
    if params.get("choices") is not None:
        params["choices"] = ", ".join(map(str, params["choices"]))
    return (action.help or "") % params


def name_of(action: argparse.Action) -> str:
    if not action.option_strings:
        return f"`{action.metavar or action.dest}`"
    if action.nargs == 0:
        return ", ".join(f"`{o}`" for o in action.option_strings)
    if action.choices is not None:
        value = "{" + ",".join(map(str, action.choices)) + "}"
    else:
        value = str(action.metavar or action.dest.upper())
    return ", ".join(f"`{o} {value}`" for o in action.option_strings)


def default_of(action: argparse.Action) -> str:
    if action.required or not action.option_strings or action.nargs == 0:
        return "required" if action.required else ""
    if action.default is None or action.default is argparse.SUPPRESS:
        return ""
    return f"`{action.default}`"


def usage_of(parser: argparse.ArgumentParser) -> str:
    formatter = argparse.HelpFormatter(parser.prog, width=WIDTH)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    return formatter.format_help().strip()


def arguments_table(parser: argparse.ArgumentParser) -> list[str]:
    rows = [a for a in parser._actions
            if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))]
    if not rows:
        return []
    lines = ["| argument | default | what |", "|---|---|---|"]
    lines += [f"| {name_of(a)} | {default_of(a)} | {cell(help_of(a, parser.prog))} |" for a in rows]
    return lines


def reference(parser: argparse.ArgumentParser) -> str:
    """docs/cli.md for this parser: every command, its usage and every argument."""
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help or "" for c in commands._choices_actions}
    lines = ["# Command reference", "",
             "[README](../README.md) · generated from the parser (`cosim_opt.cli.build_parser()`) by "
             "`python docs/make_cli_reference.py`: do not edit it by hand.", "",
             f"{parser.description}", "", "```text", usage_of(parser), "```", "",
             *arguments_table(parser), "", "| command | what |", "|---|---|"]
    lines += [f"| [`{name}`](#{name}) | {cell(helps.get(name, ''))} |" for name in commands.choices]
    for name, sub in commands.choices.items():
        lines += ["", f"## {name}", "", cell(helps.get(name, "")) + ".", "", "```text", usage_of(sub), "```", "",
                  *arguments_table(sub)]
    return "\n".join(lines).rstrip() + "\n"


def main() -> int:
    sys.path.insert(0, str(ROOT / "src"))
    from cosim_opt.cli import build_parser
    TARGET.write_text(reference(build_parser()), encoding="utf-8")
    print(f"wrote {TARGET}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
