"""Names the user writes: a close-match suggestion for a misspelt one, and what a name that
becomes a file or directory name may be (a study's run directory, a load case's files; the
check of such names is problem.checks)."""
from __future__ import annotations

import difflib
import re
from collections.abc import Iterable

# letters, digits, '.', '_', '-', not starting with a dot: a file name on every platform that
# cannot climb out of its directory ("..", "a/b") or hide itself (".x")
_FILE_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}")
FILE_NAME_RULE = "letters, digits, '.', '_' and '-', not starting with a dot, at most 100 characters"


def suggest(name: str, choices: Iterable[str]) -> str:
    """' (did you mean 'a', 'b'?)' for the choices close to a misspelt name, else ''; case is
    ignored ('Mu' suggests 'mu'), a choice that differs only in case coming first."""
    by_lower: dict[str, list[str]] = {}
    for choice in choices:
        by_lower.setdefault(choice.lower(), []).append(choice)
    close = [c for lower in difflib.get_close_matches(name.lower(), list(by_lower), n=3) for c in by_lower[lower]][:3]
    return f" (did you mean {', '.join(repr(c) for c in close)}?)" if close else ""


def is_file_name(name: str) -> bool:
    """Can this name be used, as it is, as a file or directory name?"""
    return _FILE_NAME.fullmatch(name) is not None


def as_file_name(text: str) -> str:
    """The nearest file name to a free text (a model name with spaces): other characters -> '_'."""
    name = re.sub(r"[^A-Za-z0-9._-]", "_", text).lstrip(".")[:100]
    return name or "study"
