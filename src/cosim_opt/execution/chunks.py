"""A Dask task's chunk of designs: how many go in one task, and its answers packed by column.

On many workers and fast FMUs the head node's time per design is what caps the cluster: a Dask
task costs it a round trip (~1 ms of submitting, waiting, gathering), and unpickling an
Evaluation ~30 us (its four arrays, its dataclass). So a task takes a chunk of designs
(chunk_size), and its Evaluations travel as one array per field (pack): unpacking builds each
Evaluation from rows of those arrays (unpack), several times cheaper. Anything the columns do not
hold (a failure's FMI record, time responses, load cases that differ) travels as it is.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from cosim_opt.problem.records import Evaluation

TASK_S = 0.05  # a task lasts at least this long when its designs allow: its ~1 ms round trip then costs <= 2 %

# the fields pack knows (a worker's answers carry no standard errors: a robust design's statistics
# are made on the head node); an Evaluation with others (a field added later) goes as it is
_COLUMNS = ("x", "f", "status", "error", "seconds", "worker", "g", "c", "cases", "fmi", "responses", "f_se", "c_se")
_PACKS = tuple(f.name for f in dataclasses.fields(Evaluation)) == _COLUMNS


def chunk_size(designs: int, workers: int, seconds_per_design: float | None) -> int:
    """Designs per Dask task for `designs` to go out over `workers`: never so many that a worker
    is left without work (at most designs // workers), and one each when designs are costly (the
    best balance for simulation times that vary) but enough for a task to last about TASK_S when
    they are fast. Before any design has been timed: two tasks per worker."""
    workers = max(1, workers)
    if seconds_per_design is None:
        return max(1, -(-designs // (2 * workers)))
    spread = max(1, designs // workers)  # the most for as many tasks as workers
    return max(1, min(spread, per_task(seconds_per_design)))


def per_task(seconds_per_design: float | None) -> int:
    """Designs for a task to last about TASK_S (1 before any design has been timed)."""
    if seconds_per_design is None:
        return 1
    return max(1, math.ceil(TASK_S / max(seconds_per_design, 1e-6)))


def _columnar(a: Any, cases: tuple[tuple[str, tuple[str, ...]], ...] | None) -> bool:
    return (type(a) is Evaluation and a.fmi is None and a.responses is None and not a.f_se.size and not a.c_se.size
            and (cases is None or _layout(a) == cases))


def _layout(e: Evaluation) -> tuple[tuple[str, tuple[str, ...]], ...]:
    return tuple((case, tuple(values)) for case, values in e.cases.items())


def pack(answers: list[tuple[int, Any]]) -> tuple[Any, ...]:
    """A chunk's (index, answer) pairs for the wire: the Evaluations that share the first one's
    shape by column, the rest as they are."""
    first = next((a for _, a in answers if _columnar(a, None)), None) if _PACKS else None
    if first is None:
        return ((), answers)
    layout = _layout(first)
    rows = [(i, a) for i, a in answers if _columnar(a, layout)]
    rest = [(i, a) for i, a in answers if not _columnar(a, layout)]
    es = [a for _, a in rows]

    def matrix(name: str) -> np.ndarray:
        return np.array([getattr(e, name) for e in es], dtype=float)  # (designs, its length)

    cases = tuple((case, names, np.array([[e.cases[case][n] for n in names] for e in es], dtype=float))
                  for case, names in layout)
    columns = (np.array([i for i, _ in rows], dtype=np.int64), matrix("x"), matrix("f"), matrix("g"), matrix("c"),
               [e.status for e in es], [e.error for e in es], np.array([e.seconds for e in es]),
               [e.worker for e in es], cases)
    return (columns, rest)


def unpack(packed: tuple[Any, ...]) -> list[tuple[int, Any]]:
    """pack's pairs again (those by column first)."""
    columns, rest = packed
    if not columns:
        return list(rest)
    index, X, F, G, C, status, error, seconds, worker, cases = columns
    case_rows = [(case, names, values.tolist()) for case, names, values in cases]
    out = []
    for r, i in enumerate(index.tolist()):
        out.append((i, Evaluation(X[r], F[r], status[r], error[r], float(seconds[r]), worker[r], G[r], C[r],
                                  {case: dict(zip(names, values[r])) for case, names, values in case_rows})))
    return out + list(rest)
