"""The documentation: the command reference is the parser's, and every relative link of the
README and of docs/ leads to a file (and a heading) that exists."""
from __future__ import annotations

import contextlib
import importlib.util
import io
import re
from pathlib import Path

import pytest

from cosim_opt.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
REGENERATE = "python docs/make_cli_reference.py"


def generator():
    spec = importlib.util.spec_from_file_location("make_cli_reference", ROOT / "docs" / "make_cli_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_command_reference_is_the_parsers():
    committed = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    assert generator().reference(build_parser()) == committed, (
        f"docs/cli.md differs from the command line's parser: regenerate it with `{REGENERATE}`")


def help_text(*argv: str) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit):
        build_parser().parse_args([*argv, "--help"])
    return out.getvalue()


def test_every_command_and_option_that_argparse_prints_is_in_the_reference():
    reference = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    sections = dict(re.findall(r"(?ms)^## (\S+)\n(.*?)(?=^## |\Z)", reference))
    commands = re.search(r"\{([a-z,]+)\}", help_text()).group(1).split(",")
    assert sorted(sections) == sorted(commands)
    checked = 0
    for command in commands:
        options = set(re.findall(r"(?<![\w-])(--[a-z][a-z-]*)", help_text(command))) - {"--help"}
        assert all(f"`{o}" in sections[command] for o in options), (command, options)
        checked += len(options)
    assert checked > 20


def slug(heading: str) -> str:
    """GitHub's anchor of a heading."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def test_every_relative_link_leads_to_an_existing_file_and_heading():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    broken = []
    for page in pages:
        text = re.sub(r"(?s)```.*?```", "", page.read_text(encoding="utf-8"))  # no links in code
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+:", target):
                continue  # a web address
            path, _, anchor = target.partition("#")
            file = (page.parent / path).resolve() if path else page
            if not file.exists():
                broken.append(f"{page.relative_to(ROOT)}: {target} (no such file)")
            elif anchor and file.suffix == ".md":
                headings = re.findall(r"(?m)^#+ (.+)$", re.sub(r"(?s)```.*?```", "", file.read_text(encoding="utf-8")))
                if anchor not in {slug(h) for h in headings}:
                    broken.append(f"{page.relative_to(ROOT)}: {target} (no such heading)")
    assert not broken, "\n".join(broken)


def test_the_command_lines_docstring_names_every_command():
    import argparse

    from cosim_opt import cli
    commands = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)).choices
    first_line = cli.__doc__.splitlines()[0]
    assert set(re.findall(r"[a-z]+", first_line.split("cosim-opt ", 1)[1])) == set(commands)
