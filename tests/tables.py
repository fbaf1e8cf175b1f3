"""CSV tables compared as a user compares them across machines: the same columns, the same
rows in the same order, the same text in every text cell (labels, picks, statuses), and every
number within a stated tolerance (CPUs differ in the last bits: PITFALLS, numpy and OpenBLAS)."""
from __future__ import annotations

import csv
import math
from pathlib import Path

RTOL = 1e-9  # relative, of the larger magnitude
ATOL = 1e-12  # for numbers that are zero but for rounding (a normalised best, a difference)


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def table_differences(actual: Path, expected: Path, drop: tuple[str, ...] = (), rtol: float = RTOL,
                      atol: float = ATOL) -> list[str]:
    """Each way `actual` differs from `expected` beyond the tolerance (none: the same table)."""
    def read(path: Path) -> tuple[list[str], list[list[str]]]:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        header = rows[0] if rows else []
        keep = [i for i, name in enumerate(header) if name not in drop]
        return [header[i] for i in keep], [[row[i] if i < len(row) else "" for i in keep] for row in rows[1:]]

    (header, rows), (want_header, want_rows) = read(actual), read(expected)
    if header != want_header:
        return [f"columns {header} instead of {want_header}"]
    if len(rows) != len(want_rows):
        return [f"{len(rows)} rows instead of {len(want_rows)}"]
    problems = []
    for r, (row, want) in enumerate(zip(rows, want_rows), start=1):
        for name, got, expected_cell in zip(header, row, want):
            a, b = _number(got), _number(expected_cell)
            if a is None or b is None:
                same = got == expected_cell
            elif math.isnan(a) or math.isnan(b):
                same = math.isnan(a) and math.isnan(b)
            else:
                same = a == b or abs(a - b) <= max(atol, rtol * max(abs(a), abs(b)))
            if not same:
                problems.append(f"row {r}, {name}: {got!r} instead of {expected_cell!r}")
    return problems
